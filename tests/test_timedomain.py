"""Step-response specs: T_U and T_L fitted to the numbers, and the certificate's envelope check.

The step responses here come from scipy.signal (lsim/step of coefficient polynomials built in the test), not from
qftopt/qft/envelopes.py; the envelope's numbers are typed in the test.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
import scipy.signal as sg

from qftopt import api
from qftopt.errors import ProblemError
from qftopt.lti import design as dz
from qftopt.lti.tf import TF
from qftopt.problem import loader as pb
from qftopt.qft import family as fam
from qftopt.studies.reports import format_report
from qftopt.verify import sampled as verify

STEP = {"kind": "step", "overshoot": 10.0, "settling_time": 2.0}
DOC = {
    "name": "step_case",
    "parameters": {"k": {"min": 1.0, "max": 2.0}},
    "plants": [{"tf": "k/(s + 1)"}],
    "grid": {"design": {"min": 0.1, "max": 30.0, "points": 12}, "check": {"min": 0.01, "max": 1000.0, "points": 600}},
    "specs": [{"kind": "stability", "bound": 1.3}, STEP],
    "controller": {"integrators": 1, "real_zeros": 1},
    "prefilter": {"real_poles": 1},
}


def _problem(**step) -> pb.Problem:
    doc = copy.deepcopy(DOC)
    doc["specs"][1].update(step)
    return pb.from_dict(doc)


def _scipy_step(expr, t) -> np.ndarray:
    tf = TF.from_expr(expr, {})
    return sg.step((tf.num, tf.den), T=t)[1]


@pytest.mark.parametrize("step", [{}, {"rise_time": 1.0}, {"steady_state_error": 1.0}, {"settling_band": 5.0},
                                  {"overshoot": 0.0, "settling_time": 5.0}, {"overshoot": 30.0}])
def test_the_fitted_models_meet_the_numbers(step):
    prob = _problem(**step)
    spec = prob.specs[1]
    mp, ts = step.get("overshoot", 10.0) / 100, step.get("settling_time", 2.0)
    band, tr = step.get("settling_band", 2.0) / 100, step.get("rise_time")
    t = np.linspace(0.0, 5 * ts, 50_001)
    for which in (spec.upper, spec.lower):
        y = _scipy_step(which, t)
        assert y.max() <= 1 + mp + 1e-7
        assert np.all(np.abs(y[t >= ts] - 1) <= band + 1e-7)
        if tr is not None:
            assert np.all(y[t >= tr] >= 0.9 - 1e-7)
    up = _scipy_step(spec.upper, t)
    assert up.max() == pytest.approx(1 + mp, abs=1e-6)  # the upper model overshoots by exactly the number
    assert spec.kind == "tracking" and spec.mode == "joint" and spec.step.overshoot == 100 * mp
    dc_low = abs(TF.from_expr(spec.lower, {}).dc_gain())
    assert dc_low == pytest.approx(1 - step.get("steady_state_error", 0.0) / 100)
    w = np.geomspace(1e-3, 1e3, 2000)  # the upper model lies above the lower one: a T fits between
    assert np.all(np.abs(TF.from_expr(spec.upper, {}).freqresp(w)) > np.abs(TF.from_expr(spec.lower, {}).freqresp(w)))


def test_ten_percent_and_two_seconds():
    """The brief's case: 10 % overshoot and 2 s settling (2 %); the lower model settles exactly at 2 s."""
    spec = _problem().specs[1]
    t = np.linspace(0.0, 10.0, 100_001)
    low = _scipy_step(spec.lower, t)
    assert np.all(np.diff(low) >= -1e-12)  # monotone
    assert low[np.searchsorted(t, 2.0)] == pytest.approx(0.98, abs=1e-6)
    assert spec.max_frequency == pytest.approx(max(-TF.from_expr(spec.lower, {}).poles.real))


