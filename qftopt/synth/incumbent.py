"""The incumbent of a solve: the best certified design so far, which a later result replaces only when it is
certified and better.

Candidates (the starts' screened results, and a warm start's own design) are ordered by :func:`rank`: with
``hf_gain``, a design with a corner at the box's top edge comes after every design without one (such a corner
lowers k_hf without a better loop, :mod:`.degenerate`), then by objective. A candidate is examined only when its
rank is below the incumbent's by more than IMPROVE, and the design it ends as (certified, resolved, proved or
refuted and re-solved) replaces the incumbent only if its own rank is below the incumbent's: a refutation that
raises a design's objective cannot make the solve end worse than a certified design already in hand, and a
warm start from a certified design never ends worse than that design.
"""

from __future__ import annotations

import numpy as np

from ..problem.model import Problem
from . import degenerate, exchange, nlp
from .structure import Layout

IMPROVE = 1e-9  # natural log units of the objective: a result must be better by more than this to replace


def rank(problem: Problem, layout: Layout, x: np.ndarray, objective: float) -> tuple[bool, float]:
    """The order of candidates and incumbents: (a top-edge corner under ``hf_gain``, objective); lower is better."""
    edge = problem.objective.minimize == "hf_gain" and degenerate.has_top_edge(layout, x)
    return bool(edge), float(objective)


def better(a: tuple[bool, float], b: tuple[bool, float] | None) -> bool:
    """Whether rank ``a`` beats rank ``b`` (None: no incumbent) by more than IMPROVE."""
    return b is None or a[0] < b[0] or (a[0] == b[0] and a[1] < b[1] - IMPROVE)


def initial_candidate(problem: Problem, layout: Layout, x_init: np.ndarray, first: exchange.StartResult,
                      x_ref: np.ndarray | None, margin: exchange.Margin | None = None) -> exchange.StartResult:
    """The warm start's own design as a candidate (start -1), with the working set and box plants of ``first``,
    the exchange loop that began from it (so that a refutation of the design resumes from those). ``margin``: the
    NLP margin the design was solved with (None: a design given)."""
    obj = problem.objective
    value = float(nlp.objective_expr(layout, obj.minimize, x_init, obj.frequency, x_ref))
    return exchange.StartResult(-1, "screened", np.asarray(x_init, dtype=float), value, [], [], 0.0,
                                first.working_set, first.added, margin=margin)


def stood_rank(problem: Problem, layout: Layout, r: exchange.StartResult, resolved: dict) -> tuple[bool, float]:
    """The rank of a design that stands (``r``: its result). Under ``hf_gain`` a design whose top-edge corners
    were removed (``resolved``, then ``r`` is in the reduced layout) ranks as the candidate it came from: with a
    top-edge corner, at its objective before the removal. Otherwise by its own objective (only ``hf_gain`` reads
    ``layout``, the problem's)."""
    if resolved and problem.objective.minimize == "hf_gain":
        return True, float(resolved["objective_before"])
    return rank(problem, layout, r.x, r.objective)
