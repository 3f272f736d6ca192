"""What a check of a design concludes: the statuses, and the interval proof joined to the sampled certificate.

- ``proved``: the interval branch and bound (:mod:`qftopt.verify.rigorous`) closed every spec and closed-loop
  stability over the whole parameter box and band, and the exact checks (the prefilter's poles, max_hf_gain)
  hold;
- ``verified``: the sampled check (:mod:`qftopt.verify.sampled`: the dense grid and the box search) passed, and
  the proof did not close within its budget (each spec's unresolved fraction is in the report) or did not run;
- ``violated``: a point (plant, parameters, frequency) where a spec fails, or an unstable closed loop, found by
  either check;
- for a synthesis (:mod:`qftopt.synth.solve`): ``not converged`` when no design passed, with the specs that bind;
  ``infeasible`` would need a proof that no controller of the structure meets the specs, which qftopt does not
  construct, so it never says it (a local search that IPOPT calls infeasible from every start is ``not converged
  (locally infeasible from N starts)``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # the statuses are read by the CLI's report rendering, which needs no scipy.optimize
    from ..lti.design import Design
    from ..problem.model import Problem
    from .boxsearch import BoxPoint
    from .sampled import Report

PROVED, VERIFIED, VIOLATED, NOT_CONVERGED = "proved", "verified", "violated", "not converged"
PROVE_TIME = 120.0  # s: the default budget of the proof, in ``check`` and inside ``solve``
# s: the default budget of the lower bound that ``solve`` computes after the proof (qftopt.synth.lowerbound), a
# sixth of PROVE_TIME: kept here beside it so that the CLI's parser reads it without importing the optimiser
BOUND_TIME = 20.0
POLISH_TIME = 3.0  # s: the default budget of solve's feasible polish (qftopt.synth.polish), for the same reason


def prove(problem: Problem, design: Design, report: Report, time_limit: float, progress: bool = False,
          jobs: int = 1, pmap=None) -> list[tuple[int | None, BoxPoint]]:
    """Run the interval proof on ``design``, whose sampled ``report`` passed, within ``time_limit`` seconds of wall
    time on ``jobs`` worker processes (``pmap`` as in :func:`qftopt.verify.rigorous.prove`), and join its outcome
    to ``report`` (:func:`join`). Returns the violations it found (see :func:`join`)."""
    from .rigorous import prove as branch_and_bound

    proof = branch_and_bound(problem, design, time_limit, progress=progress, jobs=jobs, pmap=pmap)
    return join(problem, design, report, proof)


def join(problem: Problem, design: Design, report: Report, proof) -> list[tuple[int | None, BoxPoint]]:
    """Join a :class:`qftopt.verify.rigorous.RigorousReport` to the sampled ``report`` (in place).

    Each spec gets the proof's outcome and unresolved fraction. A violation the proof finds (a box centre where
    the NumPy backend exceeds the bound) is climbed to its local maximum (:func:`qftopt.verify.boxsearch.climb`)
    and becomes the spec's worst point; an unstable closed loop makes the report unstable.

    Returns
    -------
    The violations as (spec index, point), the index None for an unstable closed loop (the point's frequency is
    then the imaginary part of the pole and its excess the real part's distance right of -min_decay).
    """
    from . import boxsearch as bx
    from .sampled import reported

    report.proof = proof.to_dict()
    names = [m.name for m in problem.plants]
    responses = bx.Responses.of(design, problem)
    found: list[tuple[int | None, BoxPoint]] = []
    for k, (r, o) in enumerate(zip(report.specs, proof.specs)):
        r.proof, r.left = o.status, float(o.left)
        if o.status != "violated":
            continue
        p = o.point
        start, top = bx.climb(problem, responses, k, names.index(p["plant"]), p["parameters"], p["frequency"])
        if not np.isfinite(start):  # e.g. a box centre at w = 1e-309, where the responses overflow
            r.proof = report.proof["specs"][k]["status"] = "unresolved"
            report.notes.append(f"{r.name}: the proof's counterexample at {p['frequency']:.4g} rad/s does not "
                                "evaluate to a finite excess in floating point; not taken as a violation")
            continue
        found.append((k, top))
        r.ok = False
        r.worst, _, r.margin_db = (float(v) for v in reported(problem.specs[k], top.excess))
        r.at = {"plant": p["plant"], "parameters": dict(top.parameters), "frequency": float(top.frequency)}
    st = proof.stability
    if st.status == "violated":
        p = st.point
        found.append((None, bx.BoxPoint(names.index(p["plant"]), dict(p["parameters"]), float(p["frequency"]),
                                        float(p["excess"]))))
        report.stable = False
        report.unstable_plants = max(report.unstable_plants, 0) + 1
        params = ", ".join(f"{k}={v:.4g}" for k, v in p["parameters"].items())
        report.notes.append(f"the interval proof finds a closed-loop pole {p['excess']:.3g} right of "
                            f"Re s = -{problem.grid.min_decay:.3g} at {p['plant']} ({params})")
    report.ok = bool(report.ok and not found)
    return found


def unresolved(report: Report) -> list[tuple[str, float, str]]:
    """(spec name or "closed-loop stability", fraction of box x band left, why) for what the proof did not close."""
    if report.proof is None:
        return []
    outcomes = [*report.proof["specs"], report.proof["stability"]]
    return [(o["name"], float(o["left"]), o["reason"]) for o in outcomes if o["status"] == "unresolved"]
