"""Taylor arithmetic of order 2 in the frequency coordinate t, with interval coefficients: f, f' and f''.

A :class:`Jet` holds, over a box, enclosures (:class:`qftopt.verify.interval.CI`) of a function's value and of its
first and second derivatives with respect to t (the parameters are plain intervals). It runs the same expression
trees and closed-loop formulas as :class:`qftopt.verify.interval.Dual`, through :class:`~qftopt.verify.laurent.Lau`.

What it is for: with integral action a tracking spec's |T / T_U|^2 tends to 1 as w -> 0 for every plant, so the
margin vanishes there and no enclosure of the value over a box at w = 0 can show it below 1 + tolerance. Taylor's
theorem with the Lagrange remainder does: on X0 = [0, t1] x P,

    f(t, p) <= f(0, p) + f'(0, p) t + f''(X0) t^2 / 2,

and f''(X0) < 0 is a property of the parameter box P alone, shown by splitting P, not t (f(0, p) is the value at
w = 0, and f'(0, p) = 0 for the even functions of t that magnitudes on the imaginary axis are, both evaluated here
at t = 0 and bounded by their enclosures there). Moore, Kearfott and Cloud, Introduction to Interval Analysis
(SIAM 2009), ch. 9, for Taylor forms.
"""

from __future__ import annotations

import numpy as np

from .interval import CI


def _add(a, b):
    return b if a is None else a if b is None else a + b


def _mul(a, b):
    return None if a is None or b is None else a * b


class Jet:
    """v, d1, d2: CI enclosures of f, f', f'' over the box (d1, d2 None when identically 0)."""

    __slots__ = ("_abs2", "d1", "d2", "v")
    __array_ufunc__ = None

    def __init__(self, v: CI, d1: CI | None = None, d2: CI | None = None):
        self.v, self.d1, self.d2 = v, d1, d2
        self._abs2 = None

    @staticmethod
    def lift(x) -> Jet:
        return x if isinstance(x, Jet) else Jet(CI.lift(x))

    def __add__(self, o):
        o = Jet.lift(o)
        return Jet(self.v + o.v, _add(self.d1, o.d1), _add(self.d2, o.d2))

    __radd__ = __add__

    def __neg__(self):
        return Jet(-self.v, None if self.d1 is None else -self.d1, None if self.d2 is None else -self.d2)

    def __sub__(self, o):
        return self + (-Jet.lift(o))

    def __rsub__(self, o):
        return Jet.lift(o) - self

    def __mul__(self, o):
        o = Jet.lift(o)
        d1 = _add(_mul(self.d1, o.v), _mul(self.v, o.d1))
        cross = _mul(self.d1, o.d1)
        d2 = _add(_add(_mul(self.d2, o.v), _mul(self.v, o.d2)), None if cross is None else cross * 2.0)
        return Jet(self.v * o.v, d1, d2)

    __rmul__ = __mul__

    def recip(self) -> Jet:
        """1/f: (1/f)' = -f' r^2, (1/f)'' = (2 f'^2 r - f'') r^2 with r = 1/f."""
        r = self.v.recip()
        if self.d1 is None and self.d2 is None:
            return Jet(r)
        r2 = r * r
        d1 = None if self.d1 is None else -(self.d1 * r2)
        inner = _add(None if self.d1 is None else self.d1 * self.d1 * r * 2.0, None if self.d2 is None else -self.d2)
        return Jet(r, d1, None if inner is None else inner * r2)

    def __truediv__(self, o):
        return self * Jet.lift(o).recip()

    def __rtruediv__(self, o):
        return Jet.lift(o) * self.recip()

    def abs2(self) -> Jet:
        """|f|^2, a real Jet: |f|^2' = 2 Re(conj(f) f'), |f|^2'' = 2 |f'|^2 + 2 Re(conj(f) f'')."""
        if self._abs2 is None:
            self._abs2 = Jet(self.v.abs2(), _re_dot(self.v, self.d1, 2.0),
                             _add(None if self.d1 is None else self.d1.abs2() * 2.0, _re_dot(self.v, self.d2, 2.0)))
        return self._abs2


def _re_dot(a: CI, b: CI | None, k: float) -> CI | None:
    """k Re(conj(a) b) as a real CI."""
    if b is None:
        return None
    t = CI(a.re) * CI(b.re)
    if a.im is not None and b.im is not None:
        t = t + CI(a.im) * CI(b.im)
    return t * k


def variables(lo: np.ndarray, hi: np.ndarray) -> list[Jet]:
    """Box coordinates lo, hi (n_vars, B) as Jets: the parameters without derivatives, t (the last) with t' = 1."""
    out = [Jet(CI((lo[i], hi[i]))) for i in range(lo.shape[0])]
    out[-1] = Jet(out[-1].v, CI((1.0, 1.0)))
    return out


def taylor_upper(f0: Jet, box: Jet, t_lo: np.ndarray, t_hi: np.ndarray) -> np.ndarray:
    """Upper bound of f over [t_lo, t_hi] x P from f(0, P), f'(0, P) (``f0``) and f''([0, t_hi] x P) (``box``), (B,)."""
    from .interval import INF, _dn, _up

    def worst(c, k):  # max of c t^k over t in [t_lo, t_hi] (t >= 0), c the upper bound of an interval
        with np.errstate(invalid="ignore", over="ignore"):
            p_lo, p_hi = (t_lo, t_hi) if k == 1 else (_dn(t_lo * t_lo), _up(t_hi * t_hi))
            p_lo_up = t_lo if k == 1 else _up(t_lo * t_lo)
            a = np.where(c >= 0, _up(c * p_lo_up), _up(c * p_lo))  # c t^k rounded up: t^k up if c >= 0, else down
            b = np.where(c >= 0, _up(c * p_hi), _up(c * (t_hi if k == 1 else _dn(t_hi * t_hi))))
        return np.fmax(a, b)

    zero = np.zeros_like(t_hi)
    d1 = zero if f0.d1 is None else worst(np.broadcast_to(f0.d1.re[1], t_hi.shape), 1)
    d2 = zero if box.d2 is None else _up(worst(np.broadcast_to(box.d2.re[1], t_hi.shape), 2) * 0.5)  # a subnormal's half rounds
    with np.errstate(invalid="ignore", over="ignore"):
        out = _up(_up(f0.v.re[1] + d1) + d2)
    return np.where(np.isnan(out), INF, out)
