"""The gains at which a shape's nominal loops are unstable, for the global stage.

For open-loop-stable loops with at most one integrator (the crossing rule of :mod:`.nyquist`), the
directed crossings of -180 degrees decide: each is left of -1 once g |L1| > 1. For other loops (open-loop
unstable plants, two integrators), a closed-loop pole of g L1 can cross the line Re s = -min_decay only at
a gain g = -1/L1(s) where L1(s) is real and negative on that line. Those points are found exactly, as the
real roots of a polynomial (a frequency grid misses the crossings of a lightly damped mode), for each
loop alone; stability is constant between two of its gains, so one pole test per segment (batched
companion eigenvalues) decides. Only segments that meet a gain interval the other specs allow are tested.
"""

from __future__ import annotations

import math

import numpy as np

from ..problem.model import Problem
from ..problem.poly import padd, pmul, scaled_roots, to_descending
from ..qft import family as fam
from . import nyquist
from .frequencies import subset
from .stagework import StageWork
from .structure import Block, Layout

MIN_WIDTH_DB = 0.2  # dB: narrower gain intervals (and segments) are ignored
SEGMENT_BLOCK = 8192  # (loop, segment) pole tests per batched eigenvalue call: bounds its memory
SHAPE_CHUNK = 256  # shapes per block of the whole computation (the 4096 shapes' loops at 600 frequencies
# would take 0.3 GB of temporaries at once)
ALL_ROWS = 100  # without the crossing rule, families up to this size have every loop pole-tested per segment
NYQUIST_POINTS = 600  # log-spaced frequencies over the check range for the crossing count


def unstable_gains(problem: Problem, layout: Layout, design_family: fam.PlantFamily, X: np.ndarray,
                   work: StageWork | None = None, allowed: tuple[np.ndarray, np.ndarray] | None = None):
    """Gains (dB) that make the nominal loop of some model unstable, per shape.

    Where the crossing rule of :mod:`.nyquist` applies, the crossing count decides. Elsewhere
    (open-loop unstable plants, two or more integrators) the gains at which a closed-loop pole can
    cross the imaginary axis are those where L1 is real and negative, 1/|L1| at its -180 degree
    crossings: between two of them stability cannot change, so one pole test per segment decides
    it. None for delay plants (no poles to test); the walk then leaves stability to the NLP's screen.
    ``work``: the stage's pool (its data hold ``problem``, ``layout`` and ``design_family``), for the blocks.
    ``allowed``: the gain intervals (dB, (n, m) each, nan-padded) that the other specs leave to each shape; a
    segment outside all of them is not tested (a gain there is forbidden anyway), and is reported stable.
    """
    if allowed is None:
        allowed = (np.full((X.shape[0], 1), -np.inf), np.full((X.shape[0], 1), np.inf))
    blocks = [(X[s : s + SHAPE_CHUNK], allowed[0][s : s + SHAPE_CHUNK], allowed[1][s : s + SHAPE_CHUNK])
              for s in range(0, max(X.shape[0], 1), SHAPE_CHUNK)]  # bound the temporaries
    if work is None:
        parts = [_unstable(problem, layout, design_family, *b) for b in blocks]
    else:
        parts = work.map(unstable_task, blocks)
    if any(p is None for p in parts):
        return None
    width = max(max(p[0].shape[1] for p in parts), 1)
    pad = lambda a: np.pad(a, ((0, 0), (0, width - a.shape[1])), constant_values=np.nan)
    return np.concatenate([pad(p[0]) for p in parts]), np.concatenate([pad(p[1]) for p in parts])


def unstable_task(d: dict, block: tuple[np.ndarray, np.ndarray, np.ndarray]):
    """:func:`unstable_gains` of one block of shapes (shapes, allowed lo, allowed hi), a task of
    :class:`.stagework.StageWork`."""
    return _unstable(d["problem"], d["layout"], d["family"], *block)


