"""The sampled-data loop ([controller] sample_time): Tustin, the zero-order hold, one sample of delay.

Independent values: the hold's formula typed here; the discrete closed loop by python-control (c2d with the
zero-order hold, the export's Tustin G_d, z^-1 for the delay, feedback); the Tustin identity by evaluating the
discretised function on the unit circle.
"""

from __future__ import annotations

import copy

import casadi as ca
import control
import numpy as np
import pytest

from qftopt import api
from qftopt.lti import design as dz
from qftopt.lti.discrete import discretize
from qftopt.lti.tf import TF
from qftopt.problem import loader as pb
from qftopt.problem.cplx import Pair
from qftopt.qft import family as fam
from qftopt.qft import sampling as smp
from qftopt.synth.structure import Layout
from qftopt.verify import rigorous as rg
from qftopt.verify import sampled as verify

DOC = {
    "name": "sampled_case",
    "parameters": {"a": {"min": 1.0, "max": 4.0}},
    "plants": [{"tf": "3*a/((s + a)*(s/20 + 1))"}],
    "sensor": {"tf": "1/(0.05*s + 1)"},
    "grid": {"design": {"min": 0.1, "max": 30.0, "points": 12}, "check": {"min": 0.01, "max": 1000.0, "points": 800}},
    "specs": [{"kind": "stability", "bound": 1.4}, {"kind": "sensitivity", "bound": 2.0}],
    "controller": {"integrators": 1, "real_zeros": 1, "real_poles": 1, "sample_time": 0.02},
    "reference": {"controller": "12*(s + 2)/(s*(s + 30))"},
}
G = TF(np.array([-2.0 + 0j]), np.array([0j, -30.0 + 0j]), 12.0)  # the reference, 12 (s + 2)/(s (s + 30))


def _problem(ts: float | None = 0.02, prewarp: float | None = None) -> pb.Problem:
    doc = copy.deepcopy(DOC)
    if ts is None:
        del doc["controller"]["sample_time"]
    else:
        doc["controller"]["sample_time"] = ts
    if prewarp is not None:
        doc["controller"]["prewarp"] = prewarp
    return pb.from_dict(doc)


def test_the_hold_and_tustin_identity():
    T = 0.02
    w = np.geomspace(0.1, np.pi / T * 0.999, 300)
    sampling = _problem().sampling
    direct = np.exp(-1j * w * T) * (1 - np.exp(-1j * w * T)) / (1j * w * T)
    assert np.allclose(smp.hold(1j * w, sampling), direct, rtol=1e-12, atol=0)
    for prewarp in (None, 40.0):
        s = _problem(prewarp=prewarp).sampling
        gd = discretize(G, T, prewarp=prewarp)  # the export's map, evaluated on the unit circle
        assert np.allclose(G.freqresp(smp.warp(w, s)), gd.freqresp(w), rtol=1e-9, atol=0)
        if prewarp is not None:  # prewarping makes the sampled response equal the continuous one there
            assert gd.freqresp(np.array([prewarp]))[0] == pytest.approx(G.freqresp(np.array([prewarp]))[0], rel=1e-9)


def test_the_nlp_evaluates_the_controller_as_the_certificate_does():
    """Block.evaluate (NumPy and CasADi) equals the certificate's G_d Z, and Block.phase is its unwrapped phase."""
    prob = _problem(prewarp=25.0)
    layout = Layout.of(prob.controller, prob.prefilter)
    x = layout.controller.from_tf(G, "controller")
    w = np.geomspace(0.05, prob.sampling.nyquist * 0.999, 500)
    mine = layout.controller.evaluate(x, 1j * w)
    certificate = smp.responses(prob, dz.reference(prob))[0](w)
    assert np.allclose(mine, certificate, rtol=1e-9, atol=0)
    ph = layout.controller.phase(x, w)
    assert np.allclose(ph, np.unwrap(np.angle(mine)) + (ph[0] - np.angle(mine[0])), atol=1e-9)
    assert abs(ph[0] - np.angle(mine[0])) < 1e-9  # no 2 pi offset at the low end: the continuous phase
    xs, ws = ca.SX.sym("x", x.size), ca.SX.sym("w")
    g = layout.controller.evaluate(xs, Pair(0.0, ws))
    fn = ca.Function("g", [xs, ws], [g.re, g.im])
    for wk, ref in zip(w[::50], mine[::50]):
        re, im = fn(x, wk)
        assert complex(float(re), float(im)) == pytest.approx(ref, rel=1e-9)


