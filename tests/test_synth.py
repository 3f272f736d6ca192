"""Synthesis: structures, the NLP's building blocks, and end-to-end solves checked independently.

Independent routes used here: controller responses from the zero-pole-gain form (numpy
products), limits of s^r G(s) taken numerically, phases from numpy.unwrap, and for solved
designs a brute-force evaluation of the paper's equations (conftest.paper_response) with
G and F evaluated by numpy.polyval from DESIGN.json's num/den, and closed-loop poles from
numpy.roots of the characteristic polynomial formed with numpy.polymul after scaling s.
"""

from __future__ import annotations

import contextlib
import io
import json

import casadi as ca
import numpy as np
import pytest
from conftest import EX2, ROOT, ex2_peaks, paper_plant, paper_response, run_cli
from hypothesis import given, settings
from hypothesis import strategies as st

from qftopt import cli
from qftopt.problem import loader as pb
from qftopt.problem.cplx import Pair
from qftopt.synth import nyquist
from qftopt.synth.structure import Layout


@pytest.fixture(scope="module")
def layout(pump):
    return Layout.of(pump.controller, pump.prefilter)


def random_x(layout: Layout, seed: int) -> np.ndarray:
    lo, hi = layout.bounds()
    hi = np.where(np.isfinite(hi), hi, lo + 10)
    return np.random.default_rng(seed).uniform(lo, hi)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000))
def test_every_point_in_the_box_is_stable_minimum_phase_and_inside_the_box(pump, seed):
    lay = Layout.of(pump.controller, pump.prefilter)
    x = random_x(lay, seed)
    for block in (lay.controller, lay.prefilter):
        tf = block.to_tf(x)
        box = block.structure.box
        nonzero = np.concatenate([tf.zeros, tf.poles[tf.poles != 0]])
        assert np.all(nonzero.real < 0)
        assert np.all((np.abs(nonzero) >= box[0] * (1 - 1e-9)) & (np.abs(nonzero) <= box[1] * (1 + 1e-9)))
    assert lay.controller.to_tf(x).relative_degree == pump.controller.relative_degree


@pytest.mark.parametrize("seed", range(5))
def test_bode_form_agrees_with_zpk_products_and_casadi(layout, seed):
    x = random_x(layout, seed)
    w = np.geomspace(1e-3, 1e5, 300)
    s = 1j * w
    for block in (layout.controller, layout.prefilter):
        tf = block.to_tf(x)
        zpk = tf.gain * np.prod(s[:, None] - tf.zeros[None, :], axis=1) / np.prod(s[:, None] - tf.poles[None, :], axis=1)
        np.testing.assert_allclose(block.evaluate(x, s), zpk, rtol=1e-9)
        X, W = ca.SX.sym("x", x.size), ca.SX.sym("w")
        g = block.evaluate(X, Pair(0.0, W))
        fn = ca.Function("g", [X, W], [g.re, g.im])
        re, im = fn(x, w[37])
        np.testing.assert_allclose(float(re) + 1j * float(im), zpk[37], rtol=1e-9)
        np.testing.assert_allclose(block.phase(x, w), np.unwrap(np.angle(zpk)), atol=1e-9)


@pytest.mark.parametrize("seed", range(5))
def test_log_hf_gain_is_the_limit_of_s_to_the_r_times_g(layout, seed):
    x = random_x(layout, seed)
    g = layout.controller
    r = g.to_tf(x).relative_degree
    s = 1j * 1e9 * np.exp(np.max(np.abs(x)))  # far above every corner of the box
    np.testing.assert_allclose(np.exp(g.log_hf_gain(x)), abs(s**r * g.evaluate(x, s)), rtol=1e-4)


