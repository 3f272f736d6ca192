"""Where the box search starts: every local maximum of a spec's excess over the grid, per model.

The grid is the plants of a family (rows) x a frequency grid. The frequency grid is cut into regions
(REGION_DECADES wide on a log scale; every spec's first and last in-band frequency, and the grid's ends, are
regions of their own), and each plant's excess is reduced to its largest value per region by the one dense
evaluator (:func:`qftopt.qft.dense.spec_rows` with ``regions``). A (plant, region) pair starts a search when no
neighbour beats it: no plant of the same model within NEIGHBOUR grid spacings in the unit parameter box, at
the same or an adjacent region, has a larger excess (ties go to the earlier pair). This is the single-linkage
rule of multistart global optimisation (Rinnooy Kan and Timmer, Math. Programming 39, 1987) applied to the
grid, so the number of searches follows the number of distinct local maxima, and a maximum far from the
grid's worst (at the other end of a band, in another corner of the box) has a search of its own.

The same rule on each face of the domain (the plants on a face of the parameter box with neighbours on that
face; or a band edge, the spec's min or max frequency, with the values there) gives the face starts, which
are searched on their face: a maximum on a face need not be a local maximum of the whole grid, and a search
from inside the box need not reach the face.
"""

from __future__ import annotations

import numpy as np

from ..problem.model import Problem
from ..qft.specs import applies

REGION_DECADES = 0.25  # width of a frequency region
NEIGHBOUR = 1.5  # grid spacings: the plants within this distance of a plant are its neighbours (axes and diagonals)
BLOCK = 1 << 22  # ranks gathered per block of the neighbour test (16 MB of temporaries)
BRUTE = 4096  # up to this many points, distances are taken all pairs in NumPy: scipy.spatial's import costs more


def regions(problem: Problem, w: np.ndarray) -> np.ndarray:
    """The first index into ``w`` (rad/s, increasing) of each frequency region, increasing from 0."""
    w = np.asarray(w, dtype=float)
    lw = np.log10(w)
    bins = np.floor((lw - lw[0]) / REGION_DECADES).astype(int)
    first = {0, *(np.nonzero(np.diff(bins))[0] + 1).tolist()}
    for j in {0, w.size - 1, *(e for spec in problem.specs for e in band_columns(spec, w))}:
        first |= {j, j + 1}  # a column of its own
    return np.array(sorted(j for j in first if j < w.size), dtype=int)


def band_columns(spec, w: np.ndarray) -> tuple[int, ...]:
    """The first and last index into ``w`` inside the spec's band; () when the band misses ``w``."""
    j = np.nonzero(applies(spec, w))[0]
    return (int(j[0]), int(j[-1])) if j.size else ()


def spacing(u: np.ndarray) -> float:
    """The grid spacing of the points ``u`` (n, d): the median distance of a point to its nearest other point."""
    if u.shape[0] < 2 or u.shape[1] == 0:
        return 0.0
    if u.shape[0] > BRUTE:
        from scipy.spatial import cKDTree

        d, _ = cKDTree(u).query(u, k=2)
        return float(np.median(d[:, 1]))
    nearest = np.empty(u.shape[0])
    for a, d2 in _distances(u):
        d2[np.arange(d2.shape[0]), a + np.arange(d2.shape[0])] = np.inf
        nearest[a : a + d2.shape[0]] = d2.min(axis=1)
    return float(np.median(np.sqrt(nearest)))


def neighbours(u: np.ndarray, radius: float) -> np.ndarray:
    """(n, k) int: for each point of ``u`` (n, d), the points within ``radius`` (itself included), padded with itself."""
    n = u.shape[0]
    if u.shape[1] == 0 or n < 2 or radius <= 0:
        return np.arange(n)[:, None]
    if n > BRUTE:
        from scipy.spatial import cKDTree

        near = cKDTree(u).query_ball_point(u, radius)
        k = max(len(p) for p in near)
        return np.array([p + [i] * (k - len(p)) for i, p in enumerate(near)], dtype=int)
    pairs = [(a + r, c) for a, d2 in _distances(u) for r, c in [np.nonzero(d2 <= radius * radius)]]
    rows, cols = np.concatenate([r for r, _ in pairs]), np.concatenate([c for _, c in pairs])  # rows ascending
    counts = np.bincount(rows, minlength=n)
    table = np.repeat(np.arange(n)[:, None], counts.max(), axis=1)
    table[rows, np.arange(rows.size) - np.repeat(np.cumsum(counts) - counts, counts)] = cols
    return table


