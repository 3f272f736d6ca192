"""``check --rigorous``: interval enclosures contain what the NumPy backend computes, and the branch and bound
proves, refutes or names what is left.

Expected values come from the NumPy backend (:func:`qftopt.problem.expr.freqresp`, :meth:`TF.freqresp`) or from
formulas typed here, never from :mod:`qftopt.verify.interval`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_box_certificate import UNSTABLE, brute_force, resonance_problem, resonance_ratio, unstable_problem

from qftopt.cli import main
from qftopt.lti import design as dz
from qftopt.problem import expr as ex
from qftopt.problem import loader as pb
from qftopt.qft import specs as sp
from qftopt.verify import interval as iv
from qftopt.verify import rigorous as rg
from qftopt.verify import sampled as verify

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = {name: pb.load(ROOT / "problems" / f"{name}.toml") for name in ("pump_actuator", "qft_toolbox_ex2",
                                                                           "mass_spring")}
MODELS = [(name, k) for name, p in PROBLEMS.items() for k in range(len(p.plants))]
SLACK = 1e-9  # relative: the NumPy samples carry their own rounding (~1e-15); the boxes are far wider


def _box(prob, model, u_lo, u_width, lw, dw, form):
    """A parameter box (unit coordinates u_lo .. u_lo + u_width of each free parameter) and a frequency box."""
    free = rg._free(prob, model)
    lo, hi = [], []
    for j, p in enumerate(free):
        a, b = u_lo[j] * (1 - u_width[j]), u_lo[j] * (1 - u_width[j]) + u_width[j]
        to = (lambda u, p=p: p.min * (p.max / p.min) ** u) if p.spacing == "log" else \
             (lambda u, p=p: p.min + u * (p.max - p.min))
        lo.append(to(a))
        hi.append(max(to(b), to(a)))
    w0, w1 = 10.0**lw, 10.0 ** (lw + dw)
    t = (1 / w1, 1 / w0) if form == "high" else (w0, w1)
    return free, np.array([*lo, t[0]])[:, None], np.array([*hi, t[1]])[:, None]


def _samples(free, lo, hi, form, n, rng):
    u = rng.random((lo.shape[0], n))
    x = lo + u * (hi - lo)
    x[:, :4] = np.concatenate([lo, hi], axis=1)[np.arange(lo.shape[0])[:, None], rng.integers(0, 2, (lo.shape[0], 4))]
    w = 1 / x[-1] if form == "high" else x[-1]
    return {p.name: x[j] for j, p in enumerate(free)}, w


box_args = {
    "which": st.sampled_from(MODELS), "seed": st.integers(0, 2**31),
    "lw": st.floats(-3.0, 4.5), "dw": st.floats(1e-6, 1.0), "form": st.sampled_from(["low", "high"]),
    "width": st.floats(1e-6, 1.0),
}


@settings(max_examples=60, deadline=None)
@given(**box_args)
def test_the_plant_enclosure_contains_every_numpy_sample(which, seed, lw, dw, form, width):
    name, model = which
    prob = PROBLEMS[name]
    rng = np.random.default_rng(seed)
    n_free = len(rg._free(prob, model))
    free, lo, hi = _box(prob, model, rng.random(n_free), rng.random(n_free) * width, lw, dw, form)
    enclose = rg._enclosure(prob, dz.Design(dz.TF.one(), dz.TF.one()), model, free, form, 0.0,
                            lambda loop, ev: loop.P.value())
    P = enclose(lo, hi, True).v
    values, w = _samples(free, lo, hi, form, 200, rng)
    env = {**{k: np.asarray(v) for k, v in prob.constants.items()}, **{p.name: p.nominal for p in prob.parameters},
           **values}
    z = ex.freqresp(prob.plants[model].tf, w, env)
    tol = SLACK * np.abs(z)
    im = P.im or (0.0, 0.0)
    assert np.all((P.re[0] - tol <= z.real) & (z.real <= P.re[1] + tol)), (P.re, z.real.min(), z.real.max())
    assert np.all((im[0] - tol <= z.imag) & (z.imag <= im[1] + tol)), (im, z.imag.min(), z.imag.max())


DESIGNS = {"pump_actuator": "pump_actuator", "qft_toolbox_ex2": "qft_toolbox_ex2", "mass_spring": "mass_spring"}


@settings(max_examples=40, deadline=None)
@given(spec=st.integers(0, 3), **box_args)
def test_the_spec_bound_is_above_every_numpy_sample(spec, which, seed, lw, dw, form, width):
    """The upper bound that proves a box (natural and mean-value forms) against |f/bound|^2 by NumPy."""
    name, model = which
    prob = PROBLEMS[name]
    s = prob.specs[spec % len(prob.specs)]
    design = dz.load(ROOT / "docs" / "designs" / f"{DESIGNS[name]}.json")
    rng = np.random.default_rng(seed)
    n_free = len(rg._free(prob, model))
    free, lo, hi = _box(prob, model, rng.random(n_free), rng.random(n_free) * width, lw, dw, form)
    values, w = _samples(free, lo, hi, form, 300, rng)
    keep = (w >= s.min_frequency) & (w <= s.max_frequency)
    if not np.any(keep) or (form == "high" and np.isfinite(s.max_frequency)):
        return
    # the closed loop by the NumPy backend, typed here
    env = {**{k: np.asarray(v) for k, v in prob.constants.items()}, **{p.name: p.nominal for p in prob.parameters},
           **values}
    P = ex.freqresp(prob.plants[model].tf, w, env)
    G, F = design.controller.freqresp(w), design.prefilter.freqresp(w)
    H = ex.freqresp(prob.sensor, w, dict(prob.constants))
    S = 1 / (1 + G * P * H)
    f = {"stability": G * P * H * S, "sensitivity": S, "tracking": F * G * P * S, "input_disturbance": P * S,
         "control_effort": G * S}[s.kind]
    if s.kind == "tracking":
        tu, tl = (np.abs(ex.freqresp(e, w, dict(prob.constants))) for e in (s.upper, s.lower))
        sides = [np.abs(f / tu) ** 2, np.abs(tl / f) ** 2]
        whats = [lambda loop, ev: (sp.closed_loop("tracking", loop) / ev(s.upper)).magnitude2(),
                 lambda loop, ev: (ev(s.lower) / sp.closed_loop("tracking", loop)).magnitude2()]
    else:
        sides = [np.abs(f / np.abs(ex.freqresp(s.bound, w, dict(prob.constants)))) ** 2]
        whats = [lambda loop, ev: (sp.closed_loop(s.kind, loop) / ev(s.bound)).magnitude2()]
    for sample, what in zip(sides, whats):
        task = rg._Task(model, form, free, lo, hi, rg._enclosure(prob, design, model, free, form, 0.0, what),
                        "bound", threshold=-np.inf)
        c = 0.5 * (lo + hi)
        r = np.maximum(iv._up(hi - c), iv._up(c - lo))
        box, mid = task.enclose(lo, hi, True), task.enclose(c, c, False)
        upper = iv.mean_value_upper(box, mid, r)
        top = np.max(sample[keep])
        assert upper[0] >= top * (1 - SLACK), (upper, top)
        assert box.v.re[0][0] <= np.min(sample[keep]) * (1 + SLACK)


# ---------------------------------------------------------------- a violation between grid points, and a proof
@pytest.fixture(scope="module")
def resonance():
    grid_worst = brute_force(np.linspace(0.5, 3.0, 3), between=False)[0]
    true_worst, wn_star, w_star = brute_force(np.linspace(0.5, 3.0, 1001), between=True)
    return grid_worst, true_worst, wn_star, w_star


def test_rigorous_finds_the_interior_violation_that_the_grid_misses(resonance):
    grid_worst, true_worst, _, _ = resonance
    prob = resonance_problem(float(np.sqrt(grid_worst * true_worst)))
    design = dz.reference(prob)
    assert verify.certify(prob, design, box=False).ok  # the grid passes
    report = rg.prove(prob, design, time_limit=10.0)
    (o,) = report.specs
    assert o.status == "violated" and not report.ok
    p = o.point
    assert 0.5 < p["parameters"]["wn"] < 1.75  # between the grid points 0.5 and 1.75
    bound = float(np.sqrt(grid_worst * true_worst))
    ratio = resonance_ratio(np.array([[p["parameters"]["wn"]]]), np.array([[p["frequency"]]]))[0, 0]
    assert ratio > bound and p["excess"] == pytest.approx(ratio / bound - 1, rel=1e-9)


def test_a_violation_just_above_the_bound_is_never_proved(resonance):
    """The bound 1e-5 below the true worst: only a sliver of the box x band violates, and it must be found."""
    _, true_worst, wn_star, w_star = resonance
    prob = resonance_problem(true_worst * (1 - 1e-5))
    report = rg.prove(prob, dz.reference(prob), time_limit=20.0)
    o = report.specs[0]
    assert o.status == "violated"
    assert o.point["parameters"]["wn"] == pytest.approx(wn_star, rel=0.02)
    assert o.point["frequency"] == pytest.approx(w_star, rel=0.02)


def test_rigorous_proves_what_dense_sampling_confirms(resonance):
    _, true_worst, _, _ = resonance
    bound = 1.03 * true_worst
    prob = resonance_problem(bound)
    report = rg.prove(prob, dz.reference(prob), time_limit=20.0)
    (o,) = report.specs
    assert o.status == "proved" and o.left == 0.0 and o.boxes > 1
    assert report.stability.status == "proved" and report.ok
    # dense sampling agrees: below the bound over the box, and at DC and far above the grid (the tails)
    assert brute_force(np.linspace(0.5, 3.0, 2001), between=True)[0] < bound
    wn = np.linspace(0.5, 3.0, 201)[:, None]
    assert np.all(resonance_ratio(wn, np.geomspace(1e-9, 1e9, 2001)[None, :]) < bound)


def test_rigorous_stability_finds_the_interior_instability():
    prob = unstable_problem(min_frequency=5.0)  # the spec does not look where the closed loop goes unstable
    report = rg.prove(prob, dz.reference(prob), time_limit=10.0)
    st_ = report.stability
    assert st_.status == "violated" and not report.ok
    assert UNSTABLE[0] < st_.point["parameters"]["q"] < UNSTABLE[1]
    # Routh-Hurwitz, by hand: s^3 + s^2 + a1 s + 3/4 is unstable iff a1 < 3/4
    q = st_.point["parameters"]["q"]
    assert 0.5 + 100 / 9 * (q - 0.25) ** 2 < 0.75


def test_a_cancelled_integrator_is_not_a_proof_of_stability():
    """P = s/(s + 1) against G = 1/s: L = 1/(s + 1), but s (s + 1) + s = s (s + 2) has a closed-loop pole at 0."""
    prob = pb.from_dict({
        "name": "hidden", "plants": [{"name": "P", "tf": "s/(s + 1)"}], "grid": {"design": [0.1, 1.0]},
        "specs": [{"kind": "sensitivity", "bound": 2.0}], "reference": {"controller": "1/s"}})
    design = dz.reference(prob)
    assert not verify.certify(prob, design).stable
    report = rg.prove(prob, design, time_limit=5.0)
    assert report.stability.status != "proved" and not report.ok
    assert report.specs[0].status == "proved"  # |S| = |(s + 1)/(s + 2)| <= 1: the magnitude itself is fine


def test_a_short_time_limit_leaves_an_unresolved_fraction():
    prob = PROBLEMS["pump_actuator"]
    design = dz.load(ROOT / "docs" / "designs" / "pump_actuator.json")
    report = rg.prove(prob, design, time_limit=2.0)
    assert not report.ok
    sens = report.specs[2]
    assert sens.status == "unresolved" and 0 < sens.left <= 1 and sens.where and sens.reason == "time limit reached"
    assert all(o.status != "violated" for o in report.specs)  # a certified design: nothing is refuted


def test_a_delay_plant_is_unresolved_with_its_reason():
    prob = pb.from_dict({
        "name": "delay", "plants": [{"name": "P", "tf": "exp(-0.1*s)/(s + 1)"}], "grid": {"design": [0.1, 1.0]},
        "specs": [{"kind": "sensitivity", "bound": 2.0}], "reference": {"controller": "0.5"}})
    report = rg.prove(prob, dz.reference(prob), time_limit=2.0)
    assert report.specs[0].status == "unresolved" and "delay" in report.specs[0].reason
    assert report.stability.status != "proved"


# ---------------------------------------------------------------- the command line
def _write(tmp_path, bound):
    path = tmp_path / "p.toml"
    path.write_text(f"""