def test_reference_round_trip(pump, layout):
    from qftopt.lti.design import reference

    ref = reference(pump)
    x = np.concatenate([layout.controller.from_tf(ref.controller, "controller"),
                        layout.prefilter.from_tf(ref.prefilter, "prefilter")])
    w = np.geomspace(0.01, 1e4, 50)
    np.testing.assert_allclose(layout.controller.evaluate(x, 1j * w), ref.controller.freqresp(w), rtol=1e-10)
    np.testing.assert_allclose(layout.prefilter.evaluate(x, 1j * w), ref.prefilter.freqresp(w), rtol=1e-10)


def test_nyquist_limit_forbids_gain_at_and_below_minus_180_degrees():
    v = np.linspace(-10, 0, 201)  # phase + pi <= 0
    assert np.all(nyquist.limit(v) < 0)  # |L| < 1 there
    assert nyquist.limit(np.array([0.6]))[0] > 10  # far above -180 degrees, any reasonable gain
    assert np.all(np.diff(nyquist.limit(np.linspace(-3, 3, 100))) >= 0)  # never tighter at a higher phase


# ---------------------------------------------------------------- end to end


def _poly(c: list[float]) -> np.ndarray:
    return np.asarray(c, dtype=float)


def _scaled_roots(desc: np.ndarray) -> np.ndarray:
    n = desc.size - 1
    sigma = (abs(desc[-1]) / abs(desc[0])) ** (1 / n)
    return np.roots(desc * sigma ** np.arange(n, -1, -1)) * sigma


def brute_force_pump(design: dict, w: np.ndarray) -> dict:
    """Worst (25), (26) and tracking excess, and the largest closed-loop real part, by the paper's equations."""
    from test_verify_paper import T_L, T_U, USES, H, paper_grid

    gn, gd = _poly(design["controller"]["num"]), _poly(design["controller"]["den"])
    fn, fd = _poly(design["prefilter"]["num"]), _poly(design["prefilter"]["den"])
    s = 1j * w[None, :]
    G = np.polyval(gn, s) / np.polyval(gd, s)
    F = np.polyval(fn, s) / np.polyval(fd, s)
    worst = {"stability": 0.0, "sensitivity": 0.0, "tracking": -np.inf, "max_re": -np.inf}
    for model in USES:
        params = paper_grid(model, 3)
        P = paper_response(model, s, **{k: v[:, None] for k, v in params.items()})
        L = G * P * H(s)
        T = F * G * P / (1 + L)
        db = 20 * np.log10(np.abs(T))
        worst["stability"] = max(worst["stability"], np.abs(L / (1 + L)).max())
        worst["sensitivity"] = max(worst["sensitivity"], np.abs(1 / (1 + L)).max())
        worst["tracking"] = max(worst["tracking"], np.max(np.maximum(db - 20 * np.log10(np.abs(T_U(s))),
                                                                     20 * np.log10(np.abs(T_L(s))) - db)))
        for i in range(len(params["tau"])):
            num, den, tau = paper_plant(model, **{k: float(v[i]) for k, v in params.items()})
            den_p = np.polymul(den, [1.0, tau])
            char = np.polyadd(np.polymul(np.polymul(gd, den_p), [0.025, 1.0]), np.polymul(gn, num))
            worst["max_re"] = max(worst["max_re"], _scaled_roots(char).real.max())
    return worst


@pytest.fixture(scope="module")
def pump_solution(tmp_path_factory):
    out = tmp_path_factory.mktemp("solve") / "design.json"
    # the sampled check only: the pump's proof takes longer than a unit test (benchmarks/rigorous.py)
    code, stdout, stderr = run_cli(["solve", str(ROOT / "problems" / "pump_actuator.toml"), "-o", str(out),
                                    "--starts", "1", "--jobs", "1", "--no-prove"])
    return code, stdout, stderr, out


