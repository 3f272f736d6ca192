"""Rational values over boxes: t^k n(t) / d(t), a numerator and a denominator kept as lists of factors.

:class:`Lau` -- no division until the magnitude is taken, and a factor shared by both cancels, with the power k
of the frequency coordinate t split off. With t = w (s = j t) the integrators of a loop become powers of t, and
with t = 1/w (s = j/t) the relative degree does, so a box that touches w = 0 or w = infinity (t = 0) has finite
enclosures of n and d where L itself is infinite or zero: that is the tail argument of the rigorous mode. The
factors are :class:`qftopt.verify.interval.Dual` (or :class:`qftopt.verify.jet.Jet`) values over the boxes.

Normalization (``Context(normalize="low")``): a sum whose lowest-order term in t is a product of variables and
numbers (a monomial y) becomes y (1 + x / y), the monomial's factors kept apart. They then cancel where the same
variables divide: the pump's P3 = (... C s + A Kb Vd tau Km) / ((s + tau) (... + Kb A^2)) at w -> 0 is
Vd Km / A, which the interval sum of K_b's and tau_m's several occurrences widens a hundredfold. It is exact
algebra (y excludes 0 on every box, else the sum is left as it is), and the better the lower t: "high" factors
out the highest-order term instead. A ``hook`` sees each new sum factor, for its mean-value form.
"""

from __future__ import annotations

import numbers

import numpy as np

from ..problem.cplx import int_power
from .interval import Dual, Unsupported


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
        v = f.v.v if isinstance(f.v, Dual) else f.v  # a DJet's coefficients are Duals
        re, im = v.re, v.im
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


def tf_value(tf, s: Lau) -> Lau:
    """gain * prod(s - z) / prod(s - p): the factored form that :meth:`qftopt.lti.tf.TF.freqresp` evaluates."""
    out = s.lift(float(tf.gain))
    for z in tf.zeros:
        out = out * (s - complex(z))
    for p in tf.poles:
        out = out / (s - complex(p))
    return out
