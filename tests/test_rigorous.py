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
from qftopt.verify import bnb, forms
from qftopt.verify import enclosures as en
from qftopt.verify import interval as iv
from qftopt.verify import rigorous as rg
from qftopt.verify import sampled as verify

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = {name: pb.load(ROOT / "problems" / f"{name}.toml") for name in ("pump_actuator", "qft_toolbox_ex2",
                                                                           "mass_spring")}
MODELS = [(name, k) for name, p in PROBLEMS.items() for k in range(len(p.plants))]
SLACK = 1e-9  # relative: the NumPy samples carry their own rounding (~1e-15); the boxes are far wider
BUDGET = 200_000  # boxes per branch and bound: the proofs below end by a box count (or sooner), never by the clock


def _box(prob, model, u_lo, u_width, lw, dw, form):
    """A parameter box (unit coordinates u_lo .. u_lo + u_width of each free parameter) and a frequency box."""
    free = en.free(prob, model)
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
    n_free = len(en.free(prob, model))
    free, lo, hi = _box(prob, model, rng.random(n_free), rng.random(n_free) * width, lw, dw, form)
    enclose = en.enclosure(prob, dz.Design(dz.TF.one(), dz.TF.one()), model, form, 0.0,
                           lambda loop, ev: loop.P.value())
    P = enclose(lo, hi, True)[0].v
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
    n_free = len(en.free(prob, model))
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
        whats = [lambda loop, ev: en.spec_forms("tracking", loop, ev(s.upper), True),
                 lambda loop, ev: en.spec_forms("tracking", loop, ev(s.lower), False)]
    else:
        sides = [np.abs(f / np.abs(ex.freqresp(s.bound, w, dict(prob.constants)))) ** 2]
        whats = [lambda loop, ev: en.spec_forms(s.kind, loop, ev(s.bound), True)]
    for sample, what in zip(sides, whats):
        enclose = en.enclosure(prob, design, model, form, 0.0, what, variants=(None, "low", "high"))
        c = 0.5 * (lo + hi)
        r = np.maximum(iv._up(hi - c), iv._up(c - lo))
        top = np.max(sample[keep])
        for box, mid in zip(*enclose(lo, hi, True)):  # every form is an enclosure (a hint is a factor, not a bound)
            if isinstance(box, forms.Hint):
                continue
            assert forms.mean_value_upper(box, mid, r)[0] >= top * (1 - SLACK), (type(box), top)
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
    report = rg.prove(prob, design, time_limit=np.inf, max_boxes=BUDGET)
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
    report = rg.prove(prob, dz.reference(prob), time_limit=np.inf, max_boxes=BUDGET)
    o = report.specs[0]
    assert o.status == "violated"
    assert o.point["parameters"]["wn"] == pytest.approx(wn_star, rel=0.02)
    assert o.point["frequency"] == pytest.approx(w_star, rel=0.02)


def test_rigorous_proves_what_dense_sampling_confirms(resonance):
    _, true_worst, _, _ = resonance
    bound = 1.03 * true_worst
    prob = resonance_problem(bound)
    report = rg.prove(prob, dz.reference(prob), time_limit=np.inf, max_boxes=BUDGET)
    (o,) = report.specs
    assert o.status == "proved" and o.left == 0.0 and o.boxes > 1
    assert report.stability.status == "proved" and report.ok
    # dense sampling agrees: below the bound over the box, and at DC and far above the grid (the tails)
    assert brute_force(np.linspace(0.5, 3.0, 2001), between=True)[0] < bound
    wn = np.linspace(0.5, 3.0, 201)[:, None]
    assert np.all(resonance_ratio(wn, np.geomspace(1e-9, 1e9, 2001)[None, :]) < bound)


def test_rigorous_stability_finds_the_interior_instability():
    prob = unstable_problem(min_frequency=5.0)  # the spec does not look where the closed loop goes unstable
    report = rg.prove(prob, dz.reference(prob), time_limit=np.inf, max_boxes=BUDGET)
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
    report = rg.prove(prob, design, time_limit=np.inf, max_boxes=BUDGET)
    assert report.stability.status != "proved" and not report.ok
    assert report.specs[0].status == "proved"  # |S| = |(s + 1)/(s + 2)| <= 1: the magnitude itself is fine


def test_a_box_budget_leaves_an_unresolved_fraction():
    """A budget of boxes, not of seconds: the same outcome on any machine (issue 19)."""
    prob = PROBLEMS["pump_actuator"]
    design = dz.load(ROOT / "docs" / "designs" / "pump_actuator.json")
    report = rg.prove(prob, design, time_limit=np.inf, max_boxes=60)
    assert not report.ok and report.max_boxes == 60
    sens = report.specs[2]
    assert sens.status == "unresolved" and 0 < sens.left <= 1 and sens.where and sens.reason == "box budget reached"
    assert all(o.status != "violated" for o in report.specs)  # a certified design: nothing is refuted
    assert all(o.boxes <= 60 * len([k for k in en.keys(prob) if k.job == j]) for j, o in enumerate(report.specs))


