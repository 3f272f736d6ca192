"""Initial designs: the reference design when its structure matches, then the global stage's starts.

The reference is a hypothesis like any other start, never a requirement: every other
start comes from the bounds-first global stage (:mod:`.shaping`), which needs only the
specifications and the structure.

A warm start (``initial``) may have a smaller structure than the problem's: a structure with more real
zeros and poles (or zero and pole pairs) contains it, and the design is embedded with each extra zero
cancelling an extra pole at the same corner (:func:`embed`), so the start is the very same controller and
prefilter. A richer structure can then begin where the smaller one ended.
"""

from __future__ import annotations

import numpy as np

from ..errors import ProblemError
from ..lti.design import Design, reference
from ..lti.tf import TF
from ..problem.model import Problem
from ..qft.family import NotRational
from . import shaping
from .screen import Region, Screen
from .structure import Block, Layout


def reference_point(problem: Problem, layout: Layout) -> np.ndarray | None:
    """The [reference] design as an NLP vector, or None if it has another structure."""
    if problem.reference is None:
        return None
    return exact_point(layout, reference(problem))


def exact_point(layout: Layout, design: Design) -> np.ndarray | None:
    """A design of the layout's own structure as an NLP vector (clipped to the box), or None."""
    try:
        x = np.concatenate([layout.controller.from_tf(design.controller, "controller"),
                            layout.prefilter.from_tf(design.prefilter, "prefilter")])
    except ProblemError:
        return None
    return layout.clip(x)


def design_point(layout: Layout, design: Design) -> np.ndarray | None:
    """A design as an NLP vector (clipped to the box): of the layout's structure, or of a structure it contains
    (:func:`embed`); None otherwise."""
    x = exact_point(layout, design)
    if x is not None:
        return x
    parts = [embed(b, tf) for b, tf in ((layout.controller, design.controller), (layout.prefilter, design.prefilter))]
    return None if any(p is None for p in parts) else layout.clip(np.concatenate(parts))


