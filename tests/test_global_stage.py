"""The global stage (bounds-first loop shaping) and cold starts: synthesis from the specifications alone.

Independent routes: a gain interval derived by hand for a plant 1/s under a pure-gain controller,
closed-loop poles by numpy.roots for the Nyquist gain test, and numpy evaluations of the specs over
parameter grids for the cold-start solves.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import ROOT, ex2_peaks, run_cli

from qftopt.problem import loader as pb
from qftopt.qft import family as fam
from qftopt.synth import nyquist, shaping, stablegains
from qftopt.synth.structure import Layout
from qftopt.synth.windows import window_bounds

INTEGRATOR = """
name = "integrator"
[parameters]
a = {{ min = 1.0, max = 1.0 }}
[[plants]]
name = "P"
tf = "a/s"
[sensor]
tf = "1"
[grid]
design = [{w_lo}, 1.0, 3.0, {w_hi}]
check = {{ min = 0.01, max = 1000, points = 400 }}
parameter_points = 1
[[specs]]
kind = "input_disturbance"
bound = {beta}
[[specs]]
kind = "control_effort"
bound = {c}
[controller]
[prefilter]
[objective]
minimize = "hf_gain"
"""


def test_gain_interval_of_a_pure_gain_on_an_integrator(write_problem):
    """P = 1/s, G = k: |P/(1+L)| = 1/sqrt(w^2+k^2) <= beta and |G/(1+L)| = k w/sqrt(w^2+k^2) <= c at the
    design frequencies give k >= sqrt(1/beta^2 - w_lo^2) and k <= c w_hi/sqrt(w_hi^2 - c^2) (w_hi > c)."""
    w_lo, w_hi, beta, c = 0.1, 50.0, 0.05, 30.0
    prob = pb.load(write_problem(INTEGRATOR.format(w_lo=w_lo, w_hi=w_hi, beta=beta, c=c)))
    layout = Layout.of(prob.controller, prob.prefilter)
    family = fam.build(prob, 1)
    w = np.asarray(prob.grid.design)
    L1 = family.response(w)[family.nominal][None, :]  # the shape of a pure gain: G1 = 1
    phase = np.degrees(np.angle(L1))
    bounds = window_bounds(prob, family, w, phase)
    lo, hi = shaping.allowed_gains(bounds, L1, phase, stablegains.unstable_gains(prob, layout, family, np.zeros((1, 1))))
    k_min = np.sqrt(1 / beta**2 - w_lo**2)
    k_max = c * w_hi / np.sqrt(w_hi**2 - c**2)
    ok = ~np.isnan(lo[0])
    assert ok.sum() == 1
    assert 10 ** (lo[0][ok][0] / 20) == pytest.approx(k_min, rel=1e-6)
    assert 10 ** (hi[0][ok][0] / 20) == pytest.approx(k_max, rel=1e-6)


def test_nyquist_gain_test_agrees_with_closed_loop_poles():
    """For P = 1/(s+1)^3 and G = k, the closed loop s^3 + 3s^2 + 3s + 1 + k is stable for k < 8 (Routh);
    the crossing count must forbid exactly the gains above 8 (18.06 dB)."""
    w = np.geomspace(1e-3, 1e3, 2000)
    L1 = 1 / (1j * w + 1) ** 3
    phase = np.degrees(np.unwrap(np.angle(L1)))
    lo, hi = nyquist.forbidden_gains(phase[None], 20 * np.log10(np.abs(L1))[None])
    ok = ~np.isnan(lo[0])
    assert ok.sum() == 1 and hi[0][ok][0] == np.inf
    assert 10 ** (lo[0][ok][0] / 20) == pytest.approx(8.0, rel=1e-4)
    for k in (7.9, 8.1):  # numpy.roots, independently
        assert (np.roots([1, 3, 3, 1 + k]).real.max() < 0) == (k < 8)


def _without_reference(path) -> str:
    text = path.read_text()
    return text[: text.index("\n[reference]")] + "\n"


def _cold_solve(write_problem, tmp_path, name: str, *flags: str, status: str = "proved") -> dict:
    """``qftopt solve`` at default flags (and ``flags``) on a bundled problem with its [reference] removed; the
    DESIGN.json, whose status must be ``status``."""
    path = write_problem(_without_reference(ROOT / "problems" / f"{name}.toml"))
    out = tmp_path / f"{name}.json"
    code, stdout, stderr = run_cli(["solve", str(path), "-o", str(out), "--quiet", *flags])
    assert code == {"proved": 0, "verified": 4}[status], stdout + stderr
    d = json.loads(out.read_text())
    assert d["status"] == status
    return d


def test_toolbox_ex2_cold_start_is_verified_at_default_flags(write_problem, tmp_path):
    # the sampled check only: the proof of this problem's tracking spec takes longer than a unit test
    t_max, s_max = ex2_peaks(_cold_solve(write_problem, tmp_path, "qft_toolbox_ex2", "--no-prove", "--no-bound",
                                          status="verified"))
    assert t_max <= 1.2 * (1 + 1e-6) and s_max <= 2.0 * (1 + 1e-6)


def test_mass_spring_cold_start_is_proved_at_default_flags(write_problem, tmp_path):
    d = _cold_solve(write_problem, tmp_path, "mass_spring")
    w = np.geomspace(1e-3, 1e4, 20000)
    s = 1j * w
    num, den = d["controller"]["num"], d["controller"]["den"]
    G = np.polyval(num, s) / np.polyval(den, s)
    H = 1 / (0.01 * s + 1)
    for m in np.linspace(0.8, 1.2, 4):
        for c in np.geomspace(0.4, 2.0, 4):
            for kk in np.linspace(1.0, 4.0, 4):
                P = 1 / (m * s**2 + c * s + kk)
                L = G * P * H
                assert np.abs(L / (1 + L)).max() <= 1.3 * (1 + 1e-6)
                assert np.abs(1 / (1 + L)).max() <= 2.0 * (1 + 1e-6)
                assert np.abs(G / (1 + L)).max() <= 100 * (1 + 1e-6)
                low = w <= 0.1
                assert np.abs(P / (1 + L))[low].max() <= 0.1 * (1 + 1e-6)
                char = np.polyadd(np.polymul(np.polymul(den, [m, c, kk]), [0.01, 1.0]), num)
                assert np.roots(char).real.max() < 0


UNSTABLE = """
name = "unstable"
[parameters]
k = { min = 1.0, max = 10.0 }
a = { min = 0.1, max = 1.0 }
[[plants]]
name = "P"
tf = "k*(s + a)/(s**2 - 2.5)"
[grid]
design = [0.1, 0.5, 1, 2, 5, 10, 50, 100]
check = { min = 0.001, max = 10000, points = 3000 }
parameter_points = 5
[[specs]]
kind = "stability"
bound = 2.1
[controller]
[prefilter]
[objective]
minimize = "hf_gain"
"""


def test_open_loop_unstable_family_with_a_static_gain(write_problem, tmp_path):
    """P = k (s+a)/(s^2 - 2.5), G = C: the closed loop s^2 + kC s + (kCa - 2.5) is stable for every member
    iff C > 2.5/(k a) at k = 1, a = 0.1, i.e. C > 25; there L(0) = -C k a/2.5 = -x and |T(0)| = x/(x - 1)
    <= 2.1 needs x >= 2.1/1.1, so the smallest admissible gain is C = 25 * 2.1/1.1 = 47.73 (hand-derived)."""
    out = tmp_path / "unstable.json"
    code, stdout, stderr = run_cli(["solve", str(write_problem(UNSTABLE)), "-o", str(out), "--quiet"])
    assert code == 0, stdout + stderr
    d = json.loads(out.read_text())
    C = d["controller"]["gain"]
    c_min = 25 * 2.1 / 1.1
    assert c_min <= C <= c_min * 1.01  # at the bound, with the NLP's 0.02 dB margin
    # the lower bound on k_hf = C over the structure: closed, at most C, and at least the hand-derived c_min (less
    # the certificate's tolerance, which the relaxation grants)
    lb = d["lower_bound"]
    assert lb["status"] == "closed" and lb["quantity"] == "k_hf"
    assert 20 * np.log10(c_min) - 0.05 <= lb["value_db"] <= 20 * np.log10(C)
    assert lb["gap_db"] == pytest.approx(20 * np.log10(C) - lb["value_db"], abs=1e-9)
    assert f"lower bound {lb['value_db']:.3f} dB (gap {lb['gap_db']:.3f} dB)" in stdout
    for k in np.linspace(1, 10, 7):
        for a in np.linspace(0.1, 1, 7):
            assert np.roots([1, k * C, k * C * a - 2.5]).real.max() < 0


def test_a_pole_at_the_box_edge_is_removed_and_the_design_re_solved():
    """mass_spring's structure (integrator, 2 zeros, 2 poles, box up to 1000 rad/s) at a design whose second
    pole sits at 1000 rad/s: the reduced structure has one real pole, its design is certified, and k_hf is
    that of relative degree 0 (two zeros, one pole, one integrator)."""
    from qftopt.synth import degenerate, exchange
    from qftopt.synth.screen import Screen
    from qftopt.synth.solve import screen_frequencies

    prob = pb.load(ROOT / "problems" / "mass_spring.toml")
    layout = Layout.of(prob.controller, prob.prefilter)
    family = fam.build(prob, prob.grid.check_parameter_points)
    screen = Screen(prob, family, screen_frequencies(prob))
    x = np.log([0.96, 0.64, 0.64, 7.5, 1000.0])
    assert degenerate.has_top_edge(layout, x)
    start = exchange.StartResult(0, "screened", x, 0.0)
    got = degenerate.resolve(prob, layout, screen, family, start)
    assert got is not None and got.report.ok
    assert got.removed == ["G.pole[1]"]
    assert (got.problem.controller.real_poles, got.problem.controller.real_zeros) == (1, 2)
    g = got.design.controller
    assert (g.zeros.size, g.poles.size, int(np.sum(g.poles == 0))) == (2, 2, 1)
    assert np.all(np.abs(g.poles) < 1000 * (1 - 1e-3))  # no pole left at the edge


DELAY = """
name = "delay"
[parameters]
k = { min = 1.0, max = 2.0 }
T = { min = 0.1, max = 0.2 }
[[plants]]
name = "P"
tf = "k*exp(-T*s)/(s + 1)"
[grid]
design = [0.01, 0.1, 1, 2, 5, 10]
check = { min = 0.001, max = 1000, points = 1000 }
parameter_points = 3
[[specs]]
kind = "stability"
bound = 1.3
[controller]
integrators = 1
real_zeros = 1
real_poles = 1
[prefilter]
[objective]
minimize = "hf_gain"
"""


def test_a_delay_plant_is_verified_by_the_argument_principle(write_problem, tmp_path):
    """A loop with exp(-T s) has no pole list; the certificate counts its closed-loop roots by the argument
    principle (qftopt/verify/delay.py), so the solve ends verified (the interval proof has no enclosure of a
    delay). Cross-check with a different formula: the closed-loop poles of the design with an [8/8] Pade
    approximant of every corner plant's delay."""
    import json
    from math import factorial

    out = tmp_path / "delay.json"
    code, stdout, stderr = run_cli(["solve", str(write_problem(DELAY)), "-o", str(out), "--quiet", "--starts", "1"])
    assert code == 4 and out.exists(), stdout + stderr
    assert "argument principle" in stdout and stdout.splitlines()[-1].startswith("VERIFIED")
    assert "no interval enclosure" in json.loads(out.read_text())["certificate"]["proof"]["specs"][0]["reason"]
    g = json.loads(out.read_text())["controller"]
    c = [factorial(16 - i) * factorial(8) / (factorial(16) * factorial(i) * factorial(8 - i)) for i in range(9)]
    for k in (1.0, 2.0):
        for T in (0.1, 0.2):
            pade_num = np.array([c[i] * (-T) ** i for i in range(9)])[::-1]
            pade_den = np.array([c[i] * T ** i for i in range(9)])[::-1]
            num = np.polymul(np.polymul(g["num"], [k]), pade_num)
            den = np.polymul(np.polymul(g["den"], [1.0, 1.0]), pade_den)
            assert np.max(np.roots(np.polyadd(den, num)).real) < 0
