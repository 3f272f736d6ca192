"""Tracking in ``mode = "spread"``: the dense spread, the NLP's pair constraint, the prefilter step, a solve.

Expected values come from plain NumPy with the plant, the bounds and the demo's controller typed here
(QFT Toolbox example 2: P = k a/(s (s + a)), H = 1), not from qftopt's evaluators.
"""

from __future__ import annotations

import re
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from qftopt import cli
from qftopt.lti.tf import TF
from qftopt.problem import loader as pb
from qftopt.qft import dense
from qftopt.qft import family as fam
from qftopt.synth import exchange, nlp, spreadmode
from qftopt.synth.screen import Screen
from qftopt.synth.structure import Layout

EX2 = Path(__file__).resolve().parents[1] / "problems" / "qft_toolbox_ex2.toml"
G_NUM, G_DEN = [3.0787e6, 3.5365e8, 3.8529e8], [1, 1528.8, 1.0636e6, 4.2810e7]  # the demo's controller


def tu(s):
    return 0.6584 * (s + 30) / (s**2 + 4 * s + 19.752)


def tl(s):
    return 120 / (s**3 + 17 * s**2 + 82 * s + 120)


def ex2_text(reference: bool = True, **prefilter) -> str:
    text = EX2.read_text().replace('kind = "tracking"\n', 'kind = "tracking"\nmode = "spread"\n', 1)
    if not reference:
        text = re.sub(r"\n\[reference\]\n(?:[^\[\n][^\n]*\n?)*", "\n", text)
    if prefilter:
        body = "".join(f"{k} = {v}\n" for k, v in prefilter.items())
        text = re.sub(r"\[prefilter\]\n(?:[^\[\n#][^\n]*\n)*", "[prefilter]\n" + body, text)
    return text


def load(tmp_path, text: str) -> pb.Problem:
    path = tmp_path / "ex2_spread.toml"
    path.write_text(text)
    return pb.load(path)


def brute_t0(G, k, a, w):
    """|T0| = |G P/(1 + G P)| for plants (k, a) at w: (n_plants, n_freq)."""
    s = 1j * w[None, :]
    P = k[:, None] * a[:, None] / (s * (s + a[:, None]))
    return np.abs(G[None, :] * P / (1 + G[None, :] * P))


def test_mode_parses_and_defaults_to_joint(tmp_path):
    joint = pb.load(EX2)
    assert [s.mode for s in joint.specs] == ["joint"] * 3
    spread = load(tmp_path, ex2_text())
    assert spread.specs[2].mode == "spread" and spreadmode.spread_index(spread) == 2
    assert spreadmode.spread_index(joint) is None


def test_dense_spread_against_brute_force(tmp_path):
    problem = load(tmp_path, ex2_text())
    family = fam.build(problem, 5)
    w = np.geomspace(0.03, 30, 240)
    G = np.polyval(G_NUM, 1j * w) / np.polyval(G_DEN, 1j * w)
    got = spreadmode.spread(problem, problem.specs[2], dense.Responses.of(family, w), G)
    k, a = family.values["k"], family.values["a"]
    t0 = brute_t0(G, k, a, w)
    spread_db = 20 * np.log10(t0.max(axis=0)) - 20 * np.log10(t0.min(axis=0))
    allowed = 20 * np.log10(np.abs(tu(1j * w))) - 20 * np.log10(np.abs(tl(1j * w)))
    band = (w >= 0.1) & (w <= 10)
    np.testing.assert_allclose(got.excess[band], (spread_db - allowed)[band], rtol=1e-9, atol=1e-9)
    assert np.all(got.excess[~band] == -np.inf)
    np.testing.assert_allclose(t0[got.hi, np.arange(w.size)], t0.max(axis=0), rtol=1e-12)
    np.testing.assert_allclose(t0[got.lo, np.arange(w.size)], t0.min(axis=0), rtol=1e-12)
    # the demo's loop is wide: its spread meets the allowance in the band but for the first decade's edge
    assert got.worst == pytest.approx(float(np.max((spread_db - allowed)[band])), abs=1e-9)


def test_spread_constraint_is_the_pairwise_spread_and_ignores_the_prefilter(tmp_path):
    problem = load(tmp_path, ex2_text())
    layout = Layout.of(problem.controller, problem.prefilter)
    lo, hi = layout.bounds()
    rng = np.random.default_rng(3)
    x = lo + (hi - lo) * rng.uniform(0.2, 0.8, lo.size)
    w, (k1, a1), (k2, a2) = 2.0, (1.0, 10.0), (10.0, 1.0)
    s = 1j * w
    p1, p2 = k1 * a1 / (s * (s + a1)), k2 * a2 / (s * (s + a2))
    d = np.zeros(nlp.DATA_ROWS)
    R = nlp.Row
    d[R.W], d[R.P_RE], d[R.P_IM], d[R.Q_RE], d[R.Q_IM], d[R.H_RE] = w, p1.real, p1.imag, p2.real, p2.imag, 1.0
    d[R.UPPER], d[R.LOWER] = np.log(abs(tu(s)) ** 2), np.log(abs(tl(s)) ** 2)
    f = nlp._pair_function(layout, "spread", False)
    got = np.asarray(f(ca.DM(x), ca.DM(d))).ravel()
    g_tf = layout.controller.to_tf(x)
    G = np.polyval(g_tf.num, s) / np.polyval(g_tf.den, s)
    l1, l2 = (np.log(abs(G * p / (1 + G * p)) ** 2) for p in (p1, p2))
    gap = d[R.UPPER] - d[R.LOWER]
    np.testing.assert_allclose(got, [l1 - l2 - gap, l2 - l1 - gap], rtol=1e-9, atol=1e-12)
    y = x.copy()
    y[layout.prefilter.offset :] = lo[layout.prefilter.offset :]
    np.testing.assert_allclose(np.asarray(f(ca.DM(y), ca.DM(d))).ravel(), got, rtol=0, atol=0)