def _python_control_poles(a: float, T: float, controller: TF) -> np.ndarray:
    P = control.tf([3 * a], np.polymul([1.0, a], [1 / 20, 1.0]))
    H = control.tf([1.0], [0.05, 1.0])
    loop = discretize(controller, T).to_control() * control.tf([1.0], [1.0, 0.0], T) * control.c2d(P * H, T, "zoh")
    return control.poles(control.feedback(loop, 1))


@pytest.mark.parametrize("T", [0.005, 0.02, 0.08])
def test_the_discrete_closed_loop_poles_are_python_controls(T):
    prob = _problem(T)
    family = fam.build(prob)
    poles = fam.closed_loop_poles(family, G)  # s = ln(z)/T
    for i in range(family.size):
        want = np.sort(np.abs(_python_control_poles(float(family.values["a"][i]), T, G)))
        got = np.exp(poles[i] * T)
        got = np.sort(np.abs(got[np.abs(got) > 1e-9]))  # the second-order sections' padding states sit at z = 0
        assert got.size == want.size and np.allclose(got, want, rtol=1e-9, atol=1e-12)


def test_the_check_grid_stops_at_nyquist_and_a_design_frequency_above_it_is_refused():
    prob = _problem(0.02)
    assert prob.grid.check[-1] == pytest.approx(np.pi / 0.02) and max(prob.grid.check) <= np.pi / 0.02
    with pytest.raises(pb.ProblemError, match=r"^grid\.design: 30 rad/s is above the Nyquist frequency"):
        _problem(0.2)
    with pytest.raises(pb.ProblemError, match=r"^controller\.prewarp: must be below pi/sample_time"):
        _problem(0.02, prewarp=200.0)
    doc = copy.deepcopy(DOC)
    doc["plants"][0]["tf"] = "3*a*exp(-0.01*s)/(s + a)"
    with pytest.raises(pb.ProblemError, match=r"^controller\.sample_time: a sampled loop needs rational plants"):
        pb.from_dict(doc)


def test_sampling_costs_margin_and_breaks_it_near_the_crossover():
    """The same controller: certified continuous, still certified at T = 5 ms with a small cost, violated when
    the sample time nears the crossover (|L| = 1 near 3-10 rad/s; pi/T = 31 rad/s at T = 0.1 s)."""
    cont = _problem(None)
    assert verify.certify(cont, dz.reference(cont)).ok
    fast = _problem(0.005)
    report = verify.certify(fast, dz.reference(fast))
    assert report.ok and report.sampled_loop is not None
    for row, spec in zip(report.sampled_loop["specs"], report.specs):
        assert row["sampled_margin_db"] <= row["continuous_margin_db"] + 1e-9  # the hold only lags
        assert 0 <= row["cost_db"] < 0.5 and spec.margin_db <= row["sampled_margin_db"] + 1e-9
    slow = _problem(0.1)
    bad = verify.certify(slow, dz.reference(slow))
    assert not bad.ok and not all(r.ok for r in bad.specs)
    assert bad.sampled_loop["specs"][1]["cost_db"] > 1.0


def test_a_sample_time_that_destabilises_is_reported_unstable():
    T = 0.4  # pi/T = 7.9 rad/s, near the crossover
    doc = copy.deepcopy(DOC)
    doc["controller"]["sample_time"] = T
    doc["grid"]["design"] = {"min": 0.1, "max": 5.0, "points": 8}
    prob = pb.from_dict(doc)
    report = verify.certify(prob, dz.reference(prob))
    unstable = [a for a in fam.build(prob, prob.grid.check_parameter_points).values["a"]
                if np.max(np.abs(_python_control_poles(float(a), T, G))) > 1]
    assert unstable and not report.stable and report.unstable_plants >= len(unstable) and not report.ok


def test_the_interval_proof_of_a_sampled_loop_is_unresolved_with_its_reason():
    prob = _problem()
    out = rg.prove(prob, dz.reference(prob), time_limit=1.0)
    assert not out.ok and all(o.status == "unresolved" for o in [*out.specs, out.stability])
    assert "exp(-jwT)" in out.stability.reason