def test_pump_solve_is_verified_by_the_paper_equations_and_beats_eq_27_at_100_rad_s(pump_solution):
    code, stdout, stderr, out = pump_solution
    assert code == 4, stdout + stderr  # verified, not proved
    assert "round 0" in stderr  # progress was shown
    design = json.loads(out.read_text())
    w = np.geomspace(1e-3, 1e5, 6000)
    bf = brute_force_pump(design, w)
    assert bf["stability"] <= 1.6 and bf["sensitivity"] <= 1.8 and bf["tracking"] <= 1e-6
    assert bf["max_re"] < 0
    g100 = abs(np.polyval(design["controller"]["num"], 100j) / np.polyval(design["controller"]["den"], 100j))
    paper_g100 = abs(200 * (100j / 8 + 1) / (100j * (100j / 20 + 1) ** 2))
    assert 20 * np.log10(g100 / paper_g100) <= -10
    assert design["gain_at_high_frequency_db"] == pytest.approx(20 * np.log10(g100), abs=1e-9)
    # the objective is |G(j100)|: its lower bound (default budget, closed or the best node bound) is below the design's
    assert design["lower_bound"]["quantity"] == "|G(jw)|"
    assert design["lower_bound"]["value_db"] < 20 * np.log10(g100)
    for key in ("zeros", "poles", "gain", "num", "den"):
        assert key in design["controller"] and key in design["prefilter"]
    assert design["status"] == design["certificate"]["status"] == "verified" and design["certificate"]["ok"]
    assert design["certificate"]["proof"] is None and design["solver"]["starts"][0]["rounds"]


def test_solved_design_passes_qftopt_check(pump_solution):
    *_, out = pump_solution
    code, stdout, _ = run_cli(["check", str(ROOT / "problems" / "pump_actuator.toml"), "--design", str(out),
                               "--prove-time", "5"])
    assert code == 4 and stdout.splitlines()[-1].startswith("VERIFIED") and "CERTIFIED" not in stdout
    assert "% of box x band left" in stdout.splitlines()[-1]  # the proof ran and says what it left


def test_compare_against_the_reference(pump_solution):
    *_, out = pump_solution
    code, stdout, _ = run_cli(["compare", str(ROOT / "problems" / "pump_actuator.toml"), str(out), "--json"])
    assert code == 0
    cmp = json.loads(stdout)
    ours, ref = cmp["designs"]
    assert (ours["status"], ref["status"]) == ("verified", "violated")
    assert ref["k_hf_db"] == pytest.approx(20 * np.log10(200 * 20**2 / 8), abs=1e-6)  # eq. (27): 200*400/8
    assert ours["gain_db"]["100"] < ref["gain_db"]["100"] - 10


def test_classical_problem_is_solved_deterministically(tmp_path):
    outs = []
    for i in range(2):
        out = tmp_path / f"d{i}.json"
        code, stdout, stderr = run_cli(["solve", str(EX2), "-o", str(out), "--starts", "2", "--seed", "7",
                                        "--jobs", "1", "--quiet", "--no-prove", "--no-bound"])
        assert code == 4, stdout + stderr
        outs.append(json.loads(out.read_text()))
    assert outs[0]["controller"]["num"] == outs[1]["controller"]["num"]
    assert outs[0]["prefilter"]["den"] == outs[1]["prefilter"]["den"]
    t_max, s_max = ex2_peaks(outs[0])
    assert t_max <= 1.2 * (1 + 1e-6) and s_max <= 2.0 * (1 + 1e-6)


def test_impossible_specs_are_reported_not_converged(write_problem, tmp_path):
    # |1/(1+L)| <= 1.02 at every frequency is impossible for a loop of relative degree >= 2
    # (Bode's sensitivity integral: the area of log|S| is zero, so |S| > 1 somewhere).
    text = EX2.read_text().replace("bound = 2.0", "bound = 1.02")
    path = write_problem(text)
    out = tmp_path / "never.json"
    code, stdout, _ = run_cli(["solve", str(path), "-o", str(out), "--starts", "1", "--jobs", "1", "--quiet"])
    assert code == 1
    assert stdout.startswith("not converged") and "infeasible:" not in stdout
    assert "binding: sensitivity" in stdout
    assert not out.exists()


