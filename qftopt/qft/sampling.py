"""The sampled-data loop: the controller and the prefilter as they run on the computer (``[controller] sample_time``).

Every ``ts`` seconds the computer samples the measurement, runs G and F as Tustin's maps G_d and F_d (the
export's, :func:`qftopt.lti.discrete.discretize`, prewarped as the problem says), and writes the controller's
output one sample later (the computation delay) to a zero-order hold. Two facts make this the continuous
machinery with two changes, so that every consumer gets the sampled loop from here:

* Tustin's map is exact on the unit circle: G_d(exp(jwT)) = G(j c tan(wT/2)), c = 2/T or the prewarped
  constant (:func:`tustin_argument`): the NLP keeps the continuous G, evaluated at warped frequencies.
* The hold and the delay multiply the controller's output by Z(w) = exp(-jwT) (1 - exp(-jwT))/(jwT)
  (:func:`hold`), the fundamental of the held, delayed staircase (the first term of the sampled-data loop's
  aliasing sum, exact for a plant that rejects the sampling's images). The spec functions then read, with
  G replaced by G_d Z: L = G_d Z P H, T = F_d G_d Z P/(1 + L), P/(1 + L), and G_d Z/(1 + L) the actuator's
  signal. The check grid ends at the Nyquist frequency pi/T (:mod:`qftopt.problem.loader`).

Closed-loop stability is decided exactly, not by that approximation: the plant and sensor are discretised with
the zero-order hold (from scaled, balanced realisations, :func:`qftopt.qft.envelopes.state_space`: the pump's
coefficients span 1e-22..1), the delay is one state, G_d is the cascade of the export's second-order sections,
and the loop's poles z are the eigenvalues of its state matrix (:func:`loop_matrix`). They are reported as
s = ln(z)/T, so that the certificate's rule Re s <= -min_decay is |z| <= exp(-min_decay T), and a discrete
pole near the unit circle at angle theta is a resonance near theta/T rad/s.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..lti.discrete import discretize, tustin_constant
from ..lti.tf import TF
from ..problem.cplx import Pair, _cos, _sin, _tan
from ..problem.model import Problem, Sampling
from . import envelopes as env
from . import family as fam


def warp(w, sampling: Sampling):
    """The continuous frequency c tan(wT/2) at which G equals G_d(exp(jwT)) (NumPy or CasADi; 0 <= w <= pi/T)."""
    return tustin_constant(sampling.ts, sampling.prewarp) * _tan(w * (0.5 * sampling.ts))


def tustin_argument(s, sampling: Sampling):
    """``s = jw`` (a NumPy array or a :class:`Pair`) -> ``j c tan(wT/2)``, the argument of the continuous G."""
    if isinstance(s, Pair):
        return Pair(0.0, warp(s.im, sampling))
    return 1j * warp(np.imag(s), sampling)


def hold(s, sampling: Sampling):
    """Z(w) = exp(-jwT)(1 - exp(-jwT))/(jwT) at ``s = jw``: |sin(wT/2)/(wT/2)| at phase -3wT/2 (w < 2 pi/T)."""
    w = s.im if isinstance(s, Pair) else np.imag(s)
    x = w * (0.5 * sampling.ts)
    mag = _sin(x) / x
    phase = -3.0 * x
    if isinstance(s, Pair):
        return Pair(mag * _cos(phase), mag * _sin(phase))
    return mag * np.exp(1j * phase)


def hold_phase(w, sampling: Sampling):
    """The phase of :func:`hold`, rad, continuous in w."""
    return -1.5 * sampling.ts * w


def running(tf: TF, sampling: Sampling | None) -> Callable[[np.ndarray], np.ndarray]:
    """w (rad/s) -> the block's response as it runs: G_d(exp(jwT)) Z(w) (Z only with ``sampling.hold``), or the
    continuous G(jw) without sampling."""
    if sampling is None:
        return tf.freqresp
    sampled = discretize(tf, sampling.ts, prewarp=sampling.prewarp)

    def response(w):
        g = sampled.freqresp(w)
        return g * hold(1j * np.asarray(w, dtype=float), sampling) if sampling.hold else g

    return response


@dataclass(frozen=True)
class Running:
    """A block as it runs (:func:`running`) behind the ``freqresp(w)`` of a :class:`TF`, for code that takes blocks
    (the figures draw the loop that the certificate checks)."""

    tf: TF
    sampling: Sampling | None

    def freqresp(self, w) -> np.ndarray:
        return running(self.tf, self.sampling)(w)


def blocks(problem: Problem, design) -> tuple[Running, Running]:
    """The controller and the prefilter as they run in ``problem``'s loop, each with its own sampling (the
    prefilter's has no hold: the controller's output is what the hold and the delay act on)."""
    return Running(design.controller, problem.controller.sampling), Running(design.prefilter, problem.prefilter.sampling)


def responses(problem: Problem, design) -> tuple[Callable, Callable]:
    """The controller's and the prefilter's responses (callables of w, rad/s) as they run in ``problem``'s loop."""
    g, f = blocks(problem, design)
    return g.freqresp, f.freqresp


