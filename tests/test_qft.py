"""Templates and bounds against independent evaluations.

The bound property test checks "L0 is allowed by the bound" against a direct
evaluation of every spec over the whole template with :func:`qftopt.qft.specs.closed_loop`
(G = L0/(P0 H) for every plant), on the founding problem and on the QFT
Toolbox example 2.
"""

from __future__ import annotations

import functools
import tomllib
import zlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qftopt.problem import expr as ex
from qftopt.problem import loader as pb
from qftopt.qft import bounds as qft
from qftopt.qft import family as fam
from qftopt.qft import specs as sp
from qftopt.qft import spread

ROOT = Path(__file__).resolve().parents[1]
EDGE_TOL_DB = 1e-3  # points this close to an edge are within the resolution (edges are bisected to 1e-4 dB)
COEF = st.sampled_from([0.0]) | st.floats(-10, -1e-6) | st.floats(1e-6, 10)  # no products below 1e-308
KINDS = ("stability", "sensitivity", "tracking", "input_disturbance", "control_effort", "noise_effort", "disturbance")


ALL_KINDS_SPECS = """
[[specs]]
kind = "input_disturbance"
bound = 0.01
[[specs]]
kind = "control_effort"
bound = "300*(s/10 + 1)/(s/100 + 1)"
[[specs]]
kind = "noise_effort"
bound = 500
min_frequency = 1
[[specs]]
kind = "disturbance"
bound = 1e-4
max_frequency = 50
"""


def load(name: str) -> pb.Problem:
    """A problem file; "all_kinds" is the founding problem plus one spec of each remaining kind."""
    if name != "all_kinds":
        return pb.load(ROOT / "problems" / f"{name}.toml")
    text = (ROOT / "problems" / "pump_actuator.toml").read_text()
    return pb.from_dict(tomllib.loads(text.replace("\n[controller]", ALL_KINDS_SPECS + "\n[controller]")))


@functools.cache
def setup(name: str):
    """(problem, family, w, bounds, P (n_plants, n_freq), Pd or None, H (n_freq,)) for a problem file."""
    problem = load(name)
    family = fam.build(problem)
    design = np.asarray(problem.grid.design)
    w = design if design.size <= 14 else design[[0, 6, 12, 17, 21, 25, 30, 35, 39]]
    bounds = qft.compute_bounds(problem, family, w, phase_step=5.0)
    P = family.response(w)
    Pd = family.response(w, "disturbance") if all(m.disturbance is not None for m in problem.plants) else None
    H = ex.freqresp(problem.sensor, w, dict(problem.constants))
    return problem, family, w, bounds, P, Pd, H


def direct_ok(spec, problem, P, P0, Pd, H, w, L0) -> bool:
    """Does the spec hold over the whole template for the nominal loop L0, evaluated plant by plant?"""
    if not sp.applies(spec, np.array([w]))[0]:
        return True
    val = sp.closed_loop(spec.kind, sp.Loop(P=P, G=L0 / (P0 * H), F=1.0, H=H, Pd=Pd))
    if spec.kind == "tracking":
        up, lo = sp.tracking_bounds(spec, np.array([w]), problem.constants)
        db = 20 * np.log10(np.abs(val))
        return bool(db.max() - db.min() <= 20 * np.log10(up[0] / lo[0]))
    return bool(np.all(np.abs(val) <= sp.bound_magnitude(spec, np.array([w]), problem.constants)[0]))


@pytest.mark.parametrize("name", ["pump_actuator", "qft_toolbox_ex2", "all_kinds"])
@settings(max_examples=300, deadline=None, derandomize=True)
@given(data=st.data())
def test_bound_agrees_with_direct_evaluation(name, data):
    problem, family, w, bounds, P, Pd, H = setup(name)
    j = data.draw(st.integers(0, w.size - 1), label="frequency index")
    k = data.draw(st.integers(0, bounds.phase.size - 1), label="phase index")
    edges = np.concatenate([np.r_[b[j].lower[k], b[j].upper[k]] for b in bounds.by_spec.values()])
    edges = edges[np.isfinite(edges)]
    if edges.size and data.draw(st.booleans(), label="next to an edge"):  # where a wrong bound would show
        offset = data.draw(st.floats(-3.0, 3.0).filter(lambda x: abs(x) >= 2 * EDGE_TOL_DB), label="offset dB")
        mag = float(data.draw(st.sampled_from(edges), label="edge dB")) + offset
    else:
        mag = data.draw(st.floats(-70.0, 90.0), label="|L0| dB")
    L0 = 10 ** (mag / 20) * np.exp(1j * np.radians(bounds.phase[k]))
    Pj, Pdj = P[:, j], None if Pd is None else Pd[:, j]
    all_ok, near_any = True, False
    for spec in problem.specs:
        b = bounds.by_spec[spec.label][j]
        edges = np.r_[b.lower[k], b.upper[k]]
        near = bool(np.any(np.abs(edges[np.isfinite(edges)] - mag) < EDGE_TOL_DB))
        near_any |= near
        ok = direct_ok(spec, problem, Pj, Pj[family.nominal], Pdj, H[j], w[j], L0)
        all_ok &= ok
        if not near and bool(b.allows(bounds.phase[k], mag)) != ok:
            # only a sliver thinner than the tracking scan's fine step may be missed
            assert spec.kind == "tracking" and sliver(spec, problem, Pj, Pj[family.nominal], H[j], w[j],
                                                      bounds.phase[k], mag), (spec.label, w[j], bounds.phase[k], mag)
            near_any = True
    if not near_any:
        assert bool(bounds.combined[j].allows(bounds.phase[k], mag)) == all_ok


