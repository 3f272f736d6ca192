"""When the global stage finds no start, ``solve`` still runs the exchange loop from fallback starts (the controllers
of a small scan nearest to meeting the specs) and, if none converges, reports ``not converged`` with the loop's
binding specs, never ``infeasible``. The stage is made to find nothing (its test is conservative: the design
frequencies, the nominal loop, discretised bounds), so that the fallback alone is tested."""

from __future__ import annotations

import importlib

import numpy as np

import qftopt
from qftopt.problem import loader as pb
from qftopt.synth import shaping

TOO_TIGHT = {"name": "too_tight", "plants": [{"name": "P", "tf": "1/(s + 1)**3"}],
             "grid": {"design": [0.1, 1.0, 10.0], "check": {"min": 0.01, "max": 100, "points": 300}},
             "specs": [{"kind": "sensitivity", "bound": 0.4}, {"kind": "stability", "bound": 0.4}],
             "controller": {"integrators": 1, "real_poles": 1}}


def no_stage_start(monkeypatch) -> None:
    monkeypatch.setattr(shaping, "run", lambda *a, **k: shaping.StageResult([], 4096, 0, 0, 0.0, np.inf,
                                                                            ["sensitivity[0]"]))


def test_with_no_start_from_the_stage_the_fallback_runs_and_names_the_binding_specs(monkeypatch):
    """|S| <= 0.4 and |T| <= 0.4 at one frequency are impossible for any loop (S + T = 1, so 1 <= |S| + |T|), so
    no start can converge: the loop ran (rounds, a finite excess at a frequency of the check band)."""
    no_stage_start(monkeypatch)
    lines = []
    sol = qftopt.solve(pb.from_dict(TOO_TIGHT), starts=2, jobs=1, prove_time=None, bound_time=None,
                       progress=lines.append)
    assert sol.status == "not converged" and sol.design is None and "infeasible" not in sol.status
    assert "fallback starts" in sol.reason and any("fallback starts" in line for line in lines)
    assert sol.starts and all(r.rounds for r in sol.starts)  # the exchange loop ran from each start
    b = sol.binding[0]
    assert b["spec"] in ("sensitivity[0]", "stability[1]") and 0.01 <= b["frequency"] <= 100 and b["excess"] > 0


def test_the_reduced_structures_solves_take_no_fallback(monkeypatch):
    """The reduced structures' solves only supply a start: with no stage start anywhere, the fallback runs once,
    for the problem's own structure (one real zero and pole on the controller: one reduced structure)."""
    no_stage_start(monkeypatch)
    solve_module = importlib.import_module("qftopt.synth.solve")  # the module; qftopt.synth.solve is the function
    calls = []
    real = solve_module.fallback_points
    monkeypatch.setattr(solve_module, "fallback_points", lambda problem, *a, **k: calls.append(
        problem.controller.real_zeros) or real(problem, *a, **k))
    problem = pb.from_dict({**TOO_TIGHT, "controller": {"integrators": 1, "real_zeros": 1, "real_poles": 2}})
    sol = qftopt.solve(problem, starts=1, jobs=1, prove_time=None, bound_time=None)
    assert sol.status == "not converged"
    assert calls == [1]  # the full structure's, not the reduced one's (0 zeros)