def _unstable(problem: Problem, layout: Layout, design_family: fam.PlantFamily, X: np.ndarray,
              allowed_lo: np.ndarray, allowed_hi: np.ndarray):
    """:func:`unstable_gains` of one block of shapes."""
    block = layout.controller
    wc = np.asarray(problem.grid.check, dtype=float)
    rows = design_family.nominal_rows
    sub = subset(design_family, rows)
    applies = nyquist.applies(sub, block.structure.integrators, wc[0])
    if not applies and design_family.size <= ALL_ROWS:  # small families: test every plant's loop
        sub = subset(design_family, np.arange(design_family.size))
    if applies:
        w = np.geomspace(wc[0], wc[-1], NYQUIST_POINTS)
        PH = sub.response(w) * problem.sensor_response(w)[None, :]
        g_phase = np.degrees(block.phase(X.T[:, :, None], w))
        g_mag = 20 * np.log10(np.abs(block.evaluate(X.T[:, :, None], 1j * w)))
        parts = [nyquist.forbidden_gains(g_phase + ph[None, :], g_mag + mag[None, :])
                 for ph, mag in zip(np.degrees(np.unwrap(np.angle(PH), axis=1)), 20 * np.log10(np.abs(PH)))]
        return np.concatenate([p[0] for p in parts], axis=1), np.concatenate([p[1] for p in parts], axis=1)
    try:
        num_p, den_p = sub.polynomials()
    except fam.NotRational:
        return None
    if X.shape[0] == 0:
        return np.full((0, 1), np.nan), np.full((0, 1), np.nan)
    # a loop changes stability only where g L1(jw) = -1: at its own real negative values, found exactly as the
    # positive roots of Im(N(jw) conj(D(jw))) (a grid would miss those of a lightly damped mode); its segments are
    # tested alone, so the pole tests grow with the loops' crossings, not with their product over the loops
    h = fam.sensor_tf(problem)
    asc = lambda a: np.asarray(a, float)[..., ::-1]
    ng, dg = _controller_coefficients(block, X)
    N = pmul(ng[:, None, :], pmul(asc(num_p), h.num[None, :])[None])  # (shapes, rows, .) ascending
    D = pmul(dg[:, None, :], pmul(asc(den_p), h.den[None, :])[None])
    # stable means every closed-loop pole left of -min_decay: the crossings of that line, s = -min_decay + jw
    edges = _exact_edges(_shift(N, problem.grid.min_decay), _shift(D, problem.grid.min_decay))
    lo, hi = _segments_unstable(problem, N, D, edges, (allowed_lo, allowed_hi))
    keep = np.any(~np.isnan(lo), axis=0)  # segments stable for every shape carry nothing
    return lo[:, keep], hi[:, keep]


def _shift(a: np.ndarray, sigma: float) -> np.ndarray:
    """Ascending coefficients of a(z - sigma), for ascending ``a`` (..., n + 1)."""
    n1 = a.shape[-1]
    M = np.zeros((n1, n1))  # b_k = sum over i >= k of a_i C(i, k) (-sigma)^(i - k)
    for i in range(n1):
        for k in range(i + 1):
            M[k, i] = math.comb(i, k) * (-sigma) ** (i - k)
    return a @ M.T


def _exact_edges(N: np.ndarray, D: np.ndarray) -> np.ndarray:
    """Sorted gains (dB, (shapes, rows, m), inf-padded) at which the loop g N/D may change stability: g =
    -1/L(jw) wherever L(jw) = N(jw)/D(jw) is real and negative, w in [0, inf] (ascending coefficient arrays
    N, D of shape (shapes, rows, .)). Edges closer than MIN_WIDTH_DB to the one below are dropped."""
    n, rows = N.shape[:2]
    # Im(N(jw) conj(D(jw))) = sum over odd m of c_m (-1)^((m-1)/2) w^m, c = N * (D with (-1)^l); / w, in u = w^2
    c = pmul(N, D * (-1.0) ** np.arange(D.shape[-1]))
    odd = c[..., 1::2] * (-1.0) ** np.arange(c[..., 1::2].shape[-1])
    flat = odd.reshape(n * rows, -1)
    flat = flat / np.maximum(np.max(np.abs(flat), axis=1, keepdims=True), np.finfo(float).tiny)
    u = scaled_roots(to_descending(flat)) if flat.shape[1] > 1 else np.full((n * rows, 0), np.nan + 0j)
    real = np.isfinite(u) & (np.abs(u.imag) <= 1e-6 * np.abs(u)) & (u.real > 0)
    jw = 1j * np.sqrt(np.where(real, u.real, 1.0)).reshape(n, rows, -1)
    powers = jw[..., None] ** np.arange(max(N.shape[-1], D.shape[-1]))
    with np.errstate(all="ignore"):
        L = (np.sum(N[:, :, None, :] * powers[..., : N.shape[-1]], axis=-1)
             / np.sum(D[:, :, None, :] * powers[..., : D.shape[-1]], axis=-1))
        at_zero = N[..., 0] / D[..., 0]  # L(0), real; inf with an integrator
        at_inf = N[..., -1] / D[..., -1] if N.shape[-1] == D.shape[-1] else np.zeros((n, rows))  # L(inf), biproper
        values = np.concatenate([np.where(real.reshape(n, rows, -1), L.real, np.nan), at_zero[..., None],
                                 at_inf[..., None]], axis=-1)
        edges = np.where(np.isfinite(values) & (values < 0), -20 * np.log10(-values), np.inf)
    edges = np.sort(edges, axis=-1)
    with np.errstate(invalid="ignore"):  # inf - inf between padding entries
        close = np.diff(edges, axis=-1, prepend=-np.inf) < MIN_WIDTH_DB  # a segment this narrow is never used
    edges = np.sort(np.where(close, np.inf, edges), axis=-1)
    return edges[..., : max(int(np.max(np.sum(np.isfinite(edges), axis=-1), initial=0)), 1)]


