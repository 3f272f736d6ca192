"""The building blocks of the interval proof contain what they claim to: outward rounding, discs, Taylor jets, the
Taylor form at t = 0, the normalized and the mean-value-tightened plant, and the monotonicity test.

Expected values come from exact rational arithmetic (:class:`fractions.Fraction`), from the NumPy backend
(:func:`qftopt.problem.expr.freqresp`), or from derivatives typed here; never from the code under test.
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qftopt.lti import design as dz
from qftopt.problem import expr as ex
from qftopt.problem import loader as pb
from qftopt.verify import bnb, forms, jet
from qftopt.verify import disc as dc
from qftopt.verify import enclosures as en
from qftopt.verify import interval as iv

ROOT = Path(__file__).resolve().parents[1]
finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
scales = st.integers(-200, 200)


@settings(max_examples=300, deadline=None)
@given(a=finite, b=finite, ea=scales, eb=scales, op=st.sampled_from(["+", "-", "*", "/"]))
def test_outward_rounding_contains_the_exact_result(a, b, ea, eb, op):
    a, b = a * 10.0**ea, b * 10.0**eb
    if op == "/" and b == 0:
        return
    exact = {"+": lambda x, y: x + y, "-": lambda x, y: x - y, "*": lambda x, y: x * y, "/": lambda x, y: x / y}[op]
    with np.errstate(all="ignore"):
        x = exact(np.float64(a), np.float64(b))
    if not np.isfinite(x):
        return
    z = exact(Fraction(a), Fraction(b))
    assert Fraction(float(iv._dn(x))) <= z <= Fraction(float(iv._up(x)))


def _disc_and_points(draw_c, draw_r, rng, n=40):
    """A disc and points inside it (exact rationals), on its boundary among them."""
    c = complex(*draw_c)
    r = abs(draw_r)
    angle = rng.random(n) * 2 * np.pi
    radius = r * np.sqrt(rng.random(n))
    radius[:8] = r  # on the circle
    pts = [(Fraction(c.real) + Fraction(float(q * np.cos(a))), Fraction(c.imag) + Fraction(float(q * np.sin(a))))
           for q, a in zip(radius, angle)]
    inside = [(x, y) for x, y in pts if (x - Fraction(c.real)) ** 2 + (y - Fraction(c.imag)) ** 2 <= Fraction(r) ** 2]
    return dc.Disc(np.array([c]), np.array([r])), inside


def _in(d: dc.Disc, z) -> bool:
    x, y = z
    return (x - Fraction(d.c[0].real)) ** 2 + (y - Fraction(d.c[0].imag)) ** 2 <= Fraction(float(d.r[0])) ** 2


def _mul(p, q):
    return p[0] * q[0] - p[1] * q[1], p[0] * q[1] + p[1] * q[0]


def _inv(p):
    m = p[0] ** 2 + p[1] ** 2
    return p[0] / m, -p[1] / m


coords = st.tuples(st.floats(-50, 50), st.floats(-50, 50))


@settings(max_examples=60, deadline=None)
@given(c1=coords, c2=coords, r1=st.floats(0, 20), r2=st.floats(0, 20), seed=st.integers(0, 2**31))
def test_disc_arithmetic_contains_every_exact_result(c1, c2, r1, r2, seed):
    rng = np.random.default_rng(seed)
    d1, p1 = _disc_and_points(c1, r1, rng)
    d2, p2 = _disc_and_points(c2, r2, rng)
    pairs = list(zip(p1, p2))
    for z, w in pairs:
        assert _in(d1 + d2, (z[0] + w[0], z[1] + w[1]))
        assert _in(d1 - d2, (z[0] - w[0], z[1] - w[1]))
        assert _in(d1 * d2, _mul(z, w))
    recip = d2.recip()
    if np.isfinite(recip.r[0]):  # a disc away from 0: its exact image under 1/z
        for w in p2:
            assert _in(recip, _inv(w))
    lo, hi = (d1 * d2).modulus()
    for z, w in pairs:
        m2 = sum(x * x for x in _mul(z, w))
        assert Fraction(float(lo[0])) ** 2 <= m2 <= Fraction(float(hi[0])) ** 2


def test_a_disc_around_zero_has_no_reciprocal():
    d = dc.Disc(np.array([0.5 + 0.5j]), np.array([1.0]))
    assert np.isinf(d.recip().r[0])


def test_the_jet_derivatives_of_a_rational_function():
    """f(t) = |1 + 2jt - 3t^2|^2 / (1 + t^2) = ((1 - 3t^2)^2 + 4t^2) / (1 + t^2); f' and f'' typed by hand."""
    t = np.array([0.0, 0.3, 1.7])
    x = jet.Jet(iv.CI((t, t)), iv.CI((1.0, 1.0)))
    s = x * 1j
    f = (1.0 + 2.0 * s + 3.0 * s * s).abs2() / (1.0 + x * x)
    num, den = (1 - 3 * t**2) ** 2 + 4 * t**2, 1 + t**2
    dnum, dden = -12 * t * (1 - 3 * t**2) + 8 * t, 2 * t
    ddnum, ddden = -12 + 108 * t**2 + 8, 2.0
    d1 = (dnum * den - num * dden) / den**2
    d2 = ((ddnum * den - num * ddden) * den - 2 * dden * (dnum * den - num * dden)) / den**3
    for part, want in ((f.v, num / den), (f.d1, d1), (f.d2, d2)):
        assert np.all(part.re[0] <= want + 1e-12) and np.all(want - 1e-12 <= part.re[1])
        assert np.all(part.re[1] - part.re[0] <= 1e-12 * (1 + np.abs(want)))


