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

Showing f''(X0) < 0 is the hard part: the natural enclosure of f'' over P overestimates in proportion to P's width
(on the pump's P4, [-1.21, 0.61] over the whole box where sampling gives [-0.54, -0.105]). A :class:`DJet` carries
the parameter derivatives of each coefficient (its coefficients are :class:`~qftopt.verify.interval.Dual`), and
:func:`tighten` puts each coefficient in the mean-value form about P's centre, whose overestimate shrinks with the
square of the width: on the pump's tracking spec, 420 093 boxes became 377 660, and the boxes below 0.01 rad/s all
but vanished.
"""

from __future__ import annotations

import numpy as np

from . import forms
from .interval import CI, Dual


def _add(a, b):
    return b if a is None else a if b is None else a + b


def _mul(a, b):
    return None if a is None or b is None else a * b


class Jet:
    """v, d1, d2: CI enclosures of f, f', f'' over the box (d1, d2 None when identically 0)."""

    __slots__ = ("_abs2", "d1", "d2", "v")
    __array_ufunc__ = None
    coefficient = CI  # the type of v, d1, d2

    def __init__(self, v: CI, d1: CI | None = None, d2: CI | None = None):
        self.v, self.d1, self.d2 = v, d1, d2
        self._abs2 = None

    @classmethod
    def lift(cls, x) -> Jet:
        return x if isinstance(x, Jet) else cls(cls.coefficient.lift(x))

    def __add__(self, o):
        o = self.lift(o)
        return type(self)(self.v + o.v, _add(self.d1, o.d1), _add(self.d2, o.d2))

    __radd__ = __add__

    def __neg__(self):
        return type(self)(-self.v, None if self.d1 is None else -self.d1, None if self.d2 is None else -self.d2)

    def __sub__(self, o):
        return self + (-self.lift(o))

    def __rsub__(self, o):
        return self.lift(o) - self

    def __mul__(self, o):
        o = self.lift(o)
        d1 = _add(_mul(self.d1, o.v), _mul(self.v, o.d1))
        cross = _mul(self.d1, o.d1)
        d2 = _add(_add(_mul(self.d2, o.v), _mul(self.v, o.d2)), None if cross is None else cross * 2.0)
        return type(self)(self.v * o.v, d1, d2)

    __rmul__ = __mul__

    def recip(self) -> Jet:
        """1/f: (1/f)' = -f' r^2, (1/f)'' = (2 f'^2 r - f'') r^2 with r = 1/f."""
        r = self.v.recip()
        if self.d1 is None and self.d2 is None:
            return type(self)(r)
        r2 = r * r
        d1 = None if self.d1 is None else -(self.d1 * r2)
        inner = _add(None if self.d1 is None else self.d1 * self.d1 * r * 2.0, None if self.d2 is None else -self.d2)
        return type(self)(r, d1, None if inner is None else inner * r2)

    def __truediv__(self, o):
        return self * self.lift(o).recip()

    def __rtruediv__(self, o):
        return self.lift(o) * self.recip()

    def abs2(self) -> Jet:
        """|f|^2, a real Jet: |f|^2' = 2 Re(conj(f) f'), |f|^2'' = 2 |f'|^2 + 2 Re(conj(f) f'')."""
        if self._abs2 is None:
            self._abs2 = type(self)(self.v.abs2(), _re_dot(self.v, self.d1, 2.0),
                             _add(None if self.d1 is None else self.d1.abs2() * 2.0, _re_dot(self.v, self.d2, 2.0)))
        return self._abs2


def _part(x, im: bool):
    """The real (or imaginary) part of a coefficient (CI or Dual) as a real one of the same type; None for an
    imaginary part that is exactly 0."""
    if isinstance(x, CI):
        p = x.im if im else x.re
        return None if p is None else CI(p)
    v, g = (x.v.im, None if x.g is None else x.g.im) if im else (x.v.re, None if x.g is None else x.g.re)
    if v is None and g is None:
        return None
    return Dual(CI((0.0, 0.0) if v is None else v), None if g is None else CI(g))


def _re_dot(a, b, k: float):
    """k Re(conj(a) b) as a real coefficient."""
    if b is None:
        return None
    t = _part(a, False) * _part(b, False)
    ia, ib = _part(a, True), _part(b, True)
    if ia is not None and ib is not None:
        t = t + ia * ib
    return t * k


class DJet(Jet):
    """A :class:`Jet` whose coefficients are :class:`~qftopt.verify.interval.Dual`: with their derivatives in the
    parameters, for the mean-value form of each coefficient over the parameter box (:func:`tighten`)."""

    __slots__ = ()
    coefficient = Dual


def variables(lo: np.ndarray, hi: np.ndarray) -> list[Jet]:
    """Box coordinates lo, hi (n_vars, B) as Jets: the parameters without derivatives, t (the last) with t' = 1."""
    out = [Jet(CI((lo[i], hi[i]))) for i in range(lo.shape[0])]
    out[-1] = Jet(out[-1].v, CI((1.0, 1.0)))
    return out


def dual_variables(lo: np.ndarray, hi: np.ndarray) -> list[DJet]:
    """As :func:`variables`, as DJets whose coefficients carry derivatives in the parameters (the n_vars - 1 first
    coordinates; t has none)."""
    n = lo.shape[0] - 1
    out = []
    for i in range(n):
        e = np.zeros((n, 1))
        e[i] = 1.0
        out.append(DJet(Dual(CI((lo[i], hi[i])), CI((e, e)))))
    out.append(DJet(Dual(CI((lo[-1], hi[-1]))), Dual.lift(1.0)))
    return out


def tighten(box: DJet, centre: Jet, radius: np.ndarray) -> Jet:
    """The Jet whose coefficients are the mean-value forms about the parameters' centre, intersected with the natural
    enclosures: for each t in the box, c(t, p) is in c(t, m) + (dc/dp)(t, P) (p - m).

    ``box``: over the boxes, with parameter derivatives; ``centre``: the same function over (the boxes' t) x (the
    centres m of their parameters); ``radius``: (n_vars - 1, B), the parameters' half-widths rounded up.
    """
    def one(b, c):  # a coefficient that is identically 0 in one run (None) is 0 in the other as well
        return None if b is None or c is None else forms.mean_value_complex(b, Dual(c), radius)

    return Jet(one(box.v, centre.v), one(box.d1, centre.d1), one(box.d2, centre.d2))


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