def test_solve_bad_input_is_one_line_exit_2(tmp_path):
    code, _, stderr = run_cli(["solve", str(tmp_path / "missing.toml")])
    assert code == 2 and stderr.count("\n") == 1 and "missing.toml" in stderr
    code, _, stderr = run_cli(["solve", str(EX2), "--starts", "0"])
    assert code == 2 and "--starts" in stderr
    code, _, stderr = run_cli(["solve", str(EX2), "--bound-time", "0"])
    assert code == 2 and stderr.count("\n") == 1 and "--bound-time" in stderr


def test_nearest_reference_lists_the_changes(write_problem, tmp_path):
    text = EX2.read_text().replace('minimize = "hf_gain"', 'minimize = "nearest_reference"')
    path = write_problem(text)
    out = tmp_path / "near.json"
    code, stdout, stderr = run_cli(["solve", str(path), "-o", str(out), "--starts", "1", "--jobs", "1", "--quiet",
                                    "--no-prove"])
    assert code == 4, stdout + stderr
    d = json.loads(out.read_text())
    changes = d["changes"]
    assert changes and all({"variable", "reference", "design"} <= set(c) for c in changes)
    # the repaired design stays close: no corner frequency moves by more than a factor 3
    assert all(abs(c["log_change"]) < np.log(3) for c in changes)
    prob = pb.load(path)
    assert prob.objective.minimize == "nearest_reference"


def test_objective_override_is_validated():
    code, _, stderr = run_cli(["solve", str(EX2), "--objective", "gain_at"])
    assert code == 2 and "--frequency" in stderr and stderr.count("\n") == 1
    err = io.StringIO()
    with pytest.raises(SystemExit) as exc, contextlib.redirect_stderr(err):  # argparse rejects it: exit 2
        cli.main(["solve", str(ROOT / "problems" / "mass_spring.toml"), "--objective", "bogus"])
    assert exc.value.code == 2 and "--objective" in err.getvalue() and err.getvalue().count("\n") == 1


def test_convex_prefilter_places_every_plant_between_the_tracking_bounds(pump):
    """The LP's prefilter puts max|T| under T_U and min|T| over T_L at every design frequency,
    checked by the paper's equations (conftest) and numpy, not by the LP's own numbers."""
    from test_verify_paper import T_L, T_U, USES, H, paper_grid

    from qftopt.qft import family as fam
    from qftopt.synth.prefilter import PrefilterFitter
    from qftopt.synth.screen import Screen
    from qftopt.synth.start import reference_point

    lay = Layout.of(pump.controller, pump.prefilter)
    x0 = reference_point(pump, lay)
    x0[lay.names().index("F.zero_pair[0].frequency")] = np.log(30.0)  # a prefilter that misplaces the spread
    screen = Screen(pump, fam.build(pump), np.geomspace(1e-3, 1e4, 200))
    fit = PrefilterFitter(pump, lay, screen).fit(x0)
    assert fit is not None and fit[1] > 0
    x = fit[0]
    w = np.asarray(pump.grid.design)
    s = 1j * w[None, :]
    G = lay.controller.to_tf(x).freqresp(w)
    F = lay.prefilter.to_tf(x).freqresp(w)
    hi, lo = np.zeros(w.size), np.full(w.size, np.inf)
    for model in USES:
        params = paper_grid(model, 3)
        P = paper_response(model, s, **{k: v[:, None] for k, v in params.items()})
        T = np.abs(F * G * P / (1 + G * P * H(s)))
        hi, lo = np.maximum(hi, T.max(axis=0)), np.minimum(lo, T.min(axis=0))
    assert np.all(hi <= np.abs(T_U(1j * w)) * (1 + 1e-9))
    assert np.all(lo >= np.abs(T_L(1j * w)) * (1 - 1e-9))
    assert x[lay.names().index("F.zero_pair[0].frequency")] != np.log(30.0)  # the zeros moved
