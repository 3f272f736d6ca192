"""The interval proof inside ``solve`` (issue 16, item 2): its counterexamples join the exchange loop, and a
status is earned by what ran.

Expected values come from formulas typed here and brute-force NumPy scans over the parameter box.
"""

from __future__ import annotations

import functools
import importlib

import numpy as np
import pytest

import qftopt
from qftopt.lti import design as dz
from qftopt.problem import loader as pb
from qftopt.synth import exchange
from qftopt.verify import sampled, verdict

solve_module = importlib.import_module("qftopt.synth.solve")



def A(q):
    """P = a(q) / (s + 1), q in [0, 1]; G = k/s. |S(jw)| = |jw (jw + 1)| / |k a - w^2 + jw| must stay below 0.2 up
    to 0.1 rad/s, which asks for k a large enough: the weakest plant is a = 0.5 at q = 0.3. The grid q = 0, 0.5, 1
    sees a = 0.68, 0.58, 1.48 only."""
    return 0.5 + 2 * (q - 0.3) ** 2


WEAKEST = {
    "name": "weakest_between_grid_points",
    "parameters": {"q": {"min": 0.0, "max": 1.0, "nominal": 0.0}},
    "plants": [{"name": "P", "tf": "(0.5 + 2*(q - 0.3)**2) / (s + 1)"}],
    "grid": {"design": [0.01, 0.1, 1.0, 10.0], "check": {"min": 0.01, "max": 100, "points": 400},
             "parameter_points": 3},
    "specs": [{"kind": "sensitivity", "bound": 0.2, "max_frequency": 0.1}],
    "controller": {"integrators": 1},
}


def sensitivity_peak(k: float, a: np.ndarray) -> float:
    """max |S(jw)| over w <= 0.1 rad/s and the plants ``a``, by a dense scan."""
    s = 1j * np.geomspace(1e-4, 0.1, 1001)[None, :]
    return float(np.max(np.abs(s * (s + 1) / (s**2 + s + k * np.asarray(a)[:, None]))))


def least_gain(a: float) -> float:
    """The smallest k with max |S| <= 0.2 for the plant a: |S| grows with w below 0.1 rad/s, so k solves
    |S(j0.1)| = 0.2 (bisection)."""
    lo, hi = 1e-3, 1e3
    for _ in range(200):
        mid = np.sqrt(lo * hi)
        lo, hi = (mid, hi) if sensitivity_peak(mid, [a]) > 0.2 else (lo, mid)
    return hi


def gain(design) -> float:
    g = design.controller
    assert g.zeros.size == 0 and list(g.poles) == [0.0]
    return float(g.gain)


def test_a_counterexample_of_the_proof_joins_the_working_set(monkeypatch):
    # a sampled check blind between grid points: no box search in the exchange loop, a grid-only certificate
    monkeypatch.setattr(exchange, "add_box_violators", lambda *args, **kw: 0)
    monkeypatch.setattr(solve_module, "certify", functools.partial(sampled.certify, box=False))
    k_min, k_grid = least_gain(0.5), least_gain(A(0.5))
    assert k_grid < k_min and sensitivity_peak(k_grid, [0.5]) > 0.2  # the grid alone is fooled
    sol = qftopt.solve(pb.from_dict(WEAKEST), starts=1, jobs=1, prove_time=30, bound_time=None)
    assert sol.status == "proved" and sol.refuted == 1
    k = gain(sol.design)
    assert sensitivity_peak(k, A(np.linspace(0, 1, 2001))) <= 0.2 * (1 + 1e-9)  # q = 0.3 is one of them
    assert k_min <= k <= k_min * 1.01  # the NLP's 0.02 dB margin above the least gain that meets the spec
    assert sol.report.proof["ok"] and sol.report.specs[0].proof == "proved"


def test_the_sampled_check_finds_that_plant_itself_and_no_proof_means_verified():
    sol = qftopt.solve(pb.from_dict(WEAKEST), starts=1, jobs=1, prove_time=None, bound_time=None)
    assert sol.status == "verified" and sol.ok and sol.report.proof is None and sol.refuted == 0
    assert sensitivity_peak(gain(sol.design), A(np.linspace(0, 1, 2001))) <= 0.2 * (1 + 1e-9)


def test_a_refuted_check_reports_the_counterexample_climbed_to_its_maximum():
    prob = pb.from_dict({**WEAKEST, "reference": {"controller": f"{float(least_gain(A(0.5)))!r}/s"}})
    design = dz.reference(prob)
    report = sampled.certify(prob, design, box=False)
    assert report.ok  # the grid passes
    verdict.prove(prob, design, report, 20.0)
    r = report.specs[0]
    assert report.status == "violated" and r.status == "violated" and r.proof == "violated"
    k = least_gain(A(0.5))
    assert r.worst == pytest.approx(sensitivity_peak(k, [0.5]), rel=1e-6)  # the worst plant, q = 0.3, at 0.1 rad/s
    assert r.at["parameters"]["q"] == pytest.approx(0.3, abs=1e-3) and r.at["frequency"] == pytest.approx(0.1)


def test_not_converged_never_says_infeasible(write_problem):
    text = """
name = "too_tight"
[[plants]]
name = "P"
tf = "1/(s + 1)**3"
[grid]
design = [0.1, 1.0, 10.0]
check = { min = 0.01, max = 100, points = 300 }
[[specs]]
kind = "sensitivity"
bound = 1.01
[controller]
integrators = 1
real_poles = 1
"""
    # |S| <= 1.01 everywhere is impossible for a loop of relative degree >= 2 (Bode's sensitivity integral)
    sol = qftopt.solve(qftopt.load_problem(write_problem(text)), starts=1, jobs=1, prove_time=None, bound_time=None)
    assert sol.status == "not converged" and not sol.ok and sol.design is None
    assert "infeasible" not in sol.status
    assert sol.describe().startswith("not converged")


def test_a_smaller_margins_design_that_its_proof_time_cannot_prove_leaves_the_proved_one(monkeypatch):
    problem = pb.from_dict(WEAKEST)
    k_min = least_gain(0.5)
    finer = qftopt.solve(problem, starts=1, jobs=1, prove_time=30, bound_time=None)
    assert finer.status == "proved" and finer.margin.db < exchange.MARGIN_DB  # the continuation's design is proved
    monkeypatch.setattr(solve_module, "FINER_PROOF_SHARE", 0.0)  # no time for a smaller margin's proof
    monkeypatch.setattr(solve_module, "FINER_PROOF_MIN", 0.0)
    coarse = qftopt.solve(problem, starts=1, jobs=1, prove_time=30, bound_time=None)
    assert coarse.status == "proved" and coarse.margin.db == exchange.MARGIN_DB
    # both meet the spec (brute force), and the 0.02 dB design has the larger gain of the two
    for sol in (finer, coarse):
        assert sensitivity_peak(gain(sol.design), A(np.linspace(0, 1, 2001))) <= 0.2 * (1 + 1e-9)
    assert k_min <= gain(finer.design) < gain(coarse.design) <= k_min * 1.01
