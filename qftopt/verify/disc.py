"""Circular complex intervals (discs): enclosures of products and quotients without the wrapping effect.

A rectangle's product with a rectangle is rotated, and its rectangular hull grows with each factor (the
wrapping effect): the loop L = G P H of several factors near crossover is enclosed many times too wide. A disc
{z : |z - c| <= r} is turned by a product, not wrapped: D(c1, r1) D(c2, r2) is inside
D(c1 c2, |c1| r2 + |c2| r1 + r1 r2), and 1 / D(c, r) (|c| > r) is exactly the disc
D(conj(c) / (|c|^2 - r^2), r / (|c|^2 - r^2)) (a Moebius map sends discs to discs). So the disc of L, formed
from the discs around its factors' rectangles, gives |1 + L| and |1 + 1/L| to first order in the factors'
widths (Petkovic and Petkovic, Complex Interval Arithmetic and Its Applications, 1998, ch. 1).

Rounding: centres are computed in floating point and every rounding error goes into the radius, which is
rounded upward (one ulp per operation, as in :mod:`qftopt.verify.interval`). The error of a floating-point
complex product is below sqrt(5) u |c1 c2| (Brent, Percival and Zimmermann, Math. Comp. 76, 2007), taken here
as 4 eps |c1| |c2| (eps = 2u); of a sum or a quotient's rounding, 2 eps (|Re| + |Im|).
"""

from __future__ import annotations

import numpy as np

from .interval import CI, INF, _dn, _up

EPS = np.finfo(float).eps


def _modulus(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of |c| for a complex array."""
    with np.errstate(over="ignore", invalid="ignore"):
        re2, im2 = c.real * c.real, c.imag * c.imag
        lo = np.sqrt(np.maximum(_dn(_dn(re2) + _dn(im2)), 0.0))
        hi = np.sqrt(_up(_up(re2) + _up(im2)))
    return np.maximum(_dn(lo), 0.0), _up(hi)


def _sum_up(*xs):
    out = xs[0]
    for x in xs[1:]:
        out = _up(out + x)
    return out


class Disc:
    """{z : |z - c| <= r} per box: ``c`` complex (B,), ``r`` real (B,) >= 0 (inf: the whole plane)."""

    __slots__ = ("c", "r")
    __array_ufunc__ = None

    def __init__(self, c, r):
        self.c, self.r = np.asarray(c, dtype=complex), np.asarray(r, dtype=float)

    @staticmethod
    def of(x) -> Disc:
        """The disc around a :class:`CI` rectangle (or a number)."""
        if isinstance(x, Disc):
            return x
        if not isinstance(x, CI):
            return Disc(complex(x), 0.0)
        im = (0.0, 0.0) if x.im is None else x.im
        with np.errstate(invalid="ignore", over="ignore"):
            cr, ci = 0.5 * x.re[0] + 0.5 * x.re[1], 0.5 * im[0] + 0.5 * im[1]
            dx = np.maximum(_up(x.re[1] - cr), _up(cr - x.re[0]))
            dy = np.maximum(_up(im[1] - ci), _up(ci - im[0]))
            r = _up(np.sqrt(_up(_up(dx * dx) + _up(dy * dy))))
        bad = ~np.isfinite(cr) | ~np.isfinite(ci) | np.isnan(r)
        return Disc(np.where(bad, 0.0, cr + 1j * ci), np.where(bad, INF, r))

    def _rounded(self, c: np.ndarray, r: np.ndarray) -> Disc:
        """A result disc whose centre ``c`` carries a rounding error up to 2 eps (|Re c| + |Im c|)."""
        with np.errstate(invalid="ignore", over="ignore"):
            e = _up(2 * EPS * _up(np.abs(c.real) + np.abs(c.imag)))
            r = _up(r + e)
        bad = ~np.isfinite(c) | np.isnan(r)
        return Disc(np.where(bad, 0.0, c), np.where(bad, INF, r))

    def __add__(self, o):
        o = Disc.of(o)
        return self._rounded(self.c + o.c, _up(self.r + o.r))

    __radd__ = __add__

    def __neg__(self):
        return Disc(-self.c, self.r)

    def __sub__(self, o):
        return self + (-Disc.of(o))

    def __rsub__(self, o):
        return Disc.of(o) - self

    def __mul__(self, o):
        o = Disc.of(o)
        with np.errstate(invalid="ignore", over="ignore"):
            m1, m2 = _modulus(self.c)[1], _modulus(o.c)[1]
            c = self.c * o.c
            r = _sum_up(_up(m1 * o.r), _up(m2 * self.r), _up(self.r * o.r), _up(4 * EPS * _up(m1 * m2)))
        return self._rounded(c, r)

    __rmul__ = __mul__

    def recip(self) -> Disc:
        """The exact image disc of 1/z, rounded outward; the whole plane where the disc holds 0."""
        lo, hi = _modulus(self.c)
        with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
            d_lo = _dn(_dn(lo * lo) - _up(self.r * self.r))
            d_hi = _up(_up(hi * hi) - _dn(self.r * self.r))
            ok = d_lo > 0
            inv = 1.0 / np.where(ok, 0.5 * d_lo + 0.5 * d_hi, 1.0)
            c = np.conj(self.c) * inv
            r = _sum_up(_up(self.r / d_lo), _up(hi * _up(_up(1.0 / d_lo) - _dn(1.0 / d_hi))))
        out = self._rounded(c, r)
        return Disc(np.where(ok, out.c, 0.0), np.where(ok, out.r, INF))

    def __truediv__(self, o):
        return self * Disc.of(o).recip()

    def __rtruediv__(self, o):
        return Disc.of(o) * self.recip()

    def modulus(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds of |z| over each disc."""
        lo, hi = _modulus(self.c)
        with np.errstate(invalid="ignore"):
            return np.maximum(_dn(lo - self.r), 0.0), np.where(np.isfinite(self.r), _up(hi + self.r), INF)

    def contains(self, z) -> np.ndarray:
        return np.abs(np.asarray(z) - self.c) <= self.r


def of_lau(x) -> Disc:
    """The disc of a :class:`qftopt.verify.laurent.Lau` value t^k prod(n) / prod(d), factor by factor."""
    out = Disc.of(1.0)
    for f in x.n:
        out = out * Disc.of(f.v)
    for f in x.d:
        out = out / Disc.of(f.v)
    if x.k:
        t = Disc.of(x.ctx.tpow(abs(x.k)).v)
        out = out * t if x.k > 0 else out / t
    return out
