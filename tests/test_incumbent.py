"""The incumbent only improves: on a ridge problem constructed here (a PI controller on a 4-parameter lag family,
margins 1.2, disturbance rejection), a warm start from a certified design at the edge of the feasible set (found
by a brute-force NumPy scan typed in this file) never ends worse than that design, and a cold solve at default
flags comes within 0.5 dB of the scan's best."""

from __future__ import annotations

import numpy as np
import pytest

import qftopt
from qftopt.lti.design import Design
from qftopt.lti.tf import TF
from qftopt.problem import loader as pb
from qftopt.verify.sampled import certify

DB = 20 / np.log(10)

RIDGE = """
name = "lag4_pi"
[parameters]
K = { min = 1.0, max = 3.0 }
tau = { min = 0.5, max = 2.0 }
wa = { min = 10.0, max = 30.0 }
wb = { min = 30.0, max = 100.0 }
[[plants]]
name = "P"
tf = "K / ((tau*s + 1)*(s/wa + 1)*(s/wb + 1))"
[grid]
design = [0.01, 0.1, 0.3, 1, 2, 5, 10, 30, 100]
check = { min = 0.01, max = 1000, points = 300 }
parameter_points = 3
[[specs]]
kind = "stability"
bound = 1.2
[[specs]]
kind = "sensitivity"
bound = "2*s/(s + 1)"
[controller]
integrators = 1
real_zeros = 1
box = [0.1, 100]
[prefilter]
[objective]
minimize = "hf_gain"
"""


def excess(k: np.ndarray, z: np.ndarray, points: int = 300) -> np.ndarray:
    """For G = k (s/z + 1)/s, (n,) each: the worst ratio of |T| to 1.2 and of |S| to |2 s/(s + 1)| over the
    3 x 3 x 3 x 3 grid of K/((tau s + 1)(s/wa + 1)(s/wb + 1)) and ``points`` frequencies from 0.01 to 1000 rad/s."""
    w = np.geomspace(0.01, 1000, points)
    s = 1j * w
    K, tau, wa, wb = (a.ravel() for a in np.meshgrid(np.linspace(1, 3, 3), np.linspace(0.5, 2, 3),
                                                     np.linspace(10, 30, 3), np.linspace(30, 100, 3), indexing="ij"))
    P = K[:, None] / ((tau[:, None] * s + 1) * (s / wa[:, None] + 1) * (s / wb[:, None] + 1))
    G = k[:, None] * (s / z[:, None] + 1) / s
    L = G[:, None, :] * P[None]
    t = np.abs(L / (1 + L)).max(axis=(1, 2)) / 1.2
    sens = (np.abs(1 / (1 + L)) / np.abs(2 * s / (s + 1))).max(axis=(1, 2))
    return np.maximum(t, sens)


def stable(k: float, z: float) -> bool:
    """Routh-free check: the closed-loop polynomial s (tau s + 1)(s/wa + 1)(s/wb + 1) + k K (s/z + 1) of every
    grid plant has its roots left of the axis."""
    for K in np.linspace(1, 3, 3):
        for tau in np.linspace(0.5, 2, 3):
            for wa in np.linspace(10, 30, 3):
                for wb in np.linspace(30, 100, 3):
                    den = np.polymul(np.polymul([tau, 1.0, 0.0], [1 / wa, 1.0]), [1 / wb, 1.0])
                    if np.roots(np.polyadd(den, k * K * np.array([1 / z, 1.0]))).real.max() >= 0:
                        return False
    return True


@pytest.fixture(scope="module")
def ridge(tmp_path_factory):
    """The problem and the scan's best design: over 31 zeros, the lowest k that meets both specs on the check grid
    (a scan of 41 gains, then 30 bisections between the last failing and the first passing gain); at the zero of
    lowest k_hf = k/z, the lowest k again on 100 times as many frequencies (the peaks between check frequencies)."""
    path = tmp_path_factory.mktemp("ridge") / "ridge.toml"
    path.write_text(RIDGE)
    z = np.geomspace(0.1, 100, 31)
    ks = np.geomspace(0.01, 100, 41)
    ok = np.stack([excess(np.full(z.size, k), z) <= 1 for k in ks])  # (gains, zeros)
    z, first = z[ok.any(axis=0)], np.argmax(ok, axis=0)[ok.any(axis=0)]
    lo, hi = ks[np.maximum(first - 1, 0)], ks[first]
    for _ in range(30):
        m = np.sqrt(lo * hi)
        good = excess(m, z) <= 1
        lo, hi = np.where(good, lo, m), np.where(good, m, hi)
    i = int(np.argmin(hi / z))
    zi = np.array([z[i]])
    lo, hi = np.array([lo[i]]), np.array([hi[i] * 1.01])
    for _ in range(30):
        m = np.sqrt(lo * hi)
        good = excess(m, zi, 30_000) <= 1
        lo, hi = np.where(good, lo, m), np.where(good, m, hi)
    k, zi = float(hi[0]) * (1 + 1e-6), float(zi[0])
    assert excess(np.array([k]), np.array([zi]), 30_000)[0] <= 1 < excess(np.array([k * 0.999]), np.array([zi]))[0]
    assert stable(k, zi)
    design = Design(TF(np.array([-zi]), np.array([0.0]), k / zi), TF(np.zeros(0), np.zeros(0), 1.0))
    return pb.load(path), design, np.log(k / zi)


