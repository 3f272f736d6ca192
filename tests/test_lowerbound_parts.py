"""The lower bound's parts: shape enclosures, the relaxation at a point, the plant's cell enclosures, zero exclusion.

Expected values come from NumPy formulas typed here (the factors of the shape, the plants, Routh's
conditions), never from the modules under test.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from qftopt.problem import loader as pb
from qftopt.problem.model import Structure
from qftopt.qft import family as fam
from qftopt.synth import relaxation as rx
from qftopt.synth import shapebox as sb
from qftopt.synth.instability import UNSTABLE, Instability, PlantCells
from qftopt.synth.structure import Layout

ROOT = Path(__file__).resolve().parents[1]
ST = Structure(integrators=1, real_zeros=2, real_poles=1, complex_zeros=1, complex_poles=1, box=(0.1, 1000.0),
               damping=(0.2, 1.0))


def typed_shape(x: np.ndarray, w: np.ndarray, w_ref: float) -> tuple[np.ndarray, np.ndarray]:
    """Phase (sum of factor angles) and log|G1| of ST's shape at x = (log z1, log z2, log p, log wz, zz, log wp, zp)."""
    s = 1j * w
    z1, z2, p = np.exp(x[0]), np.exp(x[1]), np.exp(x[2])
    wz, zz, wp, zp = np.exp(x[3]), x[4], np.exp(x[5]), x[6]
    zeros = [s + z1, s + z2, s * s + 2 * zz * wz * s + wz * wz]
    poles = [s + p, s * s + 2 * zp * wp * s + wp * wp]
    phase = -np.pi / 2 + sum(np.angle(f) for f in zeros) - sum(np.angle(f) for f in poles)

    def logmag(s):
        num = np.abs((s + z1) * (s + z2) * (s * s + 2 * zz * wz * s + wz * wz))
        return np.log(num) - np.log(np.abs(s * (s + p) * (s * s + 2 * zp * wp * s + wp * wp)))

    lm = logmag(s) - (0.0 if np.isinf(w_ref) else logmag(1j * w_ref))
    return phase, lm


@pytest.mark.parametrize("w_ref", [np.inf, 7.0])
def test_shape_enclosure_holds_every_sampled_shape_and_frequency(w_ref):
    rng = np.random.default_rng(1)
    root_lo, root_hi = sb.root_box(ST)
    for _ in range(60):
        a, b = np.sort(rng.uniform(root_lo, root_hi, (2, root_lo.size)), axis=0)
        lo_w = 10 ** rng.uniform(-2, 3)
        cells = [(lo_w, lo_w * 10 ** rng.uniform(0, 1)), (0.0, lo_w), (lo_w, np.inf)]
        wa, wb = np.array([c[0] for c in cells]), np.array([c[1] for c in cells])
        ph_lo, ph_hi, lm_lo, lm_hi = sb.enclose(ST, a[None], b[None], wa, wb, w_ref)
        assert np.isfinite(lm_hi[0, 2])  # towards infinity the magnitude falls as w^-r: bounded above
        for _ in range(40):
            x = rng.uniform(a, b)
            for j, (c0, c1) in enumerate(cells):
                top = c1 if np.isfinite(c1) else c0 * 1e4
                w = np.array([max(c0, 1e-6 * c1 if np.isfinite(c1) else c0), top, 10 ** rng.uniform(
                    np.log10(max(c0, 1e-3 * top)), np.log10(top))])
                ph, lm = typed_shape(x, w, w_ref)
                assert np.all(ph >= ph_lo[0, j]) and np.all(ph <= ph_hi[0, j])
                assert np.all(lm >= lm_lo[0, j]) and np.all(lm <= lm_hi[0, j])


def test_shape_enclosure_of_a_point_is_the_value():
    rng = np.random.default_rng(2)
    lo, hi = sb.root_box(ST)
    x = rng.uniform(lo, hi)
    w = np.geomspace(0.01, 1e4, 7)
    ph_lo, ph_hi, lm_lo, lm_hi = sb.enclose(ST, x[None], x[None], w)
    ph, lm = typed_shape(x, w, np.inf)
    np.testing.assert_allclose(ph_lo[0], ph, atol=1e-8)
    np.testing.assert_allclose(ph_hi[0], ph, atol=1e-8)
    np.testing.assert_allclose(lm_lo[0], lm, atol=1e-8)
    np.testing.assert_allclose(lm_hi[0], lm, atol=1e-8)


