"""Interval backend of the expression trees: enclosures of a plant family's closed loop over a box.

Three layers, each a set of operators, so that the *same* trees (:func:`qftopt.problem.expr.evaluate`) and the
*same* closed-loop formulas (:func:`qftopt.qft.specs.closed_loop`) run on them:

* :class:`CI` -- a complex rectangular interval: the real and the imaginary part are real intervals
  (``lo``, ``hi``) of NumPy arrays, one entry per box. Every real operation rounds outward by one ulp
  (``numpy.nextafter``): IEEE 754 round-to-nearest makes each ``+ - * /`` exact to half an ulp, so one
  ulp outward contains the exact result. Division by an interval containing 0 gives the whole line
  (so a box around a pole of the closed loop is never proved: it must be split). An imaginary part
  that is exactly 0 is kept as ``None`` (real parameters cost a quarter of a complex product).
* :class:`Dual` -- forward-mode derivatives with interval values: the value over the box and the
  derivatives over the box with respect to the box's variables (the free parameters and the frequency
  coordinate t). They give the mean-value (centred) form f(X) in f(c) + f'(X) (X - c), whose
  overestimate shrinks with the square of the box width where the natural extension's shrinks only
  linearly (the dependency problem: the capacitance C of the pump's plants appears in the numerator
  and in the denominator).
* :class:`Lau` -- t^k n(t)/d(t), a rational value kept as a numerator and a denominator, each a list of
  factors (no division until the magnitude is taken; a factor shared by both cancels), with the power k
  of the frequency coordinate t split off. With
  t = w (s = j t) the integrators of a loop become powers of t, and with t = 1/w (s = j/t) the
  relative degree does, so a box that touches w = 0 or w = infinity (t = 0) has finite enclosures of
  n and d where L itself is infinite or zero: that is the tail argument of the rigorous mode.

Expected values for the tests come from the NumPy backend (:func:`qftopt.problem.expr.freqresp`), never from
this module.
"""

from __future__ import annotations

import numbers

import numpy as np

from ..problem.cplx import int_power

INF = np.inf


class Unsupported(ValueError):
    """The expression needs an operation the interval backend does not enclose (a delay, a fractional power)."""


_EPS = np.finfo(float).eps  # 2^-52
_TINY = 5e-324  # the smallest subnormal


def _up(x):
    """An upper bound of the exact result z of one IEEE operation (+ - * / sqrt) that rounded to x.

    |z - x| <= ulp(x) / 2 <= |x| 2^-53, or half the subnormal spacing; x + (|x| eps + tiny) rounds to at least
    x + ulp(x). Arithmetic (not numpy.nextafter, seven times slower): the bound is an ulp wider at most. The step is
    capped so that an infinite x stays itself (not inf - inf)."""
    return x + (np.minimum(np.abs(x) * _EPS, 1e300) + _TINY)


def _dn(x):
    """A lower bound, as :func:`_up`."""
    return x - (np.minimum(np.abs(x) * _EPS, 1e300) + _TINY)


def radd(a, b):
    return _dn(a[0] + b[0]), _up(a[1] + b[1])


def rsub(a, b):
    return _dn(a[0] - b[1]), _up(a[1] - b[0])


def rneg(a):
    return -a[1], -a[0]


def _point(a) -> bool:
    return isinstance(a[0], float) and isinstance(a[1], float) and a[0] == a[1]


def _nan_wide(lo, hi):
    """nan bounds (0 * inf) widen to the whole line; one reduction finds out whether there are any."""
    if np.isnan(np.min(lo)) or np.isnan(np.max(hi)):
        return np.where(np.isnan(lo), -INF, lo), np.where(np.isnan(hi), INF, hi)
    return lo, hi


def rmul(a, b):
    """[a] * [b]; 0 * inf (nan) widens to the whole line. A point factor (a number) takes two products, not four."""
    if _point(a):
        a, b = b, a
    with np.errstate(invalid="ignore", over="ignore"):
        if _point(b):
            x = b[0]
            lo, hi = (a[0] * x, a[1] * x) if x >= 0 else (a[1] * x, a[0] * x)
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

    def abs2(self) -> Dual:
        """|f|^2, a real Dual: d|f|^2 = 2 Re(conj(f) df)."""
        if self._abs2 is None:
            if self.g is None:
                self._abs2 = Dual(self.v.abs2())
            else:
                t = rmul(self.v.re, self.g.re)
                if self.v.im is not None and self.g.im is not None:
                    t = radd(t, rmul(self.v.im, self.g.im))
                self._abs2 = Dual(self.v.abs2(), CI((2.0 * t[0], 2.0 * t[1])))
        return self._abs2

    def log_derivative(self) -> CI | None:
        """f'/f over the box, (n_vars, B) complex; None without derivatives."""
        if self._logd is None and self.g is not None:
            self._logd = self.g * self.v.recip()
        return self._logd