def test_the_scan_design_is_certified_at_the_edge(ridge):
    problem, design, _ = ridge
    report = certify(problem, design)
    assert report.ok  # the grid plants are the family's extremes here, so the box search finds nothing worse
    assert min(r.margin_db for r in report.specs) < 0.01  # at the edge: 0.1 % less gain fails the scan


def test_a_warm_start_from_a_certified_design_never_ends_worse(ridge):
    problem, design, objective = ridge
    sol = qftopt.solve(problem, starts=1, jobs=1, initial=design, prove_time=None, bound_time=None)
    assert sol.ok
    assert np.log(sol.design.controller.gain) <= objective + 1e-9
    assert certify(problem, sol.design).ok


def test_a_cold_solve_comes_within_half_a_db_of_the_scan(ridge):
    problem, _, objective = ridge
    sol = qftopt.solve(problem, prove_time=None, bound_time=None)
    assert sol.ok
    assert DB * np.log(sol.design.controller.gain) <= DB * objective + 0.5


def test_the_lower_bound_holds_below_the_scan_design_and_closes_near_it(ridge):
    """The bound is over every certified design of the structure, the scan's edge design among them; on this ridge
    it also closes within 0.1 dB of it (a box budget: the same result at any load)."""
    from qftopt.synth.lowerbound import lower_bound

    problem, _, objective = ridge
    lb = lower_bound(problem, seconds=600, max_boxes=1500)
    assert lb.status == "closed"
    assert lb.value <= objective
    assert DB * lb.value >= DB * objective - 0.1


def test_the_margin_continuation_ends_on_the_ridge(ridge):
    """At the default 0.02 dB margin the cold solve stops 0.03 dB above the scan's edge design; re-solved with the
    margin shrunk (0.002 dB) and polished (:mod:`qftopt.synth.polish`), it ends within 0.01 dB of it, certified,
    and states the smaller margin it used."""
    from qftopt.studies.designfile import solution_dict
    from qftopt.synth.exchange import MARGIN_DB

    problem, _, objective = ridge
    sol = qftopt.solve(problem, prove_time=None, bound_time=None)
    assert sol.ok and certify(problem, sol.design).ok
    assert DB * np.log(sol.design.controller.gain) <= DB * objective + 0.01
    assert solution_dict(problem, sol)["solver"]["margin"]["db"] < MARGIN_DB


def test_a_richer_structure_never_ends_worse(ridge):
    """One more real zero and real pole on the controller contains the ridge's PI: the richer solve (reduced
    structures first, the API's default) ends certified and within 0.01 dB of the scan's edge design, or below
    it. (Cold from its own global stage alone, at two starts, it ends at k_hf 12.3 dB, 16 dB above.)"""
    import dataclasses

    problem, _, objective = ridge
    st = problem.controller
    rich = dataclasses.replace(problem, controller=dataclasses.replace(st, real_zeros=st.real_zeros + 1,
                                                                       real_poles=st.real_poles + 1))
    sol = qftopt.solve(rich, starts=2, jobs=1, prove_time=None, bound_time=None)
    assert sol.ok and certify(rich, sol.design).ok
    assert sol.design.controller.zeros.size == 2 and sol.design.controller.poles.size == 2  # the richer structure
    assert DB * np.log(sol.design.controller.gain) <= DB * objective + 0.01