def _sections(tf: TF) -> env.StateSpace:
    """The cascade of ``tf``'s second-order sections (transposed direct form II, as the export runs them) as one
    discrete state space x[k+1] = A x + B u, y = C x + D u, batch of one."""
    a, b, c, d = np.zeros((0, 0)), np.zeros(0), np.zeros(0), 1.0
    for b0, b1, b2, _, a1, a2 in tf.sos():
        ai, bi, ci = np.array([[-a1, 1.0], [-a2, 0.0]]), np.array([b1 - a1 * b0, b2 - a2 * b0]), np.array([1.0, 0.0])
        n = a.shape[0]
        a = np.block([[a, np.zeros((n, 2))], [np.outer(bi, c), ai]])
        b, c, d = np.concatenate([b, bi * d]), np.concatenate([b0 * c, ci]), b0 * d
    return env.StateSpace(a[None], b[None], c[None], np.array([d]))


def _series(p: env.StateSpace, h: env.StateSpace) -> tuple[env.StateSpace, np.ndarray, np.ndarray]:
    """P then H as one system with input u and output H P u; also P's output row (C_y, D_y) on its state."""
    rows, n_p = p.b.shape
    n_h = h.order
    hb, hc, hd = (np.broadcast_to(x, (rows, *x.shape[1:])) for x in (h.b, h.c, h.d))
    a = np.zeros((rows, n_p + n_h, n_p + n_h))
    a[:, :n_p, :n_p] = p.a
    a[:, n_p:, n_p:] = np.broadcast_to(h.a, (rows, n_h, n_h))
    a[:, n_p:, :n_p] = hb[:, :, None] * p.c[:, None, :]
    b = np.concatenate([p.b, hb * p.d[:, None]], axis=1)
    c = np.concatenate([hd[:, None] * p.c, hc], axis=1)
    c_y = np.concatenate([p.c, np.zeros((rows, n_h))], axis=1)
    return env.StateSpace(a, b, c, hd * p.d), c_y, p.d


@dataclass(frozen=True)
class Loop:
    """The sampled loop of a batch of plants, state [x (plant and sensor), v (held input), controller states]:
    ``m`` (rows, N, N) the state matrix with r = 0; ``r`` (rows, N) where the prefilter's output enters;
    ``y`` (rows, N) the plant's output row."""

    m: np.ndarray
    r: np.ndarray
    y: np.ndarray


