"""Complex arithmetic on a real backend.

CasADi has no complex type, so a complex value is carried as a pair of real
symbols ``(re, im)``. The same operators as for NumPy complex arrays are
defined, so one formula (an expression tree, a spec function) evaluates with
NumPy complex arrays and with CasADi pairs alike.

CasADi is not imported here: a CasADi value can only exist once its caller has
imported casadi, so the NumPy paths (``qftopt check``, the figures) never load it.
"""

from __future__ import annotations

import numbers
import sys

import numpy as np


def _is_complex_array(x) -> bool:
    return isinstance(x, (complex, np.complexfloating)) or (
        isinstance(x, np.ndarray) and np.iscomplexobj(x)
    )


class Pair:
    """A complex number ``re + 1j*im`` whose parts are real CasADi or NumPy values."""

    __slots__ = ("im", "re")
    __array_ufunc__ = None  # so that ndarray + Pair defers to Pair.__radd__

    def __init__(self, re, im=0.0):
        self.re = re
        self.im = im

    @staticmethod
    def lift(x) -> Pair:
        """Wrap a real or complex operand as a Pair."""
        if isinstance(x, Pair):
            return x
        if _is_complex_array(x):
            return Pair(np.real(x), np.imag(x))
        return Pair(x, 0.0)

    def __add__(self, other):
        o = Pair.lift(other)
        return Pair(self.re + o.re, self.im + o.im)

    __radd__ = __add__

    def __sub__(self, other):
        o = Pair.lift(other)
        return Pair(self.re - o.re, self.im - o.im)

    def __rsub__(self, other):
        return Pair.lift(other) - self

    def __mul__(self, other):
        o = Pair.lift(other)
        return Pair(self.re * o.re - self.im * o.im, self.re * o.im + self.im * o.re)

    __rmul__ = __mul__

    def __truediv__(self, other):
        o = Pair.lift(other)
        d = o.re * o.re + o.im * o.im
        return Pair((self.re * o.re + self.im * o.im) / d, (self.im * o.re - self.re * o.im) / d)

    def __rtruediv__(self, other):
        return Pair.lift(other) / self

    def __neg__(self):
        return Pair(-self.re, -self.im)

    def __pos__(self):
        return self

    def __pow__(self, n):
        if not (isinstance(n, numbers.Integral) or float(n).is_integer()):
            raise ValueError("a complex pair takes integer powers only")
        return int_power(self, int(n), Pair(1.0, 0.0))

    def exp(self) -> Pair:
        mag = _exp(self.re)
        return Pair(mag * _cos(self.im), mag * _sin(self.im))

    def abs2(self):
        return self.re * self.re + self.im * self.im


def int_power(x, n: int, one):
    """``x ** n`` for an integer ``n`` by repeated squaring, with ``x``'s own ``*`` and ``1 / x`` (``one``: the
    operand type's 1). For value types whose ``**`` takes integer powers only (:class:`Pair`, the interval
    backend's)."""
    if n < 0:
        return 1.0 / int_power(x, -n, one)
    result, base = one, x
    while n:
        if n & 1:
            result = result * base
        base = base * base
        n >>= 1
    return result


def _casadi(*values):
    """The casadi module if any of ``values`` is a CasADi SX, MX or DM, else None."""
    ca = sys.modules.get("casadi")
    if ca is not None and any(isinstance(v, (ca.SX, ca.MX, ca.DM)) for v in values):
        return ca
    return None


def _dispatch(np_fn, name: str):
    def fn(x):
        ca = _casadi(x)
        return np_fn(x) if ca is None else getattr(ca, name)(x)

    return fn


_exp = _dispatch(np.exp, "exp")
_cos = _dispatch(np.cos, "cos")
_sin = _dispatch(np.sin, "sin")
_log = _dispatch(np.log, "log")
_tan = _dispatch(np.tan, "tan")


def atan2(y, x):
    """Elementwise atan2 for NumPy and CasADi values."""
    ca = _casadi(y, x)
    return np.arctan2(y, x) if ca is None else ca.atan2(y, x)


def cexp(z):
    """exp for NumPy complex arrays and for Pairs."""
    return z.exp() if isinstance(z, Pair) else np.exp(z)


def abs2(z):
    """|z|^2 for NumPy complex arrays and for Pairs."""
    if isinstance(z, Pair):
        return z.abs2()
    return np.real(z) ** 2 + np.imag(z) ** 2