@pytest.mark.parametrize("step, field", [
    ({"rise_time": 3.0}, "specs[1].rise_time: must be below settling_time"),
    ({"steady_state_error": 2.0}, "specs[1].steady_state_error: must be below settling_band"),
    ({"overshoot": 100.0}, "specs[1].overshoot: must be below 100"),
    ({"settling_time": 0.0}, "specs[1].settling_time: must be positive"),
    ({"bound": 2.0}, "specs[1].bound: unknown key for kind 'step'"),
    ({"mode": "spread"}, "specs[1].mode: only a tracking spec has a mode"),
    ({"overshoot": 1.0, "rise_time": 0.2}, "specs[1]: the step numbers give |T_U| <= |T_L|"),
])
def test_bad_step_numbers(step, field):
    with pytest.raises(ProblemError) as err:
        _problem(**step)
    assert str(err.value).startswith(field), str(err.value)
    assert "\n" not in str(err.value)


def _pi_problem(gain: float, **step) -> pb.Problem:
    """P = k/(s (s + 1)), k in [1, 4], G = gain, F = 1: T = gain k/(s^2 + s + gain k)."""
    doc = copy.deepcopy(DOC)
    doc["parameters"] = {"k": {"min": 1.0, "max": 4.0}}
    doc["plants"] = [{"tf": "k/(s*(s + 1))"}]
    doc["specs"][1].update({"overshoot": 30.0, "settling_time": 12.0, **step})
    doc["controller"], doc["prefilter"] = {}, {}
    doc["reference"] = {"controller": str(gain)}
    return pb.from_dict(doc)


@pytest.mark.parametrize("gain", [0.3, 1.0])
def test_the_envelope_check_finds_the_analytic_overshoot(gain):
    """T = K/(s^2 + s + K), K = gain k: overshoot exp(-pi zeta/sqrt(1 - zeta^2)), zeta = 1/(2 sqrt K)."""
    prob = _pi_problem(gain)
    report = verify.certify(prob, dz.reference(prob))
    (check,) = report.time_domain
    big = gain * 4.0  # the largest K over the box: the least damped
    zeta = 1 / (2 * np.sqrt(big))
    overshoot = 100 * np.exp(-np.pi * zeta / np.sqrt(1 - zeta**2))
    assert check["overshoot"] == pytest.approx(overshoot, rel=2e-3)
    assert check["ok"] == bool(overshoot <= 30.0)
    if not check["ok"]:
        assert not report.ok
    if not check["ok"]:  # gain 1: 44 % > 30 %: the worst plant is the top of the box, at the peak
        assert check["worst_parameters"]["k"] == pytest.approx(4.0)
        assert check["worst_time"] == pytest.approx(np.pi / (np.sqrt(big) * np.sqrt(1 - zeta**2)), rel=5e-3)
        assert check["worst_excursion"] == pytest.approx((overshoot - 30.0) / 100, rel=1e-2)
    text = format_report(report)
    assert f"step[1]: T_U = {check['upper']}; T_L = {check['lower']}" in text
    assert ("step envelope OUTSIDE" in text) is (not check["ok"])


def test_a_solved_design_stays_inside_the_envelope():
    prob = _problem()
    sol = api.solve(prob, starts=1, jobs=1, prove_time=None, bound_time=None)
    assert sol.status == "verified"  # a step envelope is checked on samples of time: never "proved"
    (check,) = sol.report.time_domain
    assert check["ok"] and check["plants_within"] == check["n_plants"]
    g, f = sol.design.controller, sol.design.prefilter
    family = fam.build(prob, prob.grid.check_parameter_points)
    t = np.linspace(0.0, 20.0, 40_001)
    for k in family.values["k"]:  # T = F G P/(1 + G P), P = k/(s + 1), built here from the coefficients
        num = np.polymul(np.polymul(f.num, g.num), [k])
        den = np.polymul(f.den, np.polyadd(np.polymul(g.den, [1.0, 1.0]), np.polymul(g.num, [k])))
        y = sg.lsim((num, den), np.ones_like(t), t)[1]
        assert y.max() <= 1.10 + 1e-6
        assert np.all(np.abs(y[t >= 2.0] - 1) <= 0.02 + 1e-6)


def test_a_delay_loop_is_not_passed_without_its_envelope():
    prob = pb.load("delay_pi")
    doc = copy.deepcopy(dict(prob.source))
    doc["specs"].append({"kind": "step", "overshoot": 30.0, "settling_time": 20.0})
    prob = pb.from_dict(doc)
    (check,) = verify.certify(prob, dz.reference(prob)).time_domain
    assert not check["ok"] and check["note"].startswith("not checked: a plant has a pure delay")