def loop_matrix(family: fam.PlantFamily, controller: TF, rows: np.ndarray) -> Loop:
    """The sampled loop (module docstring) of the plants ``rows``, which share a model (one state count)."""
    problem = family.problem
    ts = problem.sampling.ts
    num_p, den_p = (_trim(a) for a in family.polynomials(rows))
    h = fam.sensor_tf(problem)
    plant, c_y, d_y = _series(env.state_space(num_p, den_p), env.state_space(h.num.reshape(1, -1)[:, ::-1], h.den.reshape(1, -1)[:, ::-1]))
    phi = plant.zoh(ts)
    n = plant.order
    g = _sections(discretize(controller, ts, prewarp=problem.sampling.prewarp))
    ng = g.order
    k = rows.size
    size = n + 1 + ng
    m = np.zeros((k, size, size))
    m[:, :n, :n], m[:, :n, n] = phi[:, :n, :n], phi[:, :n, n]
    meas = np.concatenate([plant.c, plant.d[:, None]], axis=1)  # measurement row on [x, v]
    m[:, n, : n + 1] = -g.d[0] * meas  # v[k+1] = u[k] = C_g x_g + D_g (r - measurement)
    m[:, n, n + 1 :] = g.c[0]
    m[:, n + 1 :, : n + 1] = -g.b[0][None, :, None] * meas[:, None, :]
    m[:, n + 1 :, n + 1 :] = g.a[0]
    r = np.zeros((k, size))
    r[:, n], r[:, n + 1 :] = g.d[0], g.b[0]
    y = np.zeros((k, size))
    y[:, :n], y[:, n] = c_y, d_y
    return Loop(m, r, y)


def _trim(desc: np.ndarray) -> np.ndarray:
    """Drop leading (highest-power) columns that are zero in every row."""
    nz = np.nonzero(np.any(desc != 0, axis=0))[0]
    return desc[:, nz[0] :] if nz.size else desc[:, -1:]


def _by_model(family: fam.PlantFamily, rows: np.ndarray):
    for k in range(len(family.problem.plants)):
        sel = np.nonzero(family.model[rows] == k)[0]
        if sel.size:
            yield sel


def closed_loop_poles(family: fam.PlantFamily, controller: TF, rows: np.ndarray | None = None) -> np.ndarray:
    """The sampled loop's poles z of each row as s = ln(z)/T, shape (n_rows, N), nan-padded (-inf real part for z = 0).

    A plant must be rational (the loader rejects a delay plant with a sample time).
    """
    rows = np.arange(family.size) if rows is None else np.asarray(rows)
    ts = family.problem.sampling.ts
    parts = []
    for sel in _by_model(family, rows):
        z = np.linalg.eigvals(loop_matrix(family, controller, rows[sel]).m)
        with np.errstate(divide="ignore"):  # z = 0 (a deadbeat state): real part -inf
            parts.append((sel, np.log(np.abs(z)) / ts + 1j * (np.angle(z) / ts)))
    out = np.full((rows.size, max([p.shape[1] for _, p in parts], default=0)), np.nan, dtype=complex)
    for sel, p in parts:
        out[sel, : p.shape[1]] = p
    return out


def family_steps(family: fam.PlantFamily, design, steps: list[tuple[int, int]]) -> np.ndarray:
    """The plant output at the sample times of the sampled loop for a unit step of the reference, every row.

    ``steps`` lists segments (count, stride): ``count`` samples ``stride`` sample times apart, one after the
    other from t = 0 (a coarse tail after a fine start). The prefilter runs as F_d. Shape (n_plants, sum count).
    """
    problem = family.problem
    f = _sections(discretize(design.prefilter, problem.sampling.ts, prewarp=problem.sampling.prewarp))
    n_t = sum(c for c, _ in steps)
    out = np.empty((family.size, n_t))
    rows = np.arange(family.size)
    for sel in _by_model(family, rows):
        lp = loop_matrix(family, design.controller, rows[sel])
        k, size = lp.r.shape
        nf = f.order
        phi = np.zeros((k, size + nf + 1, size + nf + 1))  # [loop, prefilter, 1]: the reference is a held 1
        phi[:, :size, :size] = lp.m
        phi[:, :size, size : size + nf] = lp.r[:, :, None] * f.c[0][None, None, :]
        phi[:, :size, -1] = lp.r * f.d[0]
        phi[:, size : size + nf, size : size + nf] = f.a[0]
        phi[:, size : size + nf, -1] = f.b[0]
        phi[:, -1, -1] = 1.0
        x = np.zeros((k, size + nf + 1))
        x[:, -1] = 1.0
        out_row = np.concatenate([lp.y, np.zeros((k, nf + 1))], axis=1)
        at = 0
        for count, stride in steps:
            y, x = env.propagate(env.matrix_power(phi, stride) if stride > 1 else phi, out_row, x, count)
            out[rows[sel], at : at + count] = y
            at += count
    return out