def _polish_setup(problem, design):
    """The screen of the solve and the exchange loop's starting data at ``design`` (no round solved)."""
    from qftopt.qft import family as fam
    from qftopt.synth import exchange
    from qftopt.synth.frequencies import subset
    from qftopt.synth.screen import Screen
    from qftopt.synth.solve import screen_frequencies
    from qftopt.synth.start import design_point
    from qftopt.synth.structure import Layout

    layout = Layout.of(problem.controller, problem.prefilter)
    family = fam.build(problem, problem.grid.check_parameter_points)
    screen = Screen(problem, family, screen_frequencies(problem))
    x0 = design_point(layout, design)
    ws = exchange.initial_working_set(problem, screen, layout, x0, exchange.nyquist_applies(screen, layout))
    r = exchange.StartResult(0, "screened", x0, float(layout.controller.log_hf_gain(x0)), [], [], 0.0, ws,
                             subset(family, np.arange(0)))
    return layout, screen, r


def test_the_polish_moves_a_conservative_design_to_the_scans_edge(ridge):
    """From a design 1 dB above the scan's edge (the same zero, gain x 1.12: feasible by the typed scan), the polish
    steps down the ridge to within 0.01 dB of the scan's edge design; every accepted step passed the screen, so the
    design it returns meets both specs on the check grid by the typed brute force, and its certificate passes."""
    from qftopt.synth import polish

    problem, design, objective = ridge
    z = -float(design.controller.zeros[0].real)
    k = float(design.controller.gain) * z * 10 ** (1 / 20)  # G = k (s/z + 1)/s: k_hf = k/z, 1 dB up
    assert excess(np.array([k]), np.array([z]))[0] <= 1 and stable(k, z)  # a feasible start, by the scan's own test
    start = Design(TF(np.array([-z]), np.array([0.0]), k / z), design.prefilter)
    layout, screen, r = _polish_setup(problem, start)
    got = polish.polish(problem, layout, screen, r, seconds=120)
    assert got.result is not None and got.accepted >= 1
    assert DB * got.before == pytest.approx(DB * objective + 1, abs=1e-6)
    assert DB * got.after <= DB * objective + 0.01
    x = got.result.x
    g = layout.controller.to_tf(x[: layout.size])
    k_new, z_new = float(g.gain) * -float(g.zeros[0].real), -float(g.zeros[0].real)
    assert excess(np.array([k_new]), np.array([z_new]))[0] <= 1 and stable(k_new, z_new)
    assert certify(problem, Design(g, design.prefilter)).ok
    assert screen.family.size == 81  # the screen is left as it was


def test_the_polish_never_returns_a_design_the_screen_fails(ridge, monkeypatch):
    """With no margin in its NLP (so that a step lands on working pairs' bounds and the excess between them shows),
    every design the polish accepts still passes the typed brute force on the check grid: the screen, not the NLP,
    accepts a step."""
    from qftopt.synth import exchange, polish

    problem, design, objective = ridge
    monkeypatch.setattr(polish, "MARGIN", exchange.Margin(0.0, 0.0))
    z = -float(design.controller.zeros[0].real)
    k = float(design.controller.gain) * z * 10 ** (1 / 20)
    layout, screen, r = _polish_setup(problem, Design(TF(np.array([-z]), np.array([0.0]), k / z), design.prefilter))
    accepted = []
    original = polish.Multipliers

    def spy(keys, res):  # built exactly when a step is accepted: record its design
        accepted.append(res.x[: layout.size].copy())
        return original(keys, res)

    monkeypatch.setattr(polish, "Multipliers", spy)
    got = polish.polish(problem, layout, screen, r, seconds=120)
    assert len(accepted) == got.accepted
    for x in accepted:
        g = layout.controller.to_tf(x)
        kk, zz = float(g.gain) * -float(g.zeros[0].real), -float(g.zeros[0].real)
        assert excess(np.array([kk]), np.array([zz]))[0] <= 1 + 1e-12
    assert DB * got.after >= DB * objective - 0.01  # and not below the scan's edge (which is on 100x the grid)


def test_with_no_start_from_the_global_stage_the_fallback_still_finds_the_ridge(ridge, monkeypatch):
    """The global stage made to find nothing (as on a problem where its nominal test is conservative): the exchange
    loop from the fallback starts ends certified, meets both specs by the typed brute force, and comes within 0.5 dB
    of the scan's edge design."""
    from qftopt.synth import shaping

    problem, _, objective = ridge
    monkeypatch.setattr(shaping, "run", lambda *a, **k: shaping.StageResult([], 4096, 0, 0, 0.0, np.inf, []))
    sol = qftopt.solve(problem, starts=2, jobs=1, prove_time=None, bound_time=None)
    assert sol.ok and certify(problem, sol.design).ok
    g = sol.design.controller
    z = -float(g.zeros[0].real)
    k = float(g.gain) * z
    assert excess(np.array([k]), np.array([z]))[0] <= 1 and stable(k, z)
    assert DB * np.log(g.gain) <= DB * objective + 0.5