class Context:
    """The frequency coordinate t of a batch of boxes (a :class:`Dual`, or a :class:`qftopt.verify.jet.Jet`) and
    its powers, computed once; ``lift`` makes a number of t's type."""

    def __init__(self, t: Dual, cancel: bool = True, normalize: str | None = None, hook=None):
        self.t, self.cancel = t, cancel  # cancel: common factors of numerator and denominator (see Lau)
        self.normalize = normalize  # "low", "high": sums factor out their lowest- or highest-order term (see Lau)
        self.hook = hook  # (factor, how) -> factor: sees (and may tighten) each new sum factor, in order
        self.lift = type(t).lift
        self._pow = {0: None, 1: t}

    def tpow(self, p: int) -> Dual | None:
        """t^p (p >= 0); None stands for 1."""
        if p not in self._pow:
            half = self.tpow(p // 2)
            sq = half * half
            self._pow[p] = sq if p % 2 == 0 else sq * self.t
        return self._pow[p]


def _times(a, b):
    """a * b where None stands for 1."""
    return b if a is None else a if b is None else a * b


def _prod(factors) -> Dual | None:
    out = None
    for f in factors:
        out = _times(out, f)
    return out


def _nonzero(factors) -> bool:
    """Every factor's enclosure excludes 0 in every box (so that a sum may be divided by a product of them)."""
    for f in factors:
        re, im = f.v.re, f.v.im
        away = (re[0] > 0) | (re[1] < 0)
        if im is not None:
            away = away | (im[0] > 0) | (im[1] < 0)
        if not np.all(away):
            return False
    return True


def _minus(a: tuple, b: tuple) -> tuple:
    """The factors of ``a`` less one occurrence of each factor of ``b`` (the same object)."""
    out = list(a)
    for f in b:
        for i, g in enumerate(out):
            if g is f:
                del out[i]
                break
    return tuple(out)


class Lau:
    """The value t^k prod(n) / prod(d): ``n``, ``d`` tuples of :class:`Dual` factors, k an integer (the batch's).

    Factors are kept apart and a factor that is the same object in the numerator and the denominator
    cancels: L S = (n_L / d_L) (d_L / chi) is n_L / chi, bounded where the plant's resonant d_L passes 0.
    Sums bring their terms to the common denominator (shared factors once) and become one factor. The
    zero exclusion of the characteristic polynomial turns cancelling off (``Context(cancel=False)``): a
    cancelled common factor (an integrator against a zero at the origin) is a closed-loop pole all the same.
    """

    __slots__ = ("ctx", "d", "k", "mono", "n")
    __array_ufunc__ = None

    def __init__(self, k: int, n: tuple, d: tuple, ctx: Context, mono: bool = False):
        self.k, self.n, self.d, self.ctx = k, n, d, ctx
        self.mono = mono  # a product of variables and numbers only (no sum among its factors)

    @staticmethod
    def of(x: Dual, ctx: Context, k: int = 0) -> Lau:
        return Lau(k, (x,), (), ctx, True)

    def lift(self, x) -> Lau:
        if isinstance(x, Lau):
            return x
        return Lau(0, () if x == 1 else (self.ctx.lift(x),), (), self.ctx, True)

    def __add__(self, o):
        if not isinstance(o, Lau) and o == 0:  # s - 0: keep the power of t (an integrator) split off
            return self
        o = self.lift(o)
        if self.ctx.normalize:
            low = (o.k < self.k) if self.ctx.normalize == "low" else (o.k > self.k)
            x, y = (self, o) if low or (o.k == self.k and (o.mono or not self.mono)) else (o, self)
            if y.mono and (y.n or y.d) and _nonzero(y.n + y.d):  # y (1 + x/y), the ratio a value of its own
                return y * Lau.of(self._sum(self.ctx.lift(1.0) + (x / y).value(), 1), self.ctx)
        m = min(self.k, o.k)
        a = _times(_prod(self.n + _minus(o.d, self.d)), self.ctx.tpow(self.k - m))
        b = _times(_prod(o.n + _minus(self.d, o.d)), self.ctx.tpow(o.k - m))
        a, b = self.ctx.lift(1.0) if a is None else a, 1.0 if b is None else b
        return Lau(m, (self._sum(a + b, 0),), self.d + _minus(o.d, self.d), self.ctx)

    def _sum(self, f, how: int):
        return f if self.ctx.hook is None else self.ctx.hook(f, how)

    __radd__ = __add__

    def __neg__(self):
        if self.mono:  # a factor -1, so that every factor keeps its identity (and cancels)
            return Lau(self.k, (self.ctx.lift(-1.0),) + self.n, self.d, self.ctx, True)
        n = (-self.n[0],) + self.n[1:] if self.n else (self.ctx.lift(-1.0),)
        return Lau(self.k, n, self.d, self.ctx)

    def __sub__(self, o):
        return self + (o if not isinstance(o, Lau) and o == 0 else -self.lift(o))

    def __rsub__(self, o):
        return self.lift(o) - self

    def _ratio(self, k: int, n: tuple, d: tuple, mono: bool) -> Lau:
        if not self.ctx.cancel:
            return Lau(k, n, d, self.ctx, mono)
        return Lau(k, _minus(n, d), _minus(d, n), self.ctx, mono)

    def __mul__(self, o):
        o = self.lift(o)
        return self._ratio(self.k + o.k, self.n + o.n, self.d + o.d, self.mono and o.mono)

    __rmul__ = __mul__

    def __truediv__(self, o):
        o = self.lift(o)
        return self._ratio(self.k - o.k, self.n + o.d, self.d + o.n, self.mono and o.mono)

    def __rtruediv__(self, o):
        return self.lift(o) / self

    def __pow__(self, p):
        if not (isinstance(p, numbers.Integral) or float(p).is_integer()):
            raise Unsupported("a non-integer power")
        return int_power(self, int(p), self.lift(1.0))

    def numerator(self) -> Dual:
        """prod(n) as a :class:`Dual` (1 for none)."""
        return _prod(self.n) or self.ctx.lift(1.0)

    def value(self) -> Dual:
        """t^k prod(n) / prod(d) as a complex :class:`Dual`."""
        v = self.numerator()
        if self.d:
            v = v / _prod(self.d)
        if self.k > 0:
            v = v * self.ctx.tpow(self.k)
        elif self.k < 0:
            v = v / self.ctx.tpow(-self.k)
        return v

    def magnitude2(self) -> Dual:
        """|t^k prod(n) / prod(d)|^2 as a real :class:`Dual`, factor by factor; unbounded where a d factor holds 0."""
        g = _prod(f.abs2() for f in self.n) or self.ctx.lift(1.0)
        if self.d:
            g = g / _prod(f.abs2() for f in self.d)
        if self.k > 0:
            g = g * self.ctx.tpow(2 * self.k)
        elif self.k < 0:
            g = g / self.ctx.tpow(-2 * self.k)
        return g


def no_exp(_):
    raise Unsupported("a pure delay exp(...)")


def frequency(form: str, ctx: Context, sigma: float = 0.0) -> Lau:
    """The Laplace variable on the line Re s = -sigma in the coordinate t of ``form``.

    low: t = w, s = -sigma + j t (with sigma = 0 the power of t is split off: s = t^1 j);
    high: t = 1/w, s = (j - sigma t) / t = t^-1 (j - sigma t);
    plain: t = w, s = -sigma + j t with no power split off, so n and d are the polynomials of
    :class:`qftopt.problem.poly.Rational` (the characteristic polynomial of the certificate, for zero exclusion).
    """
    t = ctx.t
    if form == "low" and sigma == 0.0:
        return Lau.of(ctx.lift(1j), ctx, 1)
    if form in ("low", "plain"):
        return Lau.of(t * 1j - sigma, ctx)
    if form == "high":
        return Lau.of(ctx.lift(1j) - t * sigma if sigma else ctx.lift(1j), ctx, -1)
    raise ValueError(f"unknown form {form!r}")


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


def tf_value(tf, s: Lau) -> Lau:
    """gain * prod(s - z) / prod(s - p): the factored form that :meth:`qftopt.lti.tf.TF.freqresp` evaluates."""
    out = s.lift(float(tf.gain))
    for z in tf.zeros:
        out = out * (s - complex(z))
    for p in tf.poles:
        out = out / (s - complex(p))
    return out
