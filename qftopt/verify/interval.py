"""Interval backend of the expression trees: enclosures of a plant family's closed loop over a box.

Layers of operators, so that the *same* trees (:func:`qftopt.problem.expr.evaluate`) and the *same* closed-loop
formulas (:func:`qftopt.qft.specs.closed_loop`) run on them (the rational layer :class:`qftopt.verify.laurent.Lau`
and the Taylor jets of :mod:`qftopt.verify.jet` build on these two):

* :class:`CI` -- a complex rectangular interval: the real and the imaginary part are real intervals
  (``lo``, ``hi``) of NumPy arrays, one entry per box. Every real operation rounds outward
  (:func:`_up`, :func:`_dn`): IEEE 754 round-to-nearest makes each ``+ - * / sqrt`` exact to half an ulp, so
  an ulp outward contains the exact result. Division by an interval containing 0 gives the whole line
  (so a box around a pole of the closed loop is never proved: it must be split). An imaginary part
  that is exactly 0 is kept as ``None`` (real parameters cost a quarter of a complex product).
* :class:`Dual` -- forward-mode derivatives with interval values: the value over the box and the
  derivatives over the box with respect to the box's variables (the free parameters and the frequency
  coordinate t). They give the mean-value (centred) form f(X) in f(c) + f'(X) (X - c), whose
  overestimate shrinks with the square of the box width where the natural extension's shrinks only
  linearly (the dependency problem: the capacitance C of the pump's plants appears in the numerator
  and in the denominator).
Expected values for the tests come from the NumPy backend (:func:`qftopt.problem.expr.freqresp`), never from
this module.
"""

from __future__ import annotations

import numpy as np

INF = np.inf


class Unsupported(ValueError):
    """The expression needs an operation the interval backend does not enclose (a delay, a fractional power)."""


_EPS = np.finfo(float).eps  # 2^-52
_TINY = 5e-324  # the smallest subnormal, 2^-1074
_MAX = np.finfo(float).max


NEXTAFTER_BELOW = 512  # arrays smaller than this are rounded by numpy.nextafter (one call, not six)


def _up(x):
    """An upper bound of the exact result z of one IEEE operation (+ - * / sqrt) that rounded to x.

    Round to nearest: |z - x| <= half an ulp of x, so the next float above x, numpy.nextafter(x, inf), is >= z (of
    an overflow to -inf, whose exact z is finite, it is -MAX; inf and nan stay). It is one call, but one libm call per
    element: on an array of NEXTAFTER_BELOW elements or more, arithmetic is faster (x + (|x| eps + 2^-1074) rounds to
    at least the next float above x: |z - x| <= |x| 2^-53 for a normal x, and at most half the subnormal spacing
    2^-1074 below), an ulp wider at most. Its step is capped at 1e300 (above the largest ulp, 2^971) so that x = inf
    stays inf (not inf - inf), and an overflow to -inf is raised to -MAX, as nextafter would; nan stays nan.
    """
    if np.size(x) < NEXTAFTER_BELOW:
        return np.nextafter(x, INF)
    return np.maximum(x + (np.minimum(np.abs(x) * _EPS, 1e300) + _TINY), -_MAX)


def _dn(x):
    """A lower bound, as :func:`_up` (an overflow to +inf is lowered to MAX)."""
    if np.size(x) < NEXTAFTER_BELOW:
        return np.nextafter(x, -INF)
    return np.minimum(x - (np.minimum(np.abs(x) * _EPS, 1e300) + _TINY), _MAX)


def radd(a, b):
    return _dn(a[0] + b[0]), _up(a[1] + b[1])


def rsub(a, b):
    return _dn(a[0] - b[1]), _up(a[1] - b[0])


def rneg(a):
    return -a[1], -a[0]


def _point(a) -> bool:
    return isinstance(a[0], float) and isinstance(a[1], float) and a[0] == a[1]