def test_controller_vector_has_the_objective_gain():
    layout = Layout.of(ST, Structure())
    x = np.array([1.0, 2.0, 0.5, 3.0, 0.4, 4.0, 0.7])
    tf = layout.controller.to_tf(sb.controller_vector(layout.controller, x, np.log(5.0)))
    assert tf.gain == pytest.approx(5.0)  # k_hf of a monic zero-pole-gain form
    g = layout.controller.evaluate(sb.controller_vector(layout.controller, x, np.log(5.0), 7.0), 1j * np.array([7.0]))
    assert abs(g[0]) == pytest.approx(5.0)


SMALL = """
name = "small"
[parameters]
k = { min = 1.0, max = 4.0 }
a = { min = 1.0, max = 3.0 }
[[plants]]
name = "P"
tf = "k / (s*(s + a))"
[grid]
design = [0.1, 0.5, 1, 2, 5, 10]
check = { min = 0.01, max = 100, points = 400 }
parameter_points = 3
[[specs]]
kind = "stability"
bound = 1.3
[[specs]]
kind = "sensitivity"
bound = 2.0
[[specs]]
kind = "tracking"
upper = "1.2/(s/3 + 1)"
lower = "0.8/(s/0.7 + 1)**2"
max_frequency = 5
[controller]
real_zeros = 1
real_poles = 1
box = [0.1, 1000]
[prefilter]
real_poles = 2
[objective]
minimize = "hf_gain"
"""


def small_problem(tmp_path) -> pb.Problem:
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    return pb.load(path)


def typed_feasible(problem, c, z, p, w):
    """Every spec of SMALL at the frequencies w for every grid plant, for G = c (s + z)/(s + p), and the tracking
    band of each plant for some prefilter of the structure."""
    ks, as_ = np.meshgrid(np.linspace(1, 4, 3), np.linspace(1, 3, 3))
    ks, as_ = np.append(2.5, ks.ravel()), np.append(2.0, as_.ravel())  # the nominal first, as the family
    s = 1j * w[None, None, :]
    P = ks[None, :, None] / (s * (s + as_[None, :, None]))
    L = c[:, None, None] * (s + z) / (s + p) * P
    T, S = np.abs(L / (1 + L)), np.abs(1 / (1 + L))
    ok = np.all(T <= 1.3 * (1 + 1e-9), axis=(1, 2)) & np.all(S <= 2.0 * (1 + 1e-9), axis=(1, 2))
    band = w <= 5
    up, low = np.abs(1.2 / (1j * w / 3 + 1)), np.abs(0.8 / (1j * w / 0.7 + 1) ** 2)
    spread = T.max(axis=1) / T.min(axis=1)
    # F = p1 p2/((s + p1)(s + p2)), poles in the default box [0.01, 1e4]: 1/(1 + (w/0.01)^2) <= |F| <= 1/(1 + (w/1e4)^2),
    # and T_L <= |F T_i| <= T_U for every plant
    f_lo, f_hi = 1 / (1 + (w / 0.01) ** 2), 1 / (1 + (w / 1e4) ** 2)
    own = np.all((T <= up / f_lo * (1 + 1e-8)) & (T >= low / f_hi * (1 - 1e-8)), axis=1)
    return ok & np.all((spread <= up / low * (1 + 1e-8)) & own | ~band, axis=1)


def test_relaxation_at_a_point_is_the_lowest_gain_a_brute_scan_finds(tmp_path):
    problem = small_problem(tmp_path)
    family = fam.build(problem, problem.grid.check_parameter_points)
    w = rx.check_points(problem, np.asarray(problem.grid.design))
    rows = rx.build_rows(problem, family, w)
    assert rows.used.size == family.size  # a template this small is used whole
    for z, p in [(0.5, 20.0), (2.0, 50.0), (0.2, 5.0)]:
        x = np.log([z, p])
        got = rx.lowest_gain(rows, problem.controller, x[None], x[None], np.array([-np.inf]), np.array([np.inf]),
                             np.inf)[0]
        c = np.exp(np.arange(-6.0, 12.0, 2e-4))
        ok = typed_feasible(problem, c, z, p, w)
        assert ok.any()
        first = np.log(c[np.argmax(ok)])
        assert first - 2e-4 - 1e-9 <= got <= first + 1e-9


def test_box_bound_is_below_every_point_of_the_box(tmp_path):
    problem = small_problem(tmp_path)
    family = fam.build(problem, problem.grid.check_parameter_points)
    rows = rx.build_rows(problem, family, rx.check_points(problem, np.asarray(problem.grid.design)))
    rng = np.random.default_rng(3)
    st = problem.controller
    for _ in range(20):
        lo, hi = np.sort(rng.uniform(np.log(0.1), np.log(1000), (2, 2)), axis=0)
        c_lo, c_hi = np.array([rng.uniform(-5, 2)]), np.array([np.inf])
        box = rx.lowest_gain(rows, st, lo[None], hi[None], c_lo, c_hi, np.inf)[0]
        pts = rng.uniform(lo, hi, (30, 2))
        at = rx.lowest_gain(rows, st, pts, pts, np.repeat(c_lo, 30), np.repeat(c_hi, 30), np.inf)
        assert np.all(box <= at + 1e-12)


