"""The interval backend's outward rounding contains the exact result over the whole double range.

The bounds are rounded by numpy.nextafter on small arrays and by arithmetic (x +/- (|x| eps + 2^-1074)) on large ones
(``interval.NEXTAFTER_BELOW``): these tests check both, each operand an array of 1 or of NEXTAFTER_BELOW copies, against
exact rational arithmetic (:class:`fractions.Fraction`) at exact rational points of random intervals
(endpoints among them), with the operands drawn over subnormals, zeros of both signs, normals and values near the
overflow threshold, where a rounding by arithmetic can go wrong.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from qftopt.verify import forms
from qftopt.verify import interval as iv

MAX = float(np.finfo(float).max)
TINY = 5e-324
edges = st.sampled_from([0.0, -0.0, TINY, -TINY, 2.2250738585072014e-308, -2.2250738585072014e-308, MAX, -MAX,
                         MAX / 2, 1e154, -1e154, 1.0, -1.0])
doubles = st.one_of(st.floats(allow_nan=False, allow_infinity=False), st.floats(-1e-300, 1e-300), edges,
                    st.floats(-1e3, 1e3))
shares = st.fractions(0, 1, max_denominator=10**6)
sizes = st.sampled_from([1, iv.NEXTAFTER_BELOW])  # the two roundings: numpy.nextafter and arithmetic


def _interval(a: float, b: float, n: int = 1) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = min(a, b), max(a, b)
    return np.full(n, lo), np.full(n, hi)


def _point(iv_: tuple, share: Fraction) -> Fraction:
    """An exact rational point of the interval: lo + share (hi - lo)."""
    lo, hi = Fraction(float(iv_[0][0])), Fraction(float(iv_[1][0]))
    return lo + share * (hi - lo)


def _contains(bounds: tuple, z: Fraction) -> bool:
    lo, hi = float(np.asarray(bounds[0]).ravel()[0]), float(np.asarray(bounds[1]).ravel()[0])
    if np.isnan(lo) or np.isnan(hi) or lo == np.inf or hi == -np.inf:
        return False
    return (lo == -np.inf or Fraction(lo) <= z) and (hi == np.inf or z <= Fraction(hi))


@settings(max_examples=200, deadline=None)
@given(a=doubles, b=doubles, c=doubles, d=doubles, s=shares, t=shares, n=sizes)
def test_real_operations_contain_the_exact_result(a, b, c, d, s, t, n):
    x, y = _interval(a, b, n), _interval(c, d, n)
    p, q = _point(x, s), _point(y, t)
    with np.errstate(all="ignore"):
        assert _contains(iv.radd(x, y), p + q)
        assert _contains(iv.rsub(x, y), p - q)
        assert _contains(iv.rmul(x, y), p * q)
        assert _contains(iv.rsqr(x), p * p)
        r = iv.rrecip(y)
    if q != 0:
        assert _contains(r, 1 / q)
    else:
        assert r[0][0] == -np.inf and r[1][0] == np.inf


@settings(max_examples=200, deadline=None)
@given(a=doubles, k=doubles, n=sizes)
def test_a_point_factor_contains_the_exact_product(a, k, n):
    x = _interval(a, a, n)
    with np.errstate(all="ignore"):
        assert _contains(iv.rmul(x, (k, k)), Fraction(a) * Fraction(k))


@settings(max_examples=200, deadline=None)
@given(a=doubles)
def test_an_overflow_is_not_rounded_past_the_exact_value(a):
    """A sum that overflows to -inf (or +inf) has an exact value that is finite: the bound on its other side is too."""
    with np.errstate(all="ignore"):
        x = np.float64(-MAX) + np.float64(-abs(a))
        y = np.float64(MAX) + np.float64(abs(a))
    z = -Fraction(MAX) - abs(Fraction(a))
    for n in (1, iv.NEXTAFTER_BELOW):
        up, dn = (lambda v, n=n: iv._up(np.full(n, v))[0]), (lambda v, n=n: iv._dn(np.full(n, v))[0])
        assert Fraction(float(up(x))) >= z
        assert Fraction(float(dn(y))) <= -z
        assert up(np.inf) == np.inf and dn(-np.inf) == -np.inf
        assert np.isnan(up(np.nan))


small = st.one_of(st.floats(-1e6, 1e6), st.floats(-1e-150, 1e-150), edges.filter(lambda v: abs(v) <= 1))


@settings(max_examples=200, deadline=None)
@given(xr=st.tuples(small, small), xi=st.tuples(small, small), yr=st.tuples(small, small),
       yi=st.tuples(small, small), s=st.tuples(shares, shares, shares, shares), n=sizes)
def test_complex_operations_contain_the_exact_result(xr, xi, yr, yi, s, n):
    X = iv.CI(_interval(*xr, n), _interval(*xi, n))
    Y = iv.CI(_interval(*yr, n), _interval(*yi, n))
    p = (_point(X.re, s[0]), _point(X.im, s[1]))
    q = (_point(Y.re, s[2]), _point(Y.im, s[3]))
    with np.errstate(all="ignore"):
        prod, quot, mag = X * Y, X / Y, X.abs2()
    assert _contains(prod.re, p[0] * q[0] - p[1] * q[1])
    assert _contains(prod.im, p[0] * q[1] + p[1] * q[0])
    assert _contains(mag.re, p[0] ** 2 + p[1] ** 2)
    m = q[0] ** 2 + q[1] ** 2
    if m != 0:
        assert _contains(quot.re, (p[0] * q[0] + p[1] * q[1]) / m)
        assert _contains(quot.im, (p[1] * q[0] - p[0] * q[1]) / m)


@settings(max_examples=200, deadline=None)
@given(x=st.tuples(st.floats(-10, 10), st.floats(-10, 10)), y=st.tuples(st.floats(-10, 10), st.floats(-10, 10)),
       s=shares, t=shares)
def test_the_mean_value_form_is_above_the_exact_function(x, y, s, t):
    """f(x, y) = (x^2 - 3 x y + 1) / (y + 20): its mean-value upper bound over the box holds at its exact points."""
    lo = np.array([[min(x)], [min(y)]])
    hi = np.array([[max(x)], [max(y)]])

    def f(v):
        return (v[0] * v[0] - 3.0 * v[0] * v[1] + 1.0) / (v[1] + 20.0)

    c = 0.5 * (lo + hi)
    r = np.maximum(iv._up(hi - c), iv._up(c - lo))
    with np.errstate(all="ignore"):
        box, mid = f(iv.variables(lo, hi, True)), f(iv.variables(c, c, True))
        upper = forms.mean_value_upper(box, mid, r)[0]
    p, q = _point((lo[0], hi[0]), s), _point((lo[1], hi[1]), t)
    assert np.isfinite(upper)
    assert (p * p - 3 * p * q + 1) / (q + 20) <= Fraction(float(upper))
