"""Margin continuation: a design that passed the sampled check is re-solved with the NLP's margins shrunk.

The exchange loop's NLP holds every constraint MARGIN_DB (0.02 dB) to spare, and a tracking constraint at most
5 % of the window between its bounds, so that the dense certificate, which has no margin, passes between
working points. On a narrow feasible ridge those margins decide where the design ends. From a certified
design, the loop is resumed (its working set, screen plants and multipliers) at each level of LEVELS in turn,
the margins shrinking geometrically down to the certificate's own tolerance; a level's design is kept only if
it passes the screen and the sampled certificate and is better than the level before (:func:`.incumbent.rank`),
and the continuation stops at the first level not kept. The caller proves the levels kept from the largest
margin down (at a tracking margin of 1e-8 dB the interval proof may not close) and keeps a smaller margin's
design only if it stands, is better, and is proved unless the one before was not (:mod:`.solve`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..lti.design import Design
from ..problem.model import Problem
from ..verify.sampled import TOLERANCE, Report
from . import exchange, nlp
from . import incumbent as inc
from .screen import Screen
from .structure import Layout

CERTIFICATE_DB = float(20 * np.log10(1 + TOLERANCE))  # the sampled certificate's tolerance on a magnitude spec, in dB
LEVELS = (exchange.Margin(0.002, 0.005), exchange.Margin(CERTIFICATE_DB, 0.0005))  # after the default's
# A level whose margin (log-squared units) is not above IPOPT's relaxation of the constraint bounds is not tried: a
# working pair may stay violated by up to the relaxation, the screen finds it again each round, and the loop ends
# "not screened" (the certificate's tolerance is 2e-9 against the relaxation's 1e-8: the pump's loop went 8 rounds
# at +3.5e-8 dB; in 14 solves of the bundled problems it was never kept). With the relaxation off, dc_motor's and
# the tests' ridge's last levels were kept, 0.017 and 0.003 dB lower, after 8-10 rounds.
NOT_TRIED = "not tried (below the NLP's bound relaxation)"


@dataclass
class Level:
    """One level of the continuation: its margin, the exchange loop's result and, when kept, design and
    certificate. ``status``: "kept", "not screened", "certificate failed", "not better" or NOT_TRIED."""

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
        if margin.log2 <= nlp.BOUND_RELAX:
            out.append(Level(margin, NOT_TRIED, float(last.objective), 0.0))
            if progress:
                progress(f"margin {margin.db:.2g} dB: not tried ({margin.log2:.2g} in the NLP's log-squared units, "
                         f"IPOPT relaxes the bounds by {nlp.BOUND_RELAX:g})")
            break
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