name = "lag"
[[plants]]
name = "P"
tf = "1/(s + 1)"
[grid]
design = [0.1, 1.0, 10.0]
[[specs]]
kind = "sensitivity"
bound = {bound}
[reference]
controller = "0.5/s"
""")
    return str(path)


def test_cli_rigorous_exit_codes_and_json(tmp_path, capsys):
    # L = 0.5/(s(s+1)): S = s(s+1)/(s^2 + s + 0.5), |S| peaks at 1.272 (dense sampling below)
    w = np.geomspace(1e-3, 1e3, 200001)
    peak = np.max(np.abs(1j * w * (1j * w + 1) / (0.5 - w**2 + 1j * w)))
    assert main(["check", _write(tmp_path, round(peak * 1.02, 4)), "--rigorous", "--time-limit", "20"]) == 0
    out = capsys.readouterr().out
    assert "PROVED" in out and "proved" in out
    assert main(["check", _write(tmp_path, round(peak * 0.98, 4)), "--rigorous", "--json"]) == 1
    import json

    data = json.loads(capsys.readouterr().out)
    assert data["specs"][0]["status"] == "violated" and data["ok"] is False


@pytest.mark.parametrize("args, message", [
    (["--rigorous", "--time-limit", "0"], "--time-limit: must be a positive number"),
    (["--rigorous", "--time-limit", "nan"], "--time-limit: must be a positive number"),
    (["--no-prove", "--time-limit", "5"], "--time-limit: not with --no-prove"),
])
def test_cli_rigorous_bad_flags(tmp_path, capsys, args, message):
    assert main(["check", _write(tmp_path, 2.0), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