def _distances(u: np.ndarray):
    """(first row, squared distances (rows, n)) of the points ``u`` (n, d) to all of them, block by block.

    |a - b|^2 = |a|^2 + |b|^2 - 2 a.b (a matrix product), rounded to within 1e-15 of the differences' sum for unit
    coordinates: a neighbour within a few rounding errors of the radius is the only one that can differ from a tree's.
    """
    n = u.shape[0]
    sq = np.sum(u * u, axis=1)
    step = max(1, BLOCK // n)
    for a in range(0, n, step):
        yield a, np.maximum(sq[a : a + step, None] + sq[None, :] - 2.0 * (u[a : a + step] @ u.T), 0.0)


def on_face(nb: np.ndarray, sel: np.ndarray) -> np.ndarray:
    """The neighbour table of the points ``sel`` among themselves, indexed into ``sel``."""
    inv = np.full(nb.shape[0], -1)
    inv[sel] = np.arange(sel.size)
    out = inv[nb[sel]]
    return np.where(out < 0, np.arange(sel.size)[:, None], out)


def local_maxima(values: np.ndarray, nb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The (point, region) pairs that no neighbour beats, largest first.

    Parameters
    ----------
    values : (n, n_regions) the excess of each point per frequency region; -inf where there is none.
    nb : (n, k) the neighbours of each point (:func:`neighbours`); a pair's neighbours are its point's neighbours
        (and the point itself) at the same and the adjacent regions.

    Returns
    -------
    rows, cols : int arrays (m,) into ``values``, ordered by decreasing value.
    """
    n, q = values.shape
    if n == 0 or q == 0:
        return np.zeros(0, int), np.zeros(0, int)
    # a strict order (ties: the earlier pair first) as ranks, so that "no neighbour beats it" is "its rank is the
    # largest of its neighbourhood's"
    flat_order = np.lexsort((-np.arange(n * q), values.ravel()))
    rank = np.empty(n * q, dtype=np.int32)
    rank[flat_order] = np.arange(n * q, dtype=np.int32)
    rank = rank.reshape(n, q)
    pad = np.pad(rank, ((0, 0), (1, 1)), constant_values=-1)
    around = np.maximum(np.maximum(pad[:, :-2], pad[:, 2:]), rank)  # the same and the adjacent regions
    best = np.empty_like(rank)
    step = max(1, BLOCK // (q * nb.shape[1]))
    for a in range(0, n, step):
        best[a : a + step] = around[nb[a : a + step]].max(axis=1)
    rows, cols = np.nonzero((rank >= best) & (values > -np.inf))
    order = np.argsort(-values[rows, cols], kind="stable")
    return rows[order], cols[order]


def grid_starts(u: np.ndarray, nb: np.ndarray, values: np.ndarray, cols: np.ndarray, w: np.ndarray,
                regions: np.ndarray, edges: list[tuple[int, float]], cap: int,
                face_cap: int) -> tuple[list[tuple[np.ndarray, int | None]], int]:
    """The starts of one spec on one model's grid plants: its local maxima, those of each face of the box and
    those at each band edge.

    Parameters
    ----------
    u, nb : (n, d) the plants' unit coordinates and their neighbour table (:func:`neighbours`).
    values, cols : (n, n_regions) the spec's largest excess per frequency region and its index into ``w``.
    w, regions : the frequency grid (rad/s, increasing) and the first index of each region (:func:`regions`).
    edges : (column, frequency): the band's first and last column in ``w`` and the band edge there (rad/s).
    cap, face_cap : at most this many starts from the whole grid, and from each face or band edge (the
        largest first).

    Returns
    -------
    starts : (z, fixed) pairs: z (m, d + 1) start points in (u, ln w), searched with the coordinate ``fixed``
        held (a face's) or over the whole domain (None).
    skipped : the local maxima left without a search.
    """
    lw = np.log(w)
    out, seen, skipped = [], set(), 0

    def add(sel: np.ndarray, nbs: np.ndarray, q_of: np.ndarray, n: int, fixed: int | None, t=None) -> None:
        nonlocal skipped
        r, q = local_maxima(values[sel][:, q_of], nbs)
        r, q = sel[r], q_of[q]
        new = [i for i in range(r.size) if (r[i], q[i], fixed) not in seen and (r[i], q[i], None) not in seen]
        skipped += max(0, len(new) - n)
        new = np.array(new[:n], dtype=int)
        r, q = r[new], q[new]
        seen.update(zip(r.tolist(), q.tolist(), [fixed] * r.size))
        z_t = lw[cols[r, q]] if t is None else np.full(r.size, t)
        out.append((np.column_stack([u[r], z_t]), fixed))

    d = u.shape[1]
    every, all_q = np.arange(u.shape[0]), np.arange(regions.size)
    add(every, nb, all_q, cap, None)
    for i in range(d):
        for side in (0.0, 1.0):
            on = np.nonzero(u[:, i] == side)[0]
            add(on, on_face(nb, on), all_q, face_cap, i)
    for column, f in edges:
        q = int(np.searchsorted(regions, column, side="right")) - 1  # the edge's own region
        add(every, nb, np.array([q]), face_cap, d, np.log(f))
    return out, skipped
