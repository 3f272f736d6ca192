"""DESIGN.json: what ``qftopt solve`` writes, for a solution or a plain design (:func:`save`).

Reading a design file is the boundary of :mod:`qftopt.lti.design` (:func:`qftopt.lti.design.load`), which
validates it; this module writes one, with the certificate, the metrics and the solver's account.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from ..lti.design import Design
from ..problem.model import Problem
from .metrics import design_metrics
from .reports import dumps

if TYPE_CHECKING:
    from ..synth import Solution


def solution_dict(problem: Problem, sol: Solution, starts: int | None = None, seed: int | None = None) -> dict:
    """The content of DESIGN.json for a solution (also for a failure: then without controller and prefilter).

    ``starts`` and ``seed`` are the solve's arguments, recorded in ``solver``.
    """
    runs = [{"start": r.start, "status": r.status, "objective": r.objective, "seconds": r.seconds,
             "rounds": [vars(x) for x in r.rounds]} for r in sol.starts]
    out = {"problem": problem.name, "status": sol.status, "reason": sol.reason,
           "objective": {"minimize": problem.objective.minimize}, **sampling_dict(problem)}
    if sol.design is not None:
        out.update(sol.design.to_dict())
        out["objective"]["value"] = sol.best.objective
        m = design_metrics(problem, sol.design, sol.family, problem.grid.check, store=sol.responses)
        out.update({"k_hf_db": m["k_hf_db"], "relative_degree": m["relative_degree"],
                    "high_frequency": problem.high_frequency,
                    "gain_at_high_frequency_db": m["gain_db"][f"{problem.high_frequency:g}"],
                    "metrics": m, "degenerate": sol.degenerate, "resolved": sol.resolved, "changes": sol.changes})
        if sol.lower_bound is not None:
            out["lower_bound"] = sol.lower_bound.to_dict(sol.best.objective)
    out["certificate"] = sol.report.to_dict() if sol.report is not None else None
    out["binding"] = sol.binding
    out["solver"] = {"starts_requested": starts, "seed": seed, "timings": sol.timings, "starts": runs,
                     "refuted_by_the_proof": sol.refuted,
                     "margin": sol.margin.to_dict() if sol.margin is not None else None, "margin_levels": sol.margins}
    return out


def sampling_dict(problem: Problem) -> dict:
    """``{"sampling": {"sample_time": ts, "prewarp": w}}`` for a sampled loop (what the design was checked with,
    and what ``qftopt export`` samples it with by default), else ``{}``."""
    s = problem.sampling
    return {} if s is None else {"sampling": {"sample_time": s.ts, "prewarp": s.prewarp}}


def design_dict(problem: Problem | None, design: Design) -> dict:
    """The content of DESIGN.json for a design alone; with the problem, also its metrics on the check family."""
    out = {"problem": problem.name if problem is not None else None, **design.to_dict()}
    if problem is not None:
        out.update(sampling_dict(problem))
        from ..qft.family import build

        family = build(problem, problem.grid.check_parameter_points)
        m = design_metrics(problem, design, family, problem.grid.check)
        out.update({"k_hf_db": m["k_hf_db"], "relative_degree": m["relative_degree"], "metrics": m})
    return out


def save(what: Solution | Design, path: str | Path, problem: Problem | None = None) -> Path:
    """Write DESIGN.json for a solution (``problem`` required) or for a design; readable by
    :func:`qftopt.lti.design.load` and ``qftopt check --design``."""
    if isinstance(what, Design):
        data = design_dict(problem, what)
    else:
        if problem is None:
            raise TypeError("save: a solution needs its problem")
        data = solution_dict(problem, what)
    p = Path(path)
    p.write_text(dumps(data) + "\n", encoding="utf-8")
    return p