def _counts(tf: TF) -> tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(integrators, real zeros, real poles, upper zero pairs, upper pole pairs) of a zero-pole-gain form."""
    p_all = tf.poles[tf.poles != 0]
    return (int(np.sum(tf.poles == 0)), tf.zeros[tf.zeros.imag == 0].real, p_all[p_all.imag == 0].real,
            tf.zeros[tf.zeros.imag > 0], p_all[p_all.imag > 0])


def embed(block: Block, tf: TF) -> np.ndarray | None:
    """The block's variables for ``tf`` when the block's structure contains tf's: the same integrators, at least
    as many real zeros and poles and zero and pole pairs, the extra real zeros as many as the extra real poles
    and the extra zero pairs as many as the extra pole pairs. Each extra zero sits on an extra pole, at the
    geometric middle of the box (a pair: at its damping range's middle), so the block's response is tf's.
    None if the structure does not contain tf's, or if tf has a zero or pole in the right half-plane."""
    st = block.structure
    n_i, zr, pr, zc, pc = _counts(tf)
    extra_r, extra_c = st.real_zeros - zr.size, st.complex_zeros - zc.size
    if (n_i != st.integrators or extra_r < 0 or extra_c < 0 or st.real_poles - pr.size != extra_r
            or st.complex_poles - pc.size != extra_c or np.any(zr >= 0) or np.any(pr >= 0)):
        return None
    corner = -np.sqrt(st.box[0] * st.box[1])
    zeta = 0.5 * (st.damping[0] + st.damping[1])
    pair = corner * (zeta + 1j * np.sqrt(max(0.0, 1 - zeta**2)))
    zeros = np.concatenate([tf.zeros, np.full(extra_r, corner), np.repeat([pair, np.conj(pair)], extra_c)])
    poles = np.concatenate([tf.poles, np.full(extra_r, corner), np.repeat([pair, np.conj(pair)], extra_c)])
    try:
        return block.from_tf(TF(zeros.astype(complex), poles.astype(complex), tf.gain), "initial")
    except ProblemError:
        return None


def initial_points(problem: Problem, layout: Layout, screen: Screen, n: int, seed: int,
                   x_ref: np.ndarray | None = None, progress=None,
                   initial: np.ndarray | None = None,
                   jobs: int = 1) -> tuple[list[np.ndarray], shaping.StageResult]:
    """``n`` start vectors: ``initial`` (a warm start), then the reference design when its structure matches,
    then the global stage's; and the stage's summary."""
    ref = reference_point(problem, layout)
    out = [x for x in (initial, ref) if x is not None][: max(1, n)]
    stage = shaping.run(problem, layout, screen, max(0, n - len(out)), seed=seed, x_ref=x_ref, taken=out,
                        progress=progress, jobs=jobs)
    return out + stage.starts, stage


FALLBACK_SHAPES_LOG2 = 6  # shapes of the fallback starts' scan
FALLBACK_GAINS_DB = np.linspace(-40.0, 40.0, 17)  # gains about the one of unit nominal loop gain mid-band
FALLBACK_FULL = 4  # candidates per start wanted that get a screen of the whole family


def fallback_points(problem: Problem, layout: Layout, screen: Screen, n: int, seed: int) -> list[np.ndarray]:
    """Up to ``n`` starts for the exchange loop when the global stage found none: the controllers (shape and
    gain) nearest to meeting the specs, with the walk's prefilter guess. A small Sobol set of shapes, each at
    FALLBACK_GAINS_DB about the gain that puts the first nominal loop at 0 dB mid-band, is ranked on the nominal
    plants (stable nominal loops first, then the least worst excess in dB over every spec); the best
    ``FALLBACK_FULL * n`` that differ by NEAR from each other (log coordinates) are ranked again on the whole
    screen (fewest unstable loops, then least excess), and the first ``n`` are the starts. A guess, not a test:
    the exchange loop decides, and a failure stays local (``not converged``)."""
    from .shapes import draw_shapes
    from .walk import NEAR, prefilter_guess

    block = layout.controller
    wd = np.asarray(problem.grid.design, dtype=float)
    X = draw_shapes(block, (wd[0], wd[-1]), FALLBACK_SHAPES_LOG2, seed)
    nominal = np.asarray(screen.family.nominal_rows, dtype=int)
    if block.free_gain:
        wc = float(np.sqrt(wd[0] * wd[-1]))
        j = int(np.clip(np.searchsorted(screen.w, wc), 0, screen.w.size - 1))
        P0H = screen.P[nominal[0], j] * screen.H[j]
        with np.errstate(all="ignore"):
            level = -np.log(np.abs(block.evaluate(X.T, 1j * screen.w[j]) * P0H))
        X = np.repeat(X, FALLBACK_GAINS_DB.size, axis=0)
        X[:, 0] = np.repeat(level, FALLBACK_GAINS_DB.size) + np.tile(FALLBACK_GAINS_DB / 20 * np.log(10), level.size)
        X = X[np.isfinite(X[:, 0])]
    guess = prefilter_guess(layout, wd)
    full = [np.concatenate([xg, guess]) for xg in X]
    region = Region(nominal, np.arange(screen.w.size))

    def worst_db(x: np.ndarray, where: Region | None) -> float:
        return max(_db(problem.specs[k], e.worst) for k, e in enumerate(screen.excess(layout, x, where)))

    def unstable(xg: np.ndarray, rows: np.ndarray | None) -> int:
        try:
            return int(np.sum(~(screen.max_real_part(block.to_tf(xg), rows) <= -problem.grid.min_decay)))
        except NotRational:
            return 0

    first = sorted(range(len(full)), key=lambda i: (unstable(X[i], nominal) > 0, worst_db(full[i], region)))
    distinct: list[int] = []
    for i in first:
        if len(distinct) >= FALLBACK_FULL * n:
            break
        if all(np.linalg.norm(X[i] - X[j]) >= NEAR for j in distinct):
            distinct.append(i)
    second = sorted(distinct, key=lambda i: (unstable(X[i], None), worst_db(full[i], None)))
    return [layout.clip(full[i]) for i in second[:n]]


def _db(spec, excess: float) -> float:
    """A spec's excess in dB (tracking's already is; a magnitude spec's is a ratio minus 1)."""
    if spec.kind == "tracking" or not np.isfinite(excess):
        return excess
    return float(20 * np.log10(max(1 + excess, 1e-300)))
