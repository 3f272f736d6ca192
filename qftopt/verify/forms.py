"""Bounds of a function over boxes from its interval :class:`qftopt.verify.interval.Dual`: the natural and the
mean-value (centred) forms, the smear that chooses a split, and the monotonicity test that reduces a box to a face.

The mean-value form f(X) in f(c) + f'(X) (X - c) overestimates by O(width^2) where the natural extension's
overestimate is O(width) (the dependency problem: the capacitance C of the pump's plants appears in the
numerator and in the denominator). Where f'(X) has one sign in a coordinate, f is monotone in it over the box,
so its maximum lies on a face: the box reduces to that face, one dimension less (interval global optimisation's
monotonicity test, e.g. Hansen and Walster, Global Optimization Using Interval Analysis, 2nd ed., sec. 12.4).
"""

from __future__ import annotations

import numpy as np

from .interval import CI, INF, Dual, _dn, _up


def mean_value_upper(box: Dual, centre: Dual, radius: np.ndarray) -> np.ndarray:
    """Upper bound of a real function over each box: min(natural, f(c) + sum_i |f_i'(X)| r_i), shape (B,).

    ``box``: the function over the boxes with derivatives; ``centre``: over the centre points (zero-width
    boxes); ``radius``: (n_vars, B), max(hi - c, c - lo) rounded up.
    """
    natural = box.v.re[1]
    if box.g is None:
        return natural
    slope = np.maximum(np.abs(box.g.re[0]), np.abs(box.g.re[1]))
    n = radius.shape[0]
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        total = _up(_up(np.sum(_up(slope * radius), axis=0)) * (1.0 + 4 * n * np.finfo(float).eps))
        if isinstance(box, LogDual):  # log f(x) <= log f(c) + total, and exp(x) <= 1 / (1 - x) for x < 1
            mv = np.where(total < 1, _up(centre.v.re[1] / _dn(1.0 - total)), INF)
        else:
            mv = _up(centre.v.re[1] + total)
    mv = np.where(np.isnan(mv), INF, mv)
    return np.minimum(natural, mv)


class Hint(Dual):
    """Not a bound: a factor (complex, with derivatives) whose enclosure may hold 0 and make the forms unbounded, e.g.
    1 + L's numerator near a resonance of the plant. Its smear chooses the split of a box that no form bounds."""

    __slots__ = ()


class LogDual(Dual):
    """A positive real function f whose ``g`` encloses the derivatives of log f (not of f) over the box.

    The mean-value form then bounds log f: f(X) <= f(c) exp(sum_i |(log f)_i'(X)| r_i), and the exponential is
    bounded by 1 / (1 - x) (x < 1), so no transcendental function is rounded. The signs of g are those of f's
    derivatives, for the monotonicity test.
    """

    __slots__ = ()


def smear(box: Dual, radius: np.ndarray) -> np.ndarray:
    """|f_i'(X)| r_i per variable, (n_vars, B): how much each coordinate widens the enclosure."""
    if box.g is None:
        return np.zeros_like(radius)
    slope = np.maximum(np.abs(box.g.re[0]), np.abs(box.g.re[1]))
    if box.g.im is not None:
        slope = np.maximum(slope, np.maximum(np.abs(box.g.im[0]), np.abs(box.g.im[1])))
    with np.errstate(invalid="ignore", over="ignore"):
        x = slope * radius
    return np.where(np.isnan(x), INF, x)


def mean_value_complex(box: Dual, centre: Dual, radius: np.ndarray) -> CI:
    """The complex rectangle f(c) + sum_i f_i'(X) [-r_i, r_i], intersected with the natural enclosure f(X)."""
    out = box.v
    if box.g is None:
        return out
    n = radius.shape[0]

    def part(c, g, nat):
        if g is None:
            return nat
        slope = np.maximum(np.abs(g[0]), np.abs(g[1]))
        with np.errstate(invalid="ignore", over="ignore"):
            w = _up(_up(np.sum(_up(slope * radius), axis=0)) * (1.0 + 4 * n * np.finfo(float).eps))
            lo, hi = _dn(c[0] - w), _up(c[1] + w)
        lo, hi = np.where(np.isnan(lo), -INF, lo), np.where(np.isnan(hi), INF, hi)
        return np.maximum(lo, nat[0]), np.minimum(hi, nat[1])

    zero = (np.zeros_like(radius[0]), np.zeros_like(radius[0]))
    re = part(centre.v.re, box.g.re, box.v.re)
    c_im = zero if centre.v.im is None else centre.v.im
    nat_im = zero if box.v.im is None else box.v.im
    im = part(c_im, box.g.im, nat_im) if box.g.im is not None or box.v.im is not None else None
    return CI(re, im)


def derivative_bounds(forms: list[Dual], n: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """The intersection of the forms' enclosures of df/dx_i over each box, (n, m) lower and upper bounds.

    Each form encloses the same real function, so each derivative enclosure holds the true derivative; a form
    without derivatives (None: it does not depend on the box) says nothing. A nan widens to the whole line.
    """
    g_lo, g_hi = np.full((n, m), -INF), np.full((n, m), INF)
    for f in forms:
        if f.g is None:
            continue
        a, b = np.broadcast_to(f.g.re[0], (n, m)), np.broadcast_to(f.g.re[1], (n, m))
        g_lo = np.maximum(g_lo, np.where(np.isnan(a), -INF, a))
        g_hi = np.minimum(g_hi, np.where(np.isnan(b), INF, b))
    return g_lo, g_hi


def reduce_to_faces(forms: list[Dual], keep: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """Reduce each box to the face that holds its maximum, in every coordinate where f is monotone over it.

    ``forms``: enclosures (with derivatives) over the boxes of which ``keep`` selects the columns ``lo``, ``hi``
    (n_vars, m). Where df/dx_i >= 0 over the box, max f lies on x_i = hi_i; where <= 0, on x_i = lo_i.
    Returns the reduced lo, hi and the mask of boxes that changed.
    """
    n = lo.shape[0]
    g_lo, g_hi = derivative_bounds(forms, n, keep.size)
    g_lo, g_hi = g_lo[:, keep], g_hi[:, keep]
    wide = hi > lo
    up, down = wide & (g_lo >= 0), wide & (g_hi <= 0) & ~(g_lo >= 0)
    lo, hi = np.where(up, hi, lo), np.where(down, lo, hi)
    return lo, hi, np.any(up | down, axis=0)
