"""A richer structure never ends worse than the structures it contains: it starts from their designs.

A block with a real zero and a real pole contains the block with one of each fewer: the smaller block's
controller is the richer one's with the extra zero cancelling the extra pole (:func:`.start.embed`). Yet a
cold solve of the richer structure may end worse (its global stage and exchange loop go elsewhere). So the
structures one real zero and pole smaller (the controller's, then the prefilter's) are solved first, with the
same starts and seed, no proof, no bound and no fallback starts, and the best of their verified designs, embedded, is one more
start of the richer solve: the incumbent (:mod:`.incumbent`) makes it end at least as well as that design.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from ..errors import ProblemError
from ..problem.model import Problem
from .exchange import Margin
from .start import design_point
from .structure import Layout


def reductions(problem: Problem) -> list[Problem]:
    """The problem with one real zero and one real pole fewer on the controller, then on the prefilter (each
    block that has both); none for ``nearest_reference`` (its [reference] has the problem's structure)."""
    if problem.objective.minimize == "nearest_reference":
        return []
    out = []
    for which in ("controller", "prefilter"):
        st = getattr(problem, which)
        if st.real_zeros >= 1 and st.real_poles >= 1:
            smaller = dataclasses.replace(st, real_zeros=st.real_zeros - 1, real_poles=st.real_poles - 1)
            out.append(dataclasses.replace(problem, reference=None, **{which: smaller}))
    return out


def reduced_start(problem: Problem, layout: Layout, solve: Callable, starts: int, seed: int, jobs: int,
                  progress=None) -> tuple[np.ndarray, Margin] | None:
    """The best verified design of :func:`reductions` (``solve``: :func:`.solve.solve`), embedded in
    ``layout`` (the problem's), with the NLP margin it was solved at; None if there is no reduction, none is
    verified, or none embeds (e.g. a design whose corners at the box edge were removed)."""
    best = None
    for smaller in reductions(problem):
        tag = "/".join(f"{w} z{getattr(smaller, w).real_zeros} p{getattr(smaller, w).real_poles}"
                       for w in ("controller", "prefilter"))
        say = None if progress is None else (lambda msg, tag=tag: progress(f"[{tag}] {msg}"))
        try:
            sol = solve(smaller, starts=starts, seed=seed, jobs=jobs, progress=say, prove_time=None,
                        bound_time=None, reduced=False, fallback=False)  # a start only: no fallback for it
        except ProblemError:
            continue
        x = design_point(layout, sol.design) if sol.ok else None
        if progress:
            progress(f"the structure {tag}: {sol.describe()}"
                     + ("" if x is None else f", objective {sol.best.objective:.6g}: one more start"))
        if x is not None and (best is None or sol.best.objective < best[0]):
            best = (sol.best.objective, x, sol.margin)
    return None if best is None else best[1:]