def test_a_prefilter_that_cannot_place_the_spread_is_a_failure_with_the_binding_spec(tmp_path):
    # prefilter poles at 500 rad/s or above: |F| ~ 1 in the band, so |T| ~ |T0|, and with the demo's wide loop
    # |T0(j10)| ~ 1 while |T_U(j10)| = 0.23: no prefilter of this box meets tracking
    problem = load(tmp_path, ex2_text(complex_poles=1, box="[500, 1000]", damping="[0.3, 1.0]"))
    assert brute_t0(np.polyval(G_NUM, 10j) / np.polyval(G_DEN, 10j) * np.ones(1), np.array([1.0]), np.array([1.0]),
                    np.array([10.0]))[0, 0] > 2 * abs(tu(10j))
    layout = Layout.of(problem.controller, problem.prefilter)
    x = np.concatenate([layout.controller.from_tf(TF.from_coeffs(G_NUM, G_DEN), "controller"),
                        [np.log(700.0), 0.7]])
    screen = Screen(problem, fam.build(problem, 5), np.geomspace(0.01, 1e4, 600))
    e = spreadmode.screen_spread(problem, screen, layout, x, 2)
    fitted, binding = spreadmode.fit_prefilter(problem, screen, layout, x, 2, e, {})
    assert fitted is None
    assert binding["spec"] == "tracking (W7)" and "spread mode" in binding["reason"]
    result = exchange.run(problem, layout, screen, x)  # the exchange loop: a failed start, never a success
    assert result.status == "not converged"
    assert result.binding[0]["spec"] == "tracking (W7)" and "spread mode" in result.binding[0]["reason"]


def test_check_of_a_spread_problem_checks_tracking_and_shows_the_spread(tmp_path, capsys):
    path = tmp_path / "ex2_spread.toml"
    path.write_text(ex2_text())
    code = cli.main(["check", str(path)])
    out = capsys.readouterr().out
    assert code == 1  # the demo's design misses |T| >= |T_L| by 4e-5 dB at 0.1 rad/s, spread mode or not
    assert re.search(r"tracking \(W7\)\s+\+3\.\d+e-05 dB", out), out
    assert "note: spread (tracking (W7), information)" in out


def test_solve_in_spread_mode_is_verified_by_brute_force(tmp_path):
    from qftopt.synth.solve import solve

    problem = load(tmp_path, ex2_text(reference=False))
    sol = solve(problem, starts=1, jobs=1, prove_time=None)
    assert sol.status == "verified", sol.binding
    g, f = sol.design.controller, sol.design.prefilter
    grid = np.geomspace(1, 10, 13)
    k, a = (v.ravel() for v in np.meshgrid(grid, grid))
    w = np.geomspace(0.1, 10, 1500)
    s = 1j * w
    G = np.polyval(g.num, s) / np.polyval(g.den, s)
    F = np.polyval(f.num, s) / np.polyval(f.den, s)
    t = np.abs(F)[None, :] * brute_t0(G, k, a, w)
    assert np.all(t <= np.abs(tu(s)) * (1 + 1e-9)) and np.all(t >= np.abs(tl(s)) * (1 - 1e-9))
    t0 = brute_t0(G, k, a, w)
    spread_db = 20 * np.log10(t0.max(axis=0) / t0.min(axis=0))
    assert np.all(spread_db <= 20 * np.log10(np.abs(tu(s)) / np.abs(tl(s))) + 1e-9)
    assert any(n.startswith("spread (tracking (W7), information)") for n in sol.report.notes)


def test_a_prefilter_above_its_max_hf_gain_is_outside_the_structure(pump):
    # the founding problem's prefilter: a zero pair and two real poles with F(inf) <= 1 (max_hf_gain)
    layout = Layout.of(pump.controller, pump.prefilter)
    lo, hi = layout.bounds()
    rng = np.random.default_rng(5)
    seen = set()
    for _ in range(40):
        x = lo + (hi - lo) * rng.uniform(size=lo.size)
        f = layout.prefilter.to_tf(x)
        f_inf = abs(f.num[0] / f.den[0])  # equal degrees: the ratio of the leading coefficients
        seen.add(f_inf <= 1)
        assert spreadmode.within_structure(layout, x) == (f_inf <= 1)
    assert seen == {True, False}