def _controller_coefficients(block: Block, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Numerators and denominators (ascending, (n, .)) of the shapes ``X``' controllers: :meth:`.Block.roots`
    and the gain, multiplied out for all shapes at once."""
    n = X.shape[0]

    def multiply_out(r: np.ndarray) -> np.ndarray:  # prod (s - r_j), ascending
        c = np.ones((n, 1), complex)
        for j in range(r.shape[1]):
            c = np.pad(c * -r[:, j : j + 1], ((0, 0), (0, 1))) + np.pad(c, ((0, 0), (1, 0)))
        return c.real

    zeros, poles = block.roots(X)
    return np.exp(block.log_hf_gain(X.T))[:, None] * multiply_out(zeros), multiply_out(poles)


def _segments_unstable(problem: Problem, N: np.ndarray, D: np.ndarray, edges: np.ndarray,
                       allowed: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Forbidden (unstable) gain segments (dB, (shapes, rows (m + 1)), nan-padded) of the loops N/D (ascending,
    (shapes, rows, .)) between their sorted ``edges`` (shapes, rows, m), inf-padded, by one pole test per segment
    that meets an ``allowed`` interval of its shape (batched companion eigenvalues of D + g N)."""
    finite = np.isfinite(edges)
    pad = np.full(edges.shape[:2] + (1,), np.inf)
    lo_seg = np.concatenate([-pad, edges], axis=-1)
    hi_seg = np.concatenate([edges, pad], axis=-1)
    first = np.where(finite[..., :1], edges[..., :1], 0.0)
    last = np.max(np.where(finite, edges, -np.inf), axis=-1, initial=-np.inf)[..., None]
    with np.errstate(invalid="ignore"):  # -inf + inf: the one segment of a loop without edges
        test = np.where(np.isinf(lo_seg), first - 6.0,
                        np.where(np.isinf(hi_seg), np.maximum(last, lo_seg) + 6.0, 0.5 * (lo_seg + hi_seg)))
    a_lo, a_hi = allowed
    with np.errstate(invalid="ignore"):  # nan padding compares False
        meets = np.any((lo_seg[..., None] < a_hi[:, None, None, :]) & (a_lo[:, None, None, :] < hi_seg[..., None]),
                       axis=-1)
    shape, row, seg = np.nonzero(meets & (hi_seg > lo_seg))  # padding segments are empty
    maxre = np.full(test.shape, -np.inf)
    step = SEGMENT_BLOCK
    for s in range(0, shape.size, step):
        i, r, k = shape[s : s + step], row[s : s + step], seg[s : s + step]
        char = padd(D[i, r], 10.0 ** (test[i, r, k] / 20.0)[:, None] * N[i, r])
        maxre[i, r, k] = np.nanmax(scaled_roots(to_descending(char)).real, axis=1)
    bad = ~(maxre <= -problem.grid.min_decay)
    n = edges.shape[0]
    return np.where(bad, lo_seg, np.nan).reshape(n, -1), np.where(bad, hi_seg, np.nan).reshape(n, -1)