def test_plant_cells_enclose_the_plant_between_cell_ends(tmp_path):
    problem = small_problem(tmp_path)
    cells = PlantCells(problem, 0, {"k": 3.0, "a": 1.5})
    a = np.array([0.0, 0.01, 0.3, 2.0, 50.0])
    b = np.array([0.01, 0.3, 2.0, 50.0, np.inf])
    ph_lo, ph_hi, lm_lo, lm_hi = cells.cells(a, b)
    for j in range(a.size):
        top = b[j] if np.isfinite(b[j]) else 1e6
        w = np.geomspace(max(a[j], 1e-5), top, 200)
        P = 3.0 / (1j * w * (1j * w + 1.5))
        ph = np.angle(P)
        k = np.ceil((ph_lo[j] - ph) / (2 * np.pi))  # the sampled phase, moved by whole turns into the interval
        assert np.all(ph + 2 * np.pi * k <= ph_hi[j])
        assert np.all(np.log(np.abs(P)) >= lm_lo[j]) and np.all(np.log(np.abs(P)) <= lm_hi[j])


def test_zero_exclusion_leaves_out_only_unstable_gains():
    """unstable_family: P = k(s + a)/(s^2 - 2.5); a static gain C has the closed loop s^2 + kC s + kCa - 2.5,
    stable iff kCa > 2.5 (Routh)."""
    problem = pb.load(ROOT / "problems" / "unstable_family.toml")
    family = fam.build(problem, problem.grid.check_parameter_points)
    block = Layout.of(problem.controller, problem.prefilter).controller
    rows = np.arange(family.size)[:: max(1, family.size // 6)]
    test = Instability(problem, family, rows, block, np.inf)
    assert test.active
    ka = family.values["k"][test.rows] * family.values["a"][test.rows]
    rng = np.random.default_rng(4)
    excluded_any = False
    for _ in range(40):
        c_lo, c_hi = np.sort(rng.uniform(-3, 6, 2))
        right = test.margins(np.zeros((1, 0)), np.array([0.5 * (c_lo + c_hi)])) > UNSTABLE
        got = test.excluded(np.zeros((1, 0)), np.zeros((1, 0)), np.array([c_lo]), np.array([c_hi]), right)[0]
        if got:  # every gain of the interval is unstable with one tested plant
            excluded_any = True
            C = np.exp(np.linspace(c_lo, c_hi, 50))
            assert np.all(np.any(ka[None, :] * C[:, None] < 2.5, axis=1))
    assert excluded_any
    # far inside the unstable region (C k a < 2.5 for the plant of smallest k a) the test succeeds
    c = np.log(2.5 / ka.min())
    right = test.margins(np.zeros((1, 0)), np.array([c - 1.5])) > UNSTABLE
    assert right.any()
    assert test.excluded(np.zeros((1, 0)), np.zeros((1, 0)), np.array([c - 2]), np.array([c - 1]), right)[0]


def test_prefilter_range_holds_every_prefilter_of_the_structure(tmp_path):
    """|F(jw)| of F = 2 (s/z + 1)/((s/p + 1)(s^2/wn^2 + 2 zeta s/wn + 1)) (dc gain 2), corners in [0.1, 100] and
    zeta in [0.3, 1], sampled, lies in the enclosure; a free prefilter gain has none."""
    text = SMALL.replace("[prefilter]\nreal_poles = 2", "[prefilter]\nreal_zeros = 1\nreal_poles = 1\ncomplex_poles = 1\n"
                                                        "box = [0.1, 100]\ndamping = [0.3, 1.0]\ndc_gain = 2.0")
    path = tmp_path / "small_f.toml"
    path.write_text(text)
    problem = pb.load(path)
    w = np.geomspace(0.01, 1e4, 61)
    lo, hi = rx.prefilter_range(problem, w)
    rng = np.random.default_rng(5)
    s = 1j * w
    for _ in range(300):
        z, p, wn = 10 ** rng.uniform(-1, 2, 3)
        zeta = rng.uniform(0.3, 1.0)
        F = np.abs(2 * (s / z + 1) / ((s / p + 1) * (s * s / wn**2 + 2 * zeta * s / wn + 1)))
        assert np.all(F >= lo * (1 - 1e-9)) and np.all(F <= hi * (1 + 1e-9))
    free = dataclasses.replace(problem, prefilter=dataclasses.replace(problem.prefilter, dc_gain=None))
    assert rx.prefilter_range(free, w) is None