def _nan_wide(lo, hi):
    """nan bounds (0 * inf) widen to the whole line; one reduction finds out whether there are any (the arrays' own
    methods: a third of the cost of np.min's dispatch on a batch)."""
    arrays = isinstance(lo, np.ndarray) and isinstance(hi, np.ndarray)
    if (np.isnan(lo.min()) or np.isnan(hi.max())) if arrays else (np.isnan(np.min(lo)) or np.isnan(np.max(hi))):
        return np.where(np.isnan(lo), -INF, lo), np.where(np.isnan(hi), INF, hi)
    return lo, hi


def _nonneg(x) -> bool:
    """Every entry of x is >= 0 (a nan: no)."""
    return bool((x.min() if isinstance(x, np.ndarray) else np.min(x)) >= 0)


def rmul(a, b):
    """[a] * [b]; 0 * inf (nan) widens to the whole line. A point factor (a number) takes two products, not four;
    a factor >= 0 over every box, three (a * b is then increasing in b: its bounds are at b's own), and two such
    factors, two (half of the pump's products have a factor >= 0: magnitudes, frequencies)."""
    if _point(a):
        a, b = b, a
    with np.errstate(invalid="ignore", over="ignore"):
        if _point(b):
            x = b[0]
            lo, hi = (a[0] * x, a[1] * x) if x >= 0 else (a[1] * x, a[0] * x)
        elif (b_pos := _nonneg(b[0])) or _nonneg(a[0]):
            if b_pos:
                a, b = b, a
            if b_pos and _nonneg(b[0]):
                lo, hi = a[0] * b[0], a[1] * b[1]
            else:
                lo, hi = np.minimum(a[0] * b[0], a[1] * b[0]), np.maximum(a[0] * b[1], a[1] * b[1])
        else:
            p1, p2, p3, p4 = a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]
            lo = np.minimum(np.minimum(p1, p2), np.minimum(p3, p4))
            hi = np.maximum(np.maximum(p1, p2), np.maximum(p3, p4))
    lo, hi = _nan_wide(lo, hi)
    return _dn(lo), _up(hi)


def rsqr(a):
    """[a]^2, which is >= 0 (tighter than [a] * [a] when [a] contains 0)."""
    lo, hi = a
    with np.errstate(over="ignore", invalid="ignore"):
        l2, h2 = lo * lo, hi * hi
    low = np.where(lo >= 0, l2, np.where(hi <= 0, h2, 0.0))
    return np.maximum(_dn(low), 0.0), _up(np.fmax(l2, h2))


def rrecip(a):
    lo, hi = a
    ok = (lo > 0) | (hi < 0)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return np.where(ok, _dn(1.0 / hi), -INF), np.where(ok, _up(1.0 / lo), INF)


class CI:
    """A complex rectangular interval; ``re`` and ``im`` are (lo, hi) pairs, ``im`` None when exactly 0."""

    __slots__ = ("im", "re")
    __array_ufunc__ = None

    def __init__(self, re, im=None):
        self.re, self.im = re, im

    @staticmethod
    def lift(x) -> CI:
        if isinstance(x, CI):
            return x
        x = complex(x)
        return CI((x.real, x.real), None if x.imag == 0 else (x.imag, x.imag))

    def __add__(self, o):
        o = CI.lift(o)
        im = o.im if self.im is None else self.im if o.im is None else radd(self.im, o.im)
        return CI(radd(self.re, o.re), im)

    __radd__ = __add__

    def __neg__(self):
        return CI(rneg(self.re), None if self.im is None else rneg(self.im))

    def __sub__(self, o):
        return self + (-CI.lift(o))

    def __rsub__(self, o):
        return CI.lift(o) - self

    def __mul__(self, o):
        o = CI.lift(o)
        a, b = self, o
        if a.im is None and b.im is None:
            return CI(rmul(a.re, b.re))
        if a.im is None:
            return CI(rmul(a.re, b.re), rmul(a.re, b.im))
        if b.im is None:
            return CI(rmul(a.re, b.re), rmul(a.im, b.re))
        return CI(rsub(rmul(a.re, b.re), rmul(a.im, b.im)), radd(rmul(a.re, b.im), rmul(a.im, b.re)))

    __rmul__ = __mul__

    def recip(self) -> CI:
        if self.im is None:
            return CI(rrecip(self.re))
        q = rrecip(radd(rsqr(self.re), rsqr(self.im)))  # 1/|z|^2; the whole line if the box holds 0
        return CI(rmul(self.re, q), rneg(rmul(self.im, q)))

    def __truediv__(self, o):
        return self * CI.lift(o).recip()

    def __rtruediv__(self, o):
        return CI.lift(o) * self.recip()

    def abs2(self) -> CI:
        """|z|^2 as a real interval."""
        return CI(rsqr(self.re) if self.im is None else radd(rsqr(self.re), rsqr(self.im)))

    def contains(self, z) -> np.ndarray:
        z = np.asarray(z, dtype=complex)
        im = (0.0, 0.0) if self.im is None else self.im
        return (self.re[0] <= z.real) & (z.real <= self.re[1]) & (im[0] <= z.imag) & (z.imag <= im[1])