def sliver(spec, problem, P, P0, H, w, phase, mag) -> bool:
    """Does the direct verdict change within the fine step of ``mag``?"""
    verdicts = {direct_ok(spec, problem, P, P0, None, H, w, 10 ** (x / 20) * np.exp(1j * np.radians(phase)))
                for x in mag + np.linspace(-spread.FINE_STEP, spread.FINE_STEP, 41)}
    return len(verdicts) == 2


@pytest.mark.parametrize("kind", KINDS)
def test_lft_coefficients_reproduce_closed_loop(kind):
    rng = np.random.default_rng(zlib.crc32(kind.encode()))  # hash() of a str is salted per process
    P, H, Pd, L = (rng.normal(size=50) + 1j * rng.normal(size=50) for _ in range(4))
    alpha, beta = qft.lft_coefficients(kind, P, H, Pd)
    direct = sp.closed_loop(kind, sp.Loop(P=P, G=L / (P * H), F=1.0, H=H, Pd=Pd))
    np.testing.assert_allclose((alpha * L + beta) / (1 + L), direct, rtol=1e-10)


@settings(max_examples=200, deadline=None)
@given(A=COEF, B=COEF, C=COEF)
def test_quadratic_forbidden_matches_a_sign_scan(A, B, C):
    lo, hi = qft.quadratic_forbidden(np.array([A]), np.array([B]), np.array([C]))
    x = np.linspace(-60, 60, 4001)
    m = 10 ** (x / 20)
    g = A * m**2 + B * m + C
    with np.errstate(invalid="ignore"):
        inside = np.any((lo[0][None, :] < x[:, None]) & (x[:, None] < hi[0][None, :]), axis=1)
    clear = np.abs(g) > 1e-6 * (abs(A) * m**2 + abs(B) * m + abs(C) + 1e-300)
    assert np.array_equal(inside[clear], (g > 0)[clear])


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.floats(-50, 50), st.floats(0.01, 30), st.booleans(), st.booleans()), max_size=12))
def test_union_is_the_membership_of_any_interval(items):
    lo = np.array([[-np.inf if a else s for s, _, a, _ in items] + [np.nan]])
    hi = np.array([[np.inf if b else s + d for s, d, _, b in items] + [np.nan]])
    out_lo, out_hi = spread.union(lo, hi)
    x = np.linspace(-100, 100, 20001)
    with np.errstate(invalid="ignore"):
        want = np.any((lo[0][None, :] < x[:, None]) & (x[:, None] < hi[0][None, :]), axis=1)
        got = np.any((out_lo[0][None, :] < x[:, None]) & (x[:, None] < out_hi[0][None, :]), axis=1)
    edges = np.r_[lo[0], hi[0]]
    clear = np.min(np.abs(x[:, None] - edges[np.isfinite(edges)][None, :]), axis=1, initial=np.inf) > 1e-9
    assert np.array_equal(want[clear], got[clear])
    valid = ~np.isnan(out_lo[0])
    assert np.all(out_hi[0][valid][:-1] < out_lo[0][valid][1:])  # sorted and disjoint


def test_all_kinds_problem_has_every_kind():
    assert {s.kind for s in setup("all_kinds")[0].specs} == set(KINDS)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), delta=st.floats(0.5, 20.0))
