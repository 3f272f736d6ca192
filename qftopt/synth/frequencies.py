"""The frequencies the synthesis works at, beyond the user's design grid.

A QFT design grid is often sparse (the toolbox examples use five to seven frequencies); bounds
between them are the engineer's judgement. The synthesis fills the grid up to MIN_DENSITY points per
decade, for its global stage and for the exchange loop's first working set. Where the crossing rule
of :mod:`.nyquist` does not hold (open-loop unstable plants, two integrators in the loop), one point
per decade of the check grid is added as well: such a loop can fail far outside the design band (an
unstable plant's closed loop near 0 rad/s), and a start should already clear it there.
"""

from __future__ import annotations

import numpy as np

from ..family import PlantFamily
from ..problem import Problem
from . import nyquist

MIN_DENSITY = 10  # working frequencies per decade, at least


def working_frequencies(design: np.ndarray) -> np.ndarray:
    """The design grid, filled up to MIN_DENSITY points per decade."""
    decades = np.log10(design[-1] / design[0])
    n = int(np.ceil(MIN_DENSITY * decades)) + 1
    if design.size >= n:
        return design
    return np.union1d(design, np.geomspace(design[0], design[-1], n))


def subset(family: PlantFamily, rows: np.ndarray) -> PlantFamily:
    """The plants ``rows`` of ``family`` as a family of their own (its nominal row is the first)."""
    return PlantFamily(family.problem, family.model[rows], {k: v[rows] for k, v in family.values.items()}, 0)


def stage_frequencies(problem: Problem, family: PlantFamily, integrators: int) -> np.ndarray:
    """The filled design grid, plus one point per decade of the check grid where the crossing rule
    does not hold for the nominal plants of ``family`` with ``integrators`` in the controller; off the
    imaginary-axis poles of ``family``."""
    design = working_frequencies(np.asarray(problem.grid.design, dtype=float))
    wc = np.asarray(problem.grid.check, dtype=float)
    if not nyquist.applies(subset(family, family.nominal_rows), integrators, float(wc[0])):
        decades = int(np.ceil(np.log10(wc[-1] / wc[0])))
        design = np.union1d(design, np.geomspace(wc[0], wc[-1], decades + 1))
    return off_poles(family, design)


def off_poles(family: PlantFamily, w: np.ndarray) -> np.ndarray:
    """``w`` with every frequency at which a plant has a pole on the imaginary axis moved just beside it
    (by 1e-6, relative), so that every response there is finite."""
    w = np.asarray(w, dtype=float).copy()
    with np.errstate(all="ignore"):
        bad = ~np.all(np.isfinite(family.response(w)), axis=0)
    w[bad] *= 1 + 1e-6
    return w