def _gadd(a, b):
    return b if a is None else a if b is None else a + b


class Dual:
    """A value over the box (:class:`CI`, shape (B,)) and its derivatives over the box (CI, (n_vars, B)) or None (0)."""

    __slots__ = ("_abs2", "_logd", "g", "v")
    __array_ufunc__ = None

    def __init__(self, v: CI, g: CI | None = None):
        self.v, self.g = v, g
        self._abs2 = self._logd = None  # computed once: a factor is shared by the forms of one enclosure

    @staticmethod
    def lift(x) -> Dual:
        return x if isinstance(x, Dual) else Dual(CI.lift(x))

    def __add__(self, o):
        o = Dual.lift(o)
        return Dual(self.v + o.v, _gadd(self.g, o.g))

    __radd__ = __add__

    def __neg__(self):
        return Dual(-self.v, None if self.g is None else -self.g)

    def __sub__(self, o):
        return self + (-Dual.lift(o))

    def __rsub__(self, o):
        return Dual.lift(o) - self

    def __mul__(self, o):
        o = Dual.lift(o)
        g1 = None if self.g is None else self.g * o.v
        g2 = None if o.g is None else o.g * self.v
        return Dual(self.v * o.v, _gadd(g1, g2))

    __rmul__ = __mul__

    def __truediv__(self, o):
        o = Dual.lift(o)
        r = o.v.recip()
        q = self.v * r
        if self.g is None and o.g is None:
            return Dual(q)
        dq = self.g if o.g is None else (-(o.g * q) if self.g is None else self.g - o.g * q)
        return Dual(q, dq * r)

    def __rtruediv__(self, o):
        return Dual.lift(o) / self

    def recip(self) -> Dual:
        return Dual.lift(1.0) / self

    def abs2(self) -> Dual:
        """|f|^2, a real Dual: d|f|^2 = 2 Re(conj(f) df)."""
        if self._abs2 is None:
            if self.g is None:
                self._abs2 = Dual(self.v.abs2())
            else:
                t = rmul(self.v.re, self.g.re)
                if self.v.im is not None and self.g.im is not None:
                    t = radd(t, rmul(self.v.im, self.g.im))
                self._abs2 = Dual(self.v.abs2(), CI((_dn(2.0 * t[0]), _up(2.0 * t[1]))))  # 2x overflows
        return self._abs2

    def log_derivative(self) -> CI | None:
        """f'/f over the box, (n_vars, B) complex; None without derivatives."""
        if self._logd is None and self.g is not None:
            self._logd = self.g * self.v.recip()
        return self._logd


def no_exp(_):
    raise Unsupported("a pure delay exp(...)")


def variables(lo: np.ndarray, hi: np.ndarray, grad: bool) -> list[Dual]:
    """Box coordinates lo, hi (n_vars, B) as Duals with unit derivatives (or none)."""
    n = lo.shape[0]
    out = []
    for i in range(n):
        g = None
        if grad:
            e = np.zeros((n, 1))
            e[i] = 1.0
            g = CI((e, e))
        out.append(Dual(CI((lo[i], hi[i])), g))
    return out