def test_spread_bound_with_a_general_lft_matches_a_scan(seed, delta):
    """spread_bound for f_i = (alpha_i L_i + beta_i)/(1 + L_i) with beta != 0, against a dense scan."""
    rng = np.random.default_rng(seed)
    n = 6
    alpha, beta = (rng.normal(size=n) + 1j * rng.normal(size=n) for _ in range(2))
    u = np.exp(1j * rng.uniform(-np.pi, np.pi, (3, n))) * 10 ** rng.uniform(-0.5, 0.5, (3, n))
    lo, hi = spread.spread_bound(alpha, beta, u, delta, mag_range=(-40.0, 40.0))
    x = np.linspace(-39.0, 39.0, 7801)
    L = 10 ** (x[None, :, None] / 20) * u[:, None, :]
    db = 20 * np.log10(np.abs((alpha * L + beta) / (1 + L)))
    allowed = db.max(axis=-1) - db.min(axis=-1) <= delta
    with np.errstate(invalid="ignore"):
        inside = np.any((lo[:, None, :] < x[None, :, None]) & (x[None, :, None] < hi[:, None, :]), axis=-1)
    mismatch = inside == allowed
    for row in range(u.shape[0]):
        i = np.nonzero(np.diff(allowed[row]))[0]
        changes = 0.5 * (x[i] + x[i + 1])
        # the documented resolution: a verdict is right except within the fine step of a true
        # change, or inside a true island (allowed or forbidden) thinner than the coarse step
        edges = np.concatenate([[x[0]], changes, [x[-1]]])
        width = np.diff(edges)[np.searchsorted(changes, x)]
        bad = mismatch[row] & (width >= spread.MAG_STEP)
        dist = np.min(np.abs(x[bad][:, None] - changes[None, :]), axis=1, initial=np.inf)
        assert np.all(dist <= spread.FINE_STEP), (row, x[bad][dist > spread.FINE_STEP][:5], changes)


def test_templates_follow_the_exact_phase_of_the_toolbox_plant():
    """P = k a/(s(s+a)): phase -90 - atan(w/a) deg, magnitude k a/(w sqrt(w^2+a^2)), no wrapping."""
    _, family, *_ = setup("qft_toolbox_ex2")
    w = np.array([0.01, 0.1, 1, 10, 100, 1e4])
    tpl = qft.templates(family, w)
    k, a = family.values["k"][:, None], family.values["a"][:, None]
    np.testing.assert_allclose(tpl.phase, -90 - np.degrees(np.arctan(w / a)), atol=1e-9)
    np.testing.assert_allclose(tpl.mag_db, 20 * np.log10(k * a / (w * np.sqrt(w**2 + a**2))), atol=1e-9)
    assert tpl.nominal == family.nominal and family.values["k"][tpl.nominal] == 1.0


def test_pump_templates_are_coherent_clouds():
    problem, family, *_ = setup("pump_actuator")
    w = np.asarray(problem.grid.design)
    tpl = qft.templates(family, w)
    assert tpl.phase.shape == (family.size, w.size)
    assert np.all(tpl.phase <= 0) and np.all(tpl.phase > -360)
    # unwrapped: a plant's phase moves by less than a half turn between neighbouring design frequencies
    assert np.all(np.abs(np.diff(tpl.phase, axis=1)) < 180)
    assert set(tpl.model_names) == {"P1", "P2", "P3", "P4"} and set(np.unique(tpl.model)) == {0, 1, 2, 3}


def test_toolbox_example_2_stability_bounds_are_islands_around_the_critical_point():
    """|L/(1+L)| <= 1.2 over k, a in [1, 10]: closed bounds at every frequency, containing (-180 deg, 0 dB).

    Independent numbers at -180 deg: the nominal plant (k = a = 1) is the lowest point of every
    template, so the island's top is where it meets the M = 1.2 circle on the negative real axis,
    |L| = 1.2/0.2 (15.563 dB). At 1000 rad/s the template is a vertical segment (phase spread 0.5 deg)
    of height 20log(max |P/P0|), so the island's bottom is 20log(1.2/2.2) - that height.
    """
    problem = pb.load(ROOT / "problems" / "qft_toolbox_ex2.toml")
    family = fam.build(problem)
    w = np.array([0.1, 0.5, 1, 2, 10, 15, 100, 1000])
    bounds = qft.compute_bounds(problem, family, w, phase_step=1.0)
    heights = []
    for b, wj in zip(bounds.by_spec["margins (W1 = 1.2)"], w):
        assert b.closed
        i = int(np.nonzero(b.phase == -180)[0][0])
        assert not b.allows(-180.0, 0.0)
        assert b.allows(-180.0, 30.0) and b.allows(-180.0, -60.0) and b.allows(-10.0, 0.0)
        valid = ~np.isnan(b.lower[i])
        assert valid.sum() == 1
        assert b.upper[i][valid][0] == pytest.approx(20 * np.log10(1.2 / 0.2), abs=1e-6)
        heights.append(b.upper[i][valid][0] - b.lower[i][valid][0])
    P = family.response([1000.0])[:, 0]
    height = 20 * np.log10(np.max(np.abs(P / P[family.nominal])))
    assert bounds.by_spec["margins (W1 = 1.2)"][-1].lower[int(np.nonzero(bounds.phase == -180)[0][0])][0] == \
        pytest.approx(20 * np.log10(1.2 / 2.2) - height, abs=0.05)
    assert np.all(np.diff(heights) > 0)  # the island grows with the template: from 20 dB (k) to 40 dB (k a)


def test_phase_grid():
    np.testing.assert_allclose(qft.phase_grid(5.0)[[0, 1, -1]], [-360, -355, 0])
    with pytest.raises(ValueError):
        qft.phase_grid(7.0)