def _rational(p, t):
    """f = (1 + p^2 t^2) / (1 + p t^2) = |1 + j p t|^2 / (1 + p t^2), with f_t and f_tt typed by hand."""
    num, den = 1 + p**2 * t**2, 1 + p * t**2
    dnum, dden, ddnum, ddden = 2 * p**2 * t, 2 * p * t, 2 * p**2, 2 * p
    d1 = (dnum * den - num * dden) / den**2
    d2 = ((ddnum * den - num * ddden) * den - 2 * dden * (dnum * den - num * dden)) / den**3
    return num / den, d1, d2


@settings(max_examples=60, deadline=None)
@given(p0=st.floats(0.2, 3.0), pw=st.floats(1e-6, 2.0), t0=st.floats(0.0, 2.0), tw=st.floats(0.0, 1.0),
       seed=st.integers(0, 2**31))
def test_the_mean_value_jet_contains_every_sampled_derivative(p0, pw, t0, tw, seed):
    """jet.tighten: each Taylor coefficient in the mean-value form about the parameter's centre, against f, f_t, f_tt
    typed by hand at 2000 points of the box (its corners among them)."""
    lo, hi = np.array([[p0], [t0]]), np.array([[p0 + pw], [t0 + tw]])

    def f(xs):
        p, t = xs
        return (1.0 + p * (t * 1j)).abs2() / (1.0 + p * t * t)

    c = 0.5 * (lo + hi)
    r = np.maximum(iv._up(hi[:1] - c[:1]), iv._up(c[:1] - lo[:1]))
    mid_lo, mid_hi = np.array([c[0], lo[1]]), np.array([c[0], hi[1]])
    tight = jet.tighten(f(jet.dual_variables(lo, hi)), f(jet.variables(mid_lo, mid_hi)), r)
    rng = np.random.default_rng(seed)
    x = lo + rng.random((2, 2000)) * (hi - lo)
    x[:, :4] = [[lo[0, 0], lo[0, 0], hi[0, 0], hi[0, 0]], [lo[1, 0], hi[1, 0], lo[1, 0], hi[1, 0]]]
    for part, want in zip((tight.v, tight.d1, tight.d2), _rational(*x)):
        slack = 1e-12 * (1 + np.abs(want))
        assert np.all(part.re[0][0] <= want + slack) and np.all(want - slack <= part.re[1][0])