def test_the_founding_problem_at_one_millisecond_shows_both_margins(capsys):
    from qftopt import cli

    code = cli.main(["check", "pump_actuator_sampled", "--design", "reference"])
    out = capsys.readouterr().out
    assert code == 1  # the paper's design misses (26) continuously as well
    assert "sampled loop: T = 0.001 s" in out and "continuous" in out.splitlines()[1]
    report = api.certify(pb.load("pump_actuator_sampled"), "reference")
    rows = {r["name"]: r for r in report.sampled_loop["specs"]}
    assert 0 < rows["sensitivity (26)"]["cost_db"] < 0.2 and 0 < rows["stability (25)"]["cost_db"] < 0.2
    assert report.stable and not report.sampled_loop["notes"]
    whole_band = api.certify(pb.load("pump_actuator_sampled").replace("specs[0].max_frequency", None), "reference")
    assert not whole_band.specs[0].ok and whole_band.specs[0].at["frequency"] > 0.9 * np.pi / 0.001
    assert whole_band.sampled_loop["notes"] and "max_frequency" in whole_band.sampled_loop["notes"][0]


def test_a_sampled_step_problem_solves_and_its_discrete_steps_meet_the_numbers():
    """The NLP on the warped frequencies with the hold, then python-control's discrete closed loop: every grid
    plant's samples inside the envelope (10 %, 2 s to 2 %) and every discrete pole inside the unit circle."""
    T = 0.05
    doc = {"name": "sampled_step", "parameters": {"k": {"min": 1.0, "max": 2.0}}, "plants": [{"tf": "k/(s + 1)"}],
           "grid": {"design": {"min": 0.1, "max": 30.0, "points": 12}, "check": {"min": 0.01, "max": 60.0, "points": 600}},
           "specs": [{"kind": "stability", "bound": 1.3}, {"kind": "step", "overshoot": 10.0, "settling_time": 2.0}],
           "controller": {"integrators": 1, "real_zeros": 1, "sample_time": T}, "prefilter": {"real_poles": 1}}
    prob = pb.from_dict(doc)
    sol = api.solve(prob, starts=1, jobs=1, prove_time=None, bound_time=None)  # the interval proof has no sampled loop
    assert sol.status == "verified" and sol.report.sampled_loop is not None and sol.report.time_domain[0]["ok"]
    gd = discretize(sol.design.controller, T).to_control()
    fd = discretize(sol.design.prefilter, T).to_control()
    delay = control.tf([1.0], [1.0, 0.0], T)
    n = 200  # 10 s of samples
    for k in fam.build(prob, prob.grid.check_parameter_points).values["k"]:
        pd = control.c2d(control.tf([k], [1.0, 1.0]), T, "zoh")
        loop = gd * delay * pd
        assert np.max(np.abs(control.poles(control.feedback(loop, 1)))) < 1
        t, y = control.step_response(fd * control.feedback(loop, 1), T=np.arange(n) * T)
        y = np.ravel(y)
        assert y.max() <= 1.10 + 1e-6 and np.all(np.abs(y[t >= 2.0 - 1e-9] - 1) <= 0.02 + 1e-6)


def test_the_figures_draw_the_loop_as_it_runs():
    """Well below pi/T the sampled loop is the continuous one delayed by 1.5 samples (hold and computation delay);
    Tustin's warping and the hold's droop are O((wT)^2)."""
    from qftopt.studies import figures

    problem = api.load_problem("pump_actuator_sampled")
    continuous = problem.replace("controller.sample_time", None)
    design = dz.reference(problem)  # the paper's G (27)
    family = fam.build(problem)
    w = np.geomspace(1.0, 10.0, 7)
    _, sampled = figures._nominal_loop(problem, family, design.controller, w)
    _, plain = figures._nominal_loop(continuous, fam.build(continuous), design.controller, w)
    ratio = sampled / plain
    T = problem.sampling.ts
    np.testing.assert_allclose(np.angle(ratio), -1.5 * w * T, atol=1e-4)
    np.testing.assert_allclose(np.abs(ratio), 1.0, atol=1e-4)
    # the prefilter runs sampled too, but the hold and the delay act on the controller's output only
    _, f_run = smp.blocks(problem, design)
    f_ratio = f_run.freqresp(w) / design.prefilter.freqresp(w)
    np.testing.assert_allclose(f_ratio, 1.0, atol=1e-4)