def test_a_search_that_will_not_close_in_the_time_left_stops_early():
    """The projection at the last pass's rate for the rest of the volume (figures typed here): 10 % of the volume in
    2 s leaves 40 % for at least 8 s."""
    assert rg.projection(0.5, 0.4, 2.0) == pytest.approx(8.0)
    assert rg.projection(0.4, 0.4, 2.0) == np.inf  # resolved nothing
    assert rg.projection(0.5, 0.0, 2.0) == 0.0  # closed
    assert rg.projection(0.5, 0.4, 0.1) == 0.0  # too short a pass to judge
    assert rg.hopeless({0: 8.0, 1: 3.0}, 10.0, 2) == {}
    alone = rg.hopeless({0: 8.0, 1: 3.0, 2: np.inf}, 7.0, 2)
    assert set(alone) == {0, 2} and "needs at least 8 s, more than the 7 s left" in alone[0]
    assert "resolved none" in alone[2]
    together = rg.hopeless({0: 6.0, 1: 5.0, 2: 4.0}, 7.0, 2)  # 15 s of work, 14 s on two processes
    assert set(together) == {0, 1, 2} and "need at least 15 s of processor time" in together[1]
    assert rg.hopeless({0: 6.0, 1: 5.0, 2: 4.0}, 7.0, 3) == {}
    assert rg.hopeless({0: np.inf}, np.inf, 2) == {}  # a box budget, no time limit
    assert rg.hopeless({0: np.inf}, 0.2, 2) == {}  # no further pass would run: the time limit ends it


def test_a_delay_plant_is_unresolved_with_its_reason():
    prob = pb.from_dict({
        "name": "delay", "plants": [{"name": "P", "tf": "exp(-0.1*s)/(s + 1)"}], "grid": {"design": [0.1, 1.0]},
        "specs": [{"kind": "sensitivity", "bound": 2.0}], "reference": {"controller": "0.5"}})
    report = rg.prove(prob, dz.reference(prob), time_limit=np.inf, max_boxes=BUDGET)
    assert report.specs[0].status == "unresolved" and "delay" in report.specs[0].reason
    assert report.stability.status != "proved"


# ---------------------------------------------------------------- a margin that vanishes as w -> 0
# P = k / (s (s + 1)) with G = F = H = 1: T = k / (s^2 + s + k), so |T|^2 = 1 + w^2 (2k - 1) / k^2 + O(w^4), and
# T_U = (s + 1) / (s/b + 1) has |T_U|^2 = 1 + w^2 (1 - 1/b^2) + O(w^4): T, T_U and T_L all tend to 1, and the margin
# of |T| <= |T_U| vanishes as w -> 0. With k in [2, 4] and b = 10 the w^2 coefficient of |T/T_U|^2 is at most
# 3/4 - 0.99 < 0 (k = 2); with k down to 0.8 and b = 2 it is 1 - 1/4 > 0 near k = 1: violated at low frequency.
def _vanishing(k_min, b):
    return pb.from_dict({
        "name": "vanishing", "parameters": {"k": {"min": k_min, "max": 4.0}},
        "plants": [{"name": "P", "tf": "k/(s*(s + 1))"}], "grid": {"design": [0.1, 1.0]},
        "specs": [{"kind": "tracking", "upper": f"(s + 1)/(s/{b} + 1)", "lower": "1/(s + 1)", "max_frequency": 0.5}],
        "reference": {"controller": "1"}})


def _vanishing_ratio(k, w, b):
    """max over the grid of |T / T_U| and min of |T / T_L|, typed here."""
    s = 1j * w
    t = k / (s * s + s + k)
    return np.max(np.abs(t * (s / b + 1) / (s + 1))), np.min(np.abs(t * (s + 1)))


def test_a_margin_that_vanishes_at_zero_frequency_is_proved():
    k, w = np.linspace(2.0, 4.0, 801)[:, None], np.geomspace(1e-6, 0.5, 4001)[None, :]
    upper, lower = _vanishing_ratio(k, w, 10.0)
    assert upper <= 1.0 and lower >= 1.0  # dense sampling: it holds, with nothing to spare at w -> 0
    prob = _vanishing(2.0, 10.0)
    report = rg.prove(prob, dz.reference(prob), time_limit=np.inf, max_boxes=20_000)
    assert report.ok and report.specs[0].status == "proved"
    plain = en.Methods(complement=False, reduce=False, discs=False, taylor=False, variants=(None,))
    before = rg.prove(prob, dz.reference(prob), time_limit=np.inf, max_boxes=20_000, methods=plain)
    assert before.specs[0].status == "unresolved" and before.specs[0].left > 0  # what the plain enclosure cannot do


