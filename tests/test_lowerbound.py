"""The lower bound against independent optima: a brute-force NumPy scan of a two-parameter controller, the Routh
limit of a static gain, and certified designs of bundled problems (whose objectives it must never exceed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from qftopt.lti.design import Design, load
from qftopt.lti.tf import TF
from qftopt.problem import loader as pb
from qftopt.synth.lowerbound import lower_bound
from qftopt.verify.sampled import certify

ROOT = Path(__file__).resolve().parents[1]
DB = 20 / np.log(10)

# a PI controller G = k (s + z)/s on second-order lags: the objective k_hf = k, two parameters (k, z)
PI_LAG = """
name = "pi_lag"
[parameters]
K = { min = 1.0, max = 2.0 }
tau = { min = 0.1, max = 0.5 }
[[plants]]
name = "P"
tf = "K / ((s + 1)*(tau*s + 1))"
[grid]
design = [0.05, 0.1, 0.2, 0.5, 1, 2, 5, 10]
check = { min = 0.001, max = 1000, points = 400 }
parameter_points = 3
[[specs]]
kind = "stability"
bound = 1.3
[[specs]]
kind = "sensitivity"
bound = "2*s/(s + 1)"
[controller]
integrators = 1
real_zeros = 1
box = [0.01, 100]
[prefilter]
[objective]
minimize = "hf_gain"
"""


def brute_pi(z: np.ndarray) -> np.ndarray:
    """For each zero z, the lowest k (to 1e-6 relative) for which G = k (s + z)/s meets both specs at every check
    frequency for every grid plant (the nominal K = 1.5, tau = 0.3 and the 3 x 3 grid) with a stable closed loop:
    s(s + 1)(tau s + 1) + K k (s + z) is Hurwitz iff (1 + tau)(1 + K k) > tau K k z (Routh). inf if none."""
    w = np.geomspace(0.001, 1000, 400)
    K, tau = np.meshgrid(np.linspace(1, 2, 3), np.linspace(0.1, 0.5, 3))
    K, tau = np.append(1.5, K.ravel()), np.append(0.3, tau.ravel())
    s = 1j * w[None, None, :]
    P = K[None, :, None] / ((s + 1) * (tau[None, :, None] * s + 1))
    W = np.abs(2 * s / (s + 1))

    def ok(k, zz):  # k, zz (n,) -> (n,)
        L = k[:, None, None] * (s + zz[:, None, None]) / s * P
        spec = np.all(np.abs(L / (1 + L)) <= 1.3, axis=(1, 2)) & np.all(np.abs(1 / (1 + L)) <= W, axis=(1, 2))
        routh = np.all((1 + tau) * (1 + K * k[:, None]) > tau * K * k[:, None] * zz[:, None], axis=1)
        return spec & routh

    ks = np.geomspace(1e-3, 1e3, 61)
    f = np.stack([ok(ks, np.full(ks.size, zz)) for zz in z])
    j = np.argmax(f, axis=1)
    lo, hi = np.where(j > 0, ks[np.maximum(j - 1, 0)], ks[0] / 10), ks[j]
    for _ in range(25):  # the first feasible gain, between the last infeasible one of the scan and the first feasible
        m = np.sqrt(lo * hi)
        good = ok(m, z)
        lo, hi = np.where(good, lo, m), np.where(good, m, hi)
    return np.where(f.any(axis=1), hi, np.inf)


def test_bound_matches_a_brute_force_scan_of_a_pi_controller(tmp_path):
    path = tmp_path / "pi_lag.toml"
    path.write_text(PI_LAG)
    problem = pb.load(path)
    z = np.geomspace(0.01, 100, 81)
    k = brute_pi(z)
    i = int(np.argmin(k))
    best = np.log(k[i])
    lb = lower_bound(problem, seconds=600, max_boxes=4000)  # a box budget: the same result at any load
    assert lb.status == "closed"
    assert lb.value <= best + 1e-9  # the scan's optimum is a design: the bound never exceeds it
    assert lb.value >= best - 0.2 / DB  # and the relaxation is tight here
    # the scan's design passes the certificate too (with 0.01 dB to spare for the peaks between grid frequencies)
    design = Design(TF(np.array([-z[i]]), np.array([0.0]), k[i] * 1.001), TF(np.zeros(0), np.zeros(0), 1.0))
    assert certify(problem, design).ok


def test_bound_of_a_static_gain_on_an_unstable_family_is_the_routh_limit():
    """problems/unstable_family.toml: stable iff k C a > 2.5 (Routh); at w = 0 the margin |T| <= 2.1 then needs
    k C a/(k C a - 2.5) <= 2.1, so C >= 2.5 * 2.1 / (1.1 * min k a) = 47.727 (the file's own derivation)."""
    problem = pb.load(ROOT / "problems" / "unstable_family.toml")
    lb = lower_bound(problem, seconds=600, max_boxes=400)
    limit = np.log(2.5 * 2.1 / (1.1 * 0.1))
    assert lb.status == "closed"
    assert limit - 0.05 / DB <= lb.value <= limit
    design = Design(TF(np.zeros(0), np.zeros(0), np.exp(limit) * 1.001), TF(np.zeros(0), np.zeros(0), 1.0))
    assert certify(problem, design).ok


@pytest.mark.parametrize("name, design", [("qft_toolbox_ex2", "qft_toolbox_ex2"), ("pump_actuator", "pump_actuator")])
def test_bound_never_exceeds_a_certified_design(name, design):
    problem = pb.load(ROOT / "problems" / f"{name}.toml")
    d = load(ROOT / "docs" / "designs" / f"{design}.json")
    assert certify(problem, d).ok
    g = d.controller
    if problem.objective.minimize == "hf_gain":
        objective = np.log(g.gain)
    else:
        objective = np.log(abs(g.freqresp(problem.objective.frequency)))
    lb = lower_bound(problem, seconds=600, max_boxes=60)
    assert lb.value <= objective
    assert lb.status in ("closed", "unfinished")
    assert ("unfinished" in lb.describe()) == (lb.status == "unfinished")


def test_objectives_without_a_bound_say_so():
    problem = pb.load(ROOT / "problems" / "mass_spring.toml")  # minimize = noise_effort
    lb = lower_bound(problem, seconds=1)
    assert lb.status == "unsupported" and lb.value == -np.inf
    assert "no lower bound" in lb.describe()
    # a sampled controller runs as G(j c tan(wT/2)) with a hold: the continuous rows do not hold for it
    sampled = lower_bound(pb.load(ROOT / "problems" / "pump_actuator_sampled.toml"), seconds=1)
    assert sampled.status == "unsupported" and sampled.value == -np.inf
    assert "sampled controller" in sampled.describe() and sampled.to_dict()["note"] == "a sampled controller"


def test_solve_reports_the_bound_and_the_gap(tmp_path):
    """qftopt.solve with a bound budget: the bound never exceeds the brute-force scan's optimum nor the design's own
    k_hf (the design is certified), the gap is their difference, and the line and DESIGN.json say both."""
    import qftopt
    from qftopt.studies.designfile import solution_dict

    path = tmp_path / "pi_lag.toml"
    path.write_text(PI_LAG)
    problem = pb.load(path)
    best = np.log(brute_pi(np.geomspace(0.01, 100, 81)).min())
    sol = qftopt.solve(problem, starts=1, jobs=1, prove_time=None, bound_time=30)
    assert sol.ok
    lb = sol.lower_bound
    k_hf = np.log(sol.design.controller.gain)
    assert lb is not None and lb.status in ("closed", "unfinished")
    assert lb.value <= best + 1e-9 and lb.value <= k_hf
    line = sol.gap_line()
    assert f"objective k_hf = {DB * k_hf:.3f} dB, lower bound {DB * lb.value:.3f} dB" in line
    assert f"(gap {DB * (k_hf - lb.value):.3f} dB)" in line
    assert ("best node bound" in line) == (lb.status == "unfinished")
    got = solution_dict(problem, sol)["lower_bound"]
    assert got["value_db"] == pytest.approx(DB * lb.value) and got["gap_db"] == pytest.approx(DB * (k_hf - lb.value))
    assert got["best_node_bound"] == (lb.status == "unfinished")
    assert qftopt.solve(problem, starts=1, jobs=1, prove_time=None, bound_time=None).lower_bound is None


def test_a_delay_loop_gets_a_bound_without_stability_plants(tmp_path):
    """exp(-T s) has no pole list, so no plant's closed loop can be tested by zero exclusion: the bound is then of
    the magnitude rows alone (still a relaxation), says so (no stability plants), and stays below the k_hf of a
    certified design, G = (s + 1)/s (L = K exp(-tau s)/s: crossover at K rad/s with 67 degrees of phase margin)."""
    path = tmp_path / "delay.toml"
    path.write_text(PI_LAG.replace('tf = "K / ((s + 1)*(tau*s + 1))"', 'tf = "K*exp(-tau*s)/(s + 1)"')
                    .replace("tau = { min = 0.1, max = 0.5 }", "tau = { min = 0.1, max = 0.2 }"))
    problem = pb.load(path)
    design = Design(TF(np.array([-1.0]), np.array([0.0]), 1.0), TF(np.zeros(0), np.zeros(0), 1.0))
    assert certify(problem, design).ok
    lb = lower_bound(problem, seconds=600, max_boxes=60)
    assert lb.stability_plants == 0 and lb.status in ("closed", "unfinished")
    assert lb.value <= 0.0  # log k_hf of the design
