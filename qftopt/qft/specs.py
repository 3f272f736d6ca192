"""Each spec kind as a closed-loop function of (L, P, G, F, H, Pd), written once.

The functions use only ``+ - * /``, so they evaluate with NumPy complex
arrays (the certifier, the plots) and with :class:`qftopt.problem.cplx.Pair` of CasADi
symbols (the NLP) alike.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..problem import expr as ex
from ..problem.model import Spec


@dataclass(frozen=True)
class Loop:
    """Frequency responses of one set of (plant, frequency) pairs; any shapes that broadcast."""

    P: object
    G: object
    F: object
    H: object
    Pd: object = None

    # computed once per Loop and shared by every spec kind evaluated on it
    @cached_property
    def L(self):
        return self.G * self.P * self.H

    @cached_property
    def S(self):
        return 1.0 / (1.0 + self.L)


def closed_loop(kind: str, loop: Loop):
    """The closed-loop function whose magnitude the spec ``kind`` bounds."""
    S = loop.S
    if kind == "stability":
        return loop.L * S
    if kind == "sensitivity":
        return S
    if kind == "tracking":
        return loop.F * loop.G * loop.P * S
    if kind == "input_disturbance":
        return loop.P * S
    if kind == "control_effort":
        return loop.G * S
    if kind == "noise_effort":
        return loop.G * loop.H * S
    if kind == "disturbance":
        return loop.Pd * S
    raise ValueError(f"unknown spec kind {kind!r}")


def worst_violation(spec: Spec, value: np.ndarray, w: np.ndarray, constants,
                    regions: np.ndarray | None = None, bounds: tuple | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Row maximum and its column of :func:`violation` (a nan, a pole on the axis, counts as +inf), without
    forming the dB array: the tracking excess is 20 log10 max(|f|/|T_U|, |T_L|/|f|), and the log is monotone,
    so it is taken of the row maxima only. For the dense screen and the certificate's grid scan.

    With ``regions`` (the first column of each of n_regions groups of consecutive columns, increasing from 0)
    the maximum of each row in each group: both outputs then have shape (n_rows, n_regions). ``bounds``:
    :func:`spec_bounds` at ``w`` when already evaluated (a caller that checks many blocks of plants).
    """
    mag = np.abs(value)
    band = applies(spec, w)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        up, lo = spec_bounds(spec, w, constants) if bounds is None else bounds
        if spec.kind == "tracking":
            r = np.maximum(mag / up, lo / mag)  # nan propagates through maximum
            if not band.all():
                r = np.where(band, r, 0.0)
        else:
            r = mag / up - 1.0
            if not band.all():
                r = np.where(band, r, -np.inf)
        if regions is None:
            arg = np.argmax(r, axis=1)  # a nan is the largest (its first occurrence)
            top = np.take_along_axis(r, arg[:, None], 1)[:, 0]
        else:
            ends = np.append(regions[1:], r.shape[1])
            arg = np.stack([a + np.argmax(r[:, a:b], axis=1) for a, b in zip(regions, ends)], axis=1)
            top = np.take_along_axis(r, arg, 1)
        if spec.kind == "tracking":
            top = 20 * np.log10(top)
    return np.where(np.isnan(top), np.inf, top), arg


def applies(spec: Spec, w: np.ndarray) -> np.ndarray:
    """Mask of the frequencies where ``spec`` applies."""
    w = np.asarray(w)
    return (w >= spec.min_frequency) & (w <= spec.max_frequency)


def bound_magnitude(spec: Spec, w: np.ndarray, constants) -> np.ndarray:
    """|bound(jw)| for magnitude specs, shape of ``w``."""
    return np.abs(ex.freqresp(spec.bound, w, constants))


def spec_bounds(spec: Spec, w: np.ndarray, constants) -> tuple[np.ndarray, np.ndarray | None]:
    """(|T_U(jw)|, |T_L(jw)|) of a tracking spec, (|bound(jw)|, None) of a magnitude spec."""
    if spec.kind == "tracking":
        return tracking_bounds(spec, w, constants)
    return bound_magnitude(spec, w, constants), None


def tracking_bounds(spec: Spec, w: np.ndarray, constants) -> tuple[np.ndarray, np.ndarray]:
    """|T_U(jw)| and |T_L(jw)|."""
    env = constants
    return np.abs(ex.freqresp(spec.upper, w, env)), np.abs(ex.freqresp(spec.lower, w, env))


def violation(spec: Spec, value: np.ndarray, w: np.ndarray, constants) -> np.ndarray:
    """Signed excess over the bound, same shape as ``value`` (n_plants, n_freq); <= 0 holds.

    For magnitude specs: |f| / |bound| - 1 (relative). For tracking: the excess in dB over
    either bound. Frequencies where the spec does not apply get -inf.
    """
    mag = np.abs(value)
    if spec.kind == "tracking":
        up, lo = tracking_bounds(spec, w, constants)
        with np.errstate(divide="ignore"):
            db = 20 * np.log10(mag)
            out = np.maximum(db - 20 * np.log10(up), 20 * np.log10(lo) - db)
    else:
        out = mag / bound_magnitude(spec, w, constants) - 1.0
    return np.where(applies(spec, w), out, -np.inf)
