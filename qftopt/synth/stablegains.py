"""The gains at which a shape's nominal loops are unstable, for the global stage.

For open-loop-stable loops with at most one integrator (the crossing rule of :mod:`.nyquist`), the
directed crossings of -180 degrees decide: each is left of -1 once g |L1| > 1. For other loops (open-loop
unstable plants, two integrators), a closed-loop pole can cross the imaginary axis only where g L1 = -1,
i.e. at the gains 1/|L1| of the -180 degree crossings (and of the loop's ends); stability is constant
between two of them, so one pole test per segment (batched companion eigenvalues) decides.
"""

from __future__ import annotations

import numpy as np

from ..problem.model import Problem
from ..problem.poly import padd, pmul, scaled_roots, to_descending
from ..qft import family as fam
from . import nyquist
from .frequencies import subset
from .stagework import StageWork
from .structure import Block, Layout

MIN_WIDTH_DB = 0.2  # dB: narrower gain intervals (and segments) are ignored
SEGMENT_CHUNK = 128  # shapes per block of the segment pole test
SHAPE_CHUNK = 256  # shapes per block of the whole computation (the 4096 shapes' loops at 600 frequencies
# would take 0.3 GB of temporaries at once)
ALL_ROWS = 100  # without the crossing rule, families up to this size have every loop pole-tested per segment
NYQUIST_POINTS = 600  # log-spaced frequencies over the check range for the crossing count


def unstable_gains(problem: Problem, layout: Layout, design_family: fam.PlantFamily, X: np.ndarray,
                   work: StageWork | None = None):
    """Gains (dB) that make the nominal loop of some model unstable, per shape.

    Where the crossing rule of :mod:`.nyquist` applies, the crossing count decides. Elsewhere
    (open-loop unstable plants, two or more integrators) the gains at which a closed-loop pole can
    cross the imaginary axis are those where L1 is real and negative, 1/|L1| at its -180 degree
    crossings: between two of them stability cannot change, so one pole test per segment decides
    it. None for delay plants (no poles to test); the walk then leaves stability to the NLP's screen.
    ``work``: the stage's pool (its data hold ``problem``, ``layout`` and ``design_family``), for the blocks.
    """
    blocks = [X[s : s + SHAPE_CHUNK] for s in range(0, max(X.shape[0], 1), SHAPE_CHUNK)]  # bound the temporaries
    if work is None:
        parts = [_unstable(problem, layout, design_family, b) for b in blocks]
    else:
        parts = work.map(unstable_task, blocks)
    if any(p is None for p in parts):
        return None
    width = max(max(p[0].shape[1] for p in parts), 1)
    pad = lambda a: np.pad(a, ((0, 0), (0, width - a.shape[1])), constant_values=np.nan)
    return np.concatenate([pad(p[0]) for p in parts]), np.concatenate([pad(p[1]) for p in parts])


def unstable_task(d: dict, X: np.ndarray):
    """:func:`unstable_gains` of one block of shapes, a task of :class:`.stagework.StageWork`."""
    return _unstable(d["problem"], d["layout"], d["family"], X)


def _unstable(problem: Problem, layout: Layout, design_family: fam.PlantFamily, X: np.ndarray):
    """:func:`unstable_gains` of one block of shapes."""
    block = layout.controller
    wc = np.asarray(problem.grid.check, dtype=float)
    rows = design_family.nominal_rows
    sub = subset(design_family, rows)
    applies = nyquist.applies(sub, block.structure.integrators, wc[0])
    if not applies and design_family.size <= ALL_ROWS:  # small families: test every plant's loop
        sub = subset(design_family, np.arange(design_family.size))
    w = np.geomspace(wc[0], wc[-1], NYQUIST_POINTS)
    PH = sub.response(w) * problem.sensor_response(w)[None, :]
    g_phase = np.degrees(block.phase(X.T[:, :, None], w))
    g_mag = 20 * np.log10(np.abs(block.evaluate(X.T[:, :, None], 1j * w)))
    loops = [(g_phase + ph[None, :], g_mag + mag[None, :])
             for ph, mag in zip(np.degrees(np.unwrap(np.angle(PH), axis=1)), 20 * np.log10(np.abs(PH)))]
    if applies:
        parts = [nyquist.forbidden_gains(ph, mag) for ph, mag in loops]
        return np.concatenate([p[0] for p in parts], axis=1), np.concatenate([p[1] for p in parts], axis=1)
    try:
        num_p, den_p = sub.polynomials()
    except fam.NotRational:
        return None
    # crossings inside the grid, and each loop's ends (a loop that starts on the negative real axis)
    edges = np.concatenate([nyquist.crossing_gains(ph, mag) for ph, mag in loops]
                           + [-mag[:, [0, -1]] for _, mag in loops], axis=1)
    edges = np.sort(edges, axis=1)
    with np.errstate(invalid="ignore"):  # inf - inf between padding entries
        close = np.diff(edges, axis=1, prepend=-np.inf) < MIN_WIDTH_DB  # a segment this narrow is never used
    edges = np.sort(np.where(close, np.inf, edges), axis=1)
    edges = edges[:, : max(int(np.max(np.sum(np.isfinite(edges), axis=1), initial=0)), 1)]
    return _segments_unstable(problem, block, X, edges, num_p, den_p)


