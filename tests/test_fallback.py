"""When the global stage finds no start, ``solve`` still runs the exchange loop from fallback starts (the controllers
of a small scan nearest to meeting the specs) and, if none converges, reports ``not converged`` with the loop's
binding specs, never ``infeasible``. The stage is made to find nothing (its test is conservative: the design
frequencies, the nominal loop, discretised bounds), so that the fallback alone is tested."""

from __future__ import annotations

import numpy as np

import qftopt
from qftopt.problem import loader as pb
from qftopt.synth import shaping

TOO_TIGHT = {"name": "too_tight", "plants": [{"name": "P", "tf": "1/(s + 1)**3"}],
             "grid": {"design": [0.1, 1.0, 10.0], "check": {"min": 0.01, "max": 100, "points": 300}},
             "specs": [{"kind": "sensitivity", "bound": 1.01}], "controller": {"integrators": 1, "real_poles": 1}}


def no_stage_start(monkeypatch) -> None:
    monkeypatch.setattr(shaping, "run", lambda *a, **k: shaping.StageResult([], 4096, 0, 0, 0.0, np.inf,
                                                                            ["sensitivity[0]"]))


def test_with_no_start_from_the_stage_the_fallback_runs_and_names_the_binding_specs(monkeypatch):
    """|S| <= 1.01 at every frequency is impossible for a loop of relative degree >= 2 (Bode's sensitivity
    integral), so no start can converge: the loop ran (rounds, a finite excess at a frequency of the check band)."""
    no_stage_start(monkeypatch)
    lines = []
    sol = qftopt.solve(pb.from_dict(TOO_TIGHT), starts=2, jobs=1, prove_time=None, bound_time=None,
                       progress=lines.append)
    assert sol.status == "not converged" and sol.design is None and "infeasible" not in sol.status
    assert "fallback starts" in sol.reason and any("fallback starts" in line for line in lines)
    assert sol.starts and all(r.rounds for r in sol.starts)  # the exchange loop ran from each start
    b = sol.binding[0]
    assert b["spec"] == "sensitivity[0]" and 0.01 <= b["frequency"] <= 100 and b["excess"] > 0