def test_the_mean_value_jet_shrinks_with_the_square_of_the_width():
    """f_tt over p in [1 - h, 1 + h], t = 0.5: the natural jet's excess width over the true range shrinks like h, the
    mean-value jet's like h^2 (the true range from a dense scan of the typed f_tt)."""
    excess = {"natural": [], "tight": []}
    for h in (1e-2, 1e-3):
        lo, hi = np.array([[1 - h], [0.5]]), np.array([[1 + h], [0.5]])
        f = lambda xs: (1.0 + xs[0] * (xs[1] * 1j)).abs2() / (1.0 + xs[0] * xs[1] * xs[1])
        r = np.array([[iv._up(h)]])
        tight = jet.tighten(f(jet.dual_variables(lo, hi)), f(jet.variables(np.array([[1.0], [0.5]]),
                                                                            np.array([[1.0], [0.5]]))), r)
        true = _rational(np.linspace(1 - h, 1 + h, 20001), 0.5)[2]
        for name, jt in (("natural", f(jet.variables(lo, hi))), ("tight", tight)):
            excess[name].append((jt.d2.re[1][0] - jt.d2.re[0][0]) - (true.max() - true.min()))
    assert excess["natural"][1] > 0.05 * excess["natural"][0]  # linear: a tenth of the width, about a tenth
    assert excess["tight"][1] < 0.02 * excess["tight"][0]  # quadratic: about a hundredth


PROBLEMS = {n: pb.load(ROOT / "problems" / f"{n}.toml") for n in ("pump_actuator", "qft_toolbox_ex2")}


def _numpy_excess_ratio(prob, design, spec, model, names, x, w, upper):
    """|f/T_U|^2 or |T_L/f|^2 of the tracking spec by the NumPy backend, typed here."""
    env = {**{k: np.asarray(v) for k, v in prob.constants.items()}, **{p.name: p.nominal for p in prob.parameters},
           **{p.name: x[j] for j, p in enumerate(names)}}
    P = ex.freqresp(prob.plants[model].tf, w, env)
    G, F = design.controller.freqresp(w), design.prefilter.freqresp(w)
    H = ex.freqresp(prob.sensor, w, dict(prob.constants))
    T = F * G * P / (1 + G * P * H)
    tu, tl = (ex.freqresp(e, w, dict(prob.constants)) for e in (spec.upper, spec.lower))
    return np.abs(T / tu) ** 2 if upper else np.abs(tl / T) ** 2


@settings(max_examples=25, deadline=None)
@given(model=st.integers(0, 3), upper=st.booleans(), seed=st.integers(0, 2**31), top=st.floats(-4.0, 0.5),
       width=st.floats(1e-3, 1.0))
def test_the_taylor_form_at_zero_is_above_every_numpy_sample(model, upper, seed, top, width):
    """The pump's tracking spec (unbounded band, integral action): f(t) <= f(0) + f'(0) t + f''([0, t1]) t^2 / 2."""
    prob = PROBLEMS["pump_actuator"]
    design = dz.load(ROOT / "docs" / "designs" / "pump_actuator.json")
    spec = prob.specs[0]
    task = en.build(prob, design, en.Key(0, model, "low", 0 if upper else 1))
    assert task.taylor is not None  # T, T_U and T_L all tend to 1: a vanishing margin
    names = en.free(prob, model)
    rng = np.random.default_rng(seed)
    u0 = rng.random(len(names)) * (1 - width)
    to = lambda p, u: p.min * (p.max / p.min) ** u if p.spacing == "log" else p.min + u * (p.max - p.min)
    lo = np.array([to(p, u0[j]) for j, p in enumerate(names)] + [10.0 ** (top - 1)])[:, None]
    hi = np.array([to(p, u0[j] + width) for j, p in enumerate(names)] + [10.0**top])[:, None]
    bound = bnb._taylor(task, lo, hi)[0]
    x = lo + rng.random((lo.shape[0], 400)) * (hi - lo)
    sample = _numpy_excess_ratio(prob, design, spec, model, names, x[:-1], x[-1], upper)
    assert bound >= np.max(sample) * (1 - 1e-12)


