"""Margin continuation: a design that passed the sampled check is re-solved with the NLP's margins shrunk.

The exchange loop's NLP holds every constraint MARGIN_DB (0.02 dB) to spare, and a tracking constraint at most
5 % of the window between its bounds, so that the dense certificate, which has no margin, passes between
working points. On a narrow feasible ridge those margins decide where the design ends. From a certified
design, the loop is resumed (its working set, screen plants and multipliers) at each level of LEVELS in turn
(the margins shrunk tenfold); a level's design is kept only if it passes the screen and the sampled certificate
and is better than the level before (:func:`.incumbent.rank`), and the continuation stops at the first level not
kept. The feasible polish (:mod:`.polish`) then goes on from the best level kept. The caller proves the levels
kept from the largest margin down (at a vanishing margin the interval proof may not close) and keeps a smaller
margin's design only if it stands, is better, and is proved unless the one before was not (:mod:`.solve`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..lti.design import Design
from ..problem.model import Problem
from ..verify.sampled import Report
from . import exchange
from . import incumbent as inc
from .screen import Screen
from .structure import Layout

# after the default's. A last level at the certificate's own tolerance (1e-9, 0.05 % of the window) was never
# kept on a bundled problem (its loop never passed the screen; up to 6 s under load); the feasible polish
# (:mod:`.polish`) goes on from the best level kept instead
LEVELS = (exchange.Margin(0.002, 0.005),)


@dataclass
class Level:
    """One level of the continuation: its margin, the exchange loop's result and, when kept, design and
    certificate. ``status``: "kept", "not screened", "certificate failed" or "not better"."""

    margin: exchange.Margin
    status: str
    objective: float
    seconds: float
    result: exchange.StartResult | None = None
    design: Design | None = None
    report: Report | None = None

    def to_dict(self) -> dict:
        return {**self.margin.to_dict(), "status": self.status, "objective": self.objective,
                "seconds": self.seconds}


def continuation(problem: Problem, layout: Layout, screen: Screen, r: exchange.StartResult,
                 check: Callable[[exchange.StartResult], tuple[Design, Report]], x_ref: np.ndarray | None = None,
                 progress=None) -> list[Level]:
    """The levels of LEVELS with a margin below ``r``'s (every level for a design given, margin None), each
    resumed from the one before (first ``r``, a result that passed the sampled check), up to the first level not
    kept. ``check`` maps a screened result to its design and certificate.

    Returns the levels tried, in order; the last kept is the best.
    """
    out = []
    last = r
    for margin in LEVELS:
        if last.margin is not None and margin.db >= last.margin.db and margin.share >= last.margin.share:
            continue
        t0 = time.perf_counter()
        got = exchange.resume(problem, layout, screen, last, [], x_ref, progress, margin=margin)
        level = Level(margin, "not screened", float(got.objective), 0.0, got)
        if got.status == "screened":
            level.design, level.report = check(got)
            if not level.report.ok:
                level.status = "certificate failed"
            elif inc.better(inc.rank(problem, layout, got.x, got.objective),
                            inc.rank(problem, layout, last.x, last.objective)):
                level.status, last = "kept", got
            else:
                level.status = "not better"
        level.seconds = time.perf_counter() - t0
        out.append(level)
        if progress:
            progress(f"margin {margin.db:.2g} dB (tracking {100 * margin.share:.2g} % of the window): "
                     f"{level.status}, objective {level.objective:.6g} ({level.seconds:.1f} s)")
        if level.status != "kept":
            break  # a smaller margin from the same design fares no better
    return out