def _segments_unstable(problem: Problem, block: Block, X: np.ndarray, edges: np.ndarray, num_p: np.ndarray,
                       den_p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forbidden (unstable) gain segments (dB) between sorted ``edges`` (n, m), inf-padded, by one pole test
    of every nominal loop per segment (batched companion eigenvalues)."""
    if X.shape[0] == 0:  # no shape to test (a reduced structure's stage where none clears the bounds)
        return np.full((0, edges.shape[1] + 1), np.nan), np.full((0, edges.shape[1] + 1), np.nan)
    finite = np.isfinite(edges)
    lo_seg = np.concatenate([np.full((edges.shape[0], 1), -np.inf), edges], axis=1)
    hi_seg = np.concatenate([edges, np.full((edges.shape[0], 1), np.inf)], axis=1)
    first = np.where(finite[:, :1], edges[:, :1], 0.0)
    last = np.max(np.where(finite, edges, -np.inf), axis=1, initial=-np.inf)[:, None]
    test = np.where(np.isinf(lo_seg), first - 6.0, np.where(np.isinf(hi_seg), np.maximum(last, lo_seg) + 6.0,
                                                            0.5 * (lo_seg + hi_seg)))
    test = np.where(np.isinf(lo_seg) | np.isfinite(hi_seg) | np.isfinite(lo_seg), test, np.nan)
    asc = lambda a: np.asarray(a, float)[..., ::-1]
    h = fam.sensor_tf(problem)
    nph = pmul(asc(num_p), h.num[None, :])  # (rows, .) ascending
    dph = pmul(asc(den_p), h.den[None, :])
    tfs = [block.to_tf(x) for x in X]
    width_n = max(t.num.size for t in tfs)
    width_d = max(t.den.size for t in tfs)
    ng = np.stack([np.pad(asc(t.num), (0, width_n - t.num.size)) for t in tfs])
    dg = np.stack([np.pad(asc(t.den), (0, width_d - t.den.size)) for t in tfs])
    maxre = np.empty(test.shape)
    for s in range(0, X.shape[0], SEGMENT_CHUNK):  # blocks of shapes bound the memory of the batched roots
        sl = slice(s, s + SEGMENT_CHUNK)
        A = pmul(dg[sl, None, None, :], dph[None, :, None, :])  # (shapes, rows, 1, .)
        B = pmul(ng[sl, None, None, :], nph[None, :, None, :])
        c = 10.0 ** (np.nan_to_num(test[sl], nan=0.0) / 20.0)[:, None, :, None]
        char = padd(np.broadcast_to(A, (A.shape[0], A.shape[1], test.shape[1], A.shape[3])), c * B)
        roots = scaled_roots(to_descending(char.reshape(-1, char.shape[-1])))
        maxre[sl] = np.nanmax(roots.real, axis=1).reshape(char.shape[:3]).max(axis=1)
    bad = ~(maxre <= -problem.grid.min_decay) & ~np.isnan(test) & (hi_seg > lo_seg)
    return np.where(bad, lo_seg, np.nan), np.where(bad, hi_seg, np.nan)