@pytest.mark.parametrize("variant", ["low", "high"])
@pytest.mark.parametrize("name, model", [("pump_actuator", 2), ("pump_actuator", 0), ("qft_toolbox_ex2", 0)])
def test_the_normalized_and_tightened_plant_contains_every_numpy_sample(variant, name, model):
    """Sums that factor out their lowest- (or highest-) order term, and the mean-value form of each sum factor."""
    prob = PROBLEMS[name]
    names = en.free(prob, model)
    enclose = en.enclosure(prob, dz.Design(dz.TF.one(), dz.TF.one()), model, "low", 0.0,
                           lambda loop, ev: loop.P.value(), variants=(variant,))
    rng = np.random.default_rng(7)
    for w0 in (1e-3, 1.0, 500.0):
        u0 = rng.random(len(names)) * 0.7
        to = lambda p, u: p.min * (p.max / p.min) ** u if p.spacing == "log" else p.min + u * (p.max - p.min)
        lo = np.array([to(p, u0[j]) for j, p in enumerate(names)] + [w0])[:, None]
        hi = np.array([to(p, u0[j] + 0.3) for j, p in enumerate(names)] + [1.1 * w0])[:, None]
        P = enclose(lo, hi, True)[0].v
        x = lo + rng.random((lo.shape[0], 500)) * (hi - lo)
        env = {**{k: np.asarray(v) for k, v in prob.constants.items()},
               **{p.name: x[j] for j, p in enumerate(names)}}
        z = ex.freqresp(prob.plants[model].tf, x[-1], env)
        tol = 1e-9 * np.abs(z)
        im = P.im or (0.0, 0.0)
        assert np.all((P.re[0] - tol <= z.real) & (z.real <= P.re[1] + tol))
        assert np.all((im[0] - tol <= z.imag) & (z.imag <= im[1] + tol))


def test_normalizing_removes_the_dependency_of_a_parameter_that_cancels_at_dc():
    """The pump's P3 at w -> 0 is Vd Km / Aa (K_b, tau_m and C cancel): normalized, the enclosure over the whole box
    is that range; as written, K_b's and tau_m's several occurrences widen it a hundredfold."""
    prob = PROBLEMS["pump_actuator"]
    names = en.free(prob, 2)
    lo = np.array([p.min for p in names] + [1e-4])[:, None]
    hi = np.array([p.max for p in names] + [1e-4])[:, None]
    km = next(p for p in prob.parameters if p.name == "Km")
    exact = np.array([km.min, km.max]) * prob.constants["Vd"] / prob.constants["Aa"]
    widths = {}
    for variant in (None, "low"):
        enclose = en.enclosure(prob, dz.Design(dz.TF.one(), dz.TF.one()), 2, "low", 0.0,
                               lambda loop, ev: loop.P.value(), variants=(variant,))
        P = enclose(lo, hi, False).v
        assert P.re[0][0] <= exact[0] * (1 + 1e-6) and exact[1] * (1 - 1e-6) <= P.re[1][0]
        widths[variant] = P.re[1][0] - P.re[0][0]
    assert widths["low"] < 1.01 * (exact[1] - exact[0]) < 0.01 * widths[None]


def test_a_monotone_function_reduces_to_the_face_of_its_maximum():
    """f = x0^2 - x1 over [1, 2] x [0, 1]: df/dx0 in [2, 4] > 0, df/dx1 = -1 < 0, so max f is at (2, 0)."""
    lo, hi = np.array([[1.0], [0.0]]), np.array([[2.0], [1.0]])
    x0, x1 = iv.variables(lo, hi, True)
    f = (x0 * x0 - x1).v, (x0 * x0 - x1).g
    r_lo, r_hi, moved = forms.reduce_to_faces([iv.Dual(*f)], np.array([True]), lo, hi)
    assert moved[0]
    np.testing.assert_array_equal(r_lo[:, 0], [2.0, 0.0])
    np.testing.assert_array_equal(r_hi[:, 0], [2.0, 0.0])