def test_a_margin_that_turns_at_zero_frequency_is_refuted():
    prob = _vanishing(0.8, 2.0)
    report = rg.prove(prob, dz.reference(prob), time_limit=np.inf, max_boxes=20_000)
    o = report.specs[0]
    assert o.status == "violated"
    k, w = o.point["parameters"]["k"], o.point["frequency"]
    upper, lower = _vanishing_ratio(np.array([[k]]), np.array([[w]]), 2.0)
    assert w <= 0.5 and o.point["excess"] == pytest.approx(20 * np.log10(max(upper, 1 / lower)), rel=1e-9)
    assert o.point["excess"] > 1e-9


@pytest.mark.parametrize("model, change", [(0, "gain"), (3, "gain"), (3, "lead")])
def test_a_prefilter_a_hair_too_high_is_refuted_where_the_taylor_form_works(model, change):
    """The pump's solved design with F a hair too high at low frequency, where the tracking margin vanishes and the
    (mean-value) Taylor form proves boxes: "gain", F's gain 1 + 1e-6 times higher, so |T / T_U| -> 1 + 1e-6 as
    w -> 0; "lead", F times (s / z + 1) / (s / (z (1 + 1e-5)) + 1) with z = sqrt(2e-4), which adds 0.1 w^2 to
    |F|^2 below z: more than P4's margin of about -0.053 w^2 (|T / T_U|^2 - 1 at its worst plant, by NumPy) and less
    than P1's. The branch and bound must refute it below 0.01 rad/s; the point's excess is recomputed here by NumPy."""
    prob = PROBLEMS["pump_actuator"]
    good = dz.load(ROOT / "docs" / "designs" / "pump_actuator.json")
    f = good.prefilter
    if change == "gain":
        bad = dz.Design(good.controller, dz.TF(f.zeros, f.poles, f.gain * (1 + 1e-6)))
    else:
        z1 = np.sqrt(2e-4)
        z2 = z1 * (1 + 1e-5)
        bad = dz.Design(good.controller, dz.TF(np.r_[f.zeros, -z1], np.r_[f.poles, -z2], f.gain * z2 / z1))
    task = en.build(prob, bad, en.Key(0, model, "low", 0))
    assert task.taylor is not None
    res = bnb.run(task, np.inf, 20_000)
    assert res.point is not None and res.frequency < 0.01
    names = en.free(prob, model)
    w = np.array([res.frequency])
    env = {**{k: np.asarray(v) for k, v in prob.constants.items()}, **{p.name: p.nominal for p in prob.parameters},
           **{p.name: np.array([res.point[j]]) for j, p in enumerate(names)}}
    P = ex.freqresp(prob.plants[model].tf, w, env)
    G, F = bad.controller.freqresp(w), bad.prefilter.freqresp(w)
    H = ex.freqresp(prob.sensor, w, dict(prob.constants))
    db = 20 * np.log10(np.abs(F * G * P / (1 + G * P * H) / ex.freqresp(prob.specs[0].upper, w, dict(prob.constants))))
    assert db[0] > 1e-9 and res.excess == pytest.approx(db[0], rel=1e-6)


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


# ---------------------------------------------------------------- worker processes
SPAWNED = """
import json, multiprocessing as mp, sys
import numpy as np
if __name__ == "__main__":
    mp.set_start_method("spawn")
    from qftopt.problem import loader as pb
    from qftopt.lti import design as dz
    from qftopt import parallel
    from qftopt.verify import rigorous as rg
    prob = pb.load(sys.argv[1])
    report = rg.prove(prob, dz.reference(prob), np.inf, max_boxes=20000, jobs=2, pmap=parallel.pmap)
    print(json.dumps({"method": mp.get_start_method(),
                      "specs": [[o.status, o.boxes, o.left] for o in [*report.specs, report.stability]]}))
"""
VANISHING_TOML = """
name = "vanishing"
[parameters]
k = { min = 2.0, max = 4.0 }
[[plants]]
name = "P"
tf = "k/(s*(s + 1))"
[grid]
design = [0.1, 1.0]
[[specs]]
kind = "tracking"
upper = "(s + 1)/(s/10.0 + 1)"
lower = "1/(s + 1)"
max_frequency = 0.5
[reference]
controller = "1"
"""


def test_the_proof_on_two_spawned_workers_matches_the_serial_proof(tmp_path):
    """Workers under spawn (macOS, Windows) rebuild their enclosures from the problem and the design they are sent."""
    import json
    import subprocess
    import sys

    script, problem = tmp_path / "spawned.py", tmp_path / "vanishing.toml"
    script.write_text(SPAWNED, encoding="utf-8")
    problem.write_text(VANISHING_TOML, encoding="utf-8")
    done = subprocess.run([sys.executable, str(script), str(problem)], capture_output=True, text=True, cwd=tmp_path,
                          timeout=600, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    spawned = json.loads(done.stdout.strip().splitlines()[-1])
    prob = pb.load(problem)
    serial = rg.prove(prob, dz.reference(prob), np.inf, max_boxes=20000)
    assert spawned["method"] == "spawn" and serial.ok
    assert spawned["specs"] == [[o.status, o.boxes, o.left] for o in [*serial.specs, serial.stability]]
