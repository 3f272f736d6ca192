"""Bounded local maximisation of many starts at once: a projected Newton ascent in lockstep.

The box search (:mod:`qftopt.verify.boxsearch`) starts a local search from every local maximum of the grid, on
each face and at each band edge: tens to hundreds of searches of a vectorised function whose cost is mostly
the fixed cost of one call (the expression trees over however many points). So every start moves in
lockstep, and an iteration is two calls, whatever the number of starts:

1. the value, the central-difference gradient and the finite-difference Hessian of every active start;
2. the trials: along the Newton direction of each start (its Hessian made negative definite by the absolute
   values of its eigenvalues, the "saddle-free" modification, on the coordinates not held at a bound) and
   along its gradient, each at a ladder of steps (1, 1/10, ...); the longest step along Newton, else along the
   gradient, that passes the Armijo test is taken.

A start stops when no trial improves it, or when its improvement falls below a relative FTOL. Newton's
quadratic convergence near a maximum keeps the iterations few (SLSQP, one start at a time, took as many
calls for the pump as the whole batch takes iterations).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

STEP = 1e-6  # gradient step (the coordinates are unit box coordinates and ln w)
CURVE = 1e-4  # Hessian step: its truncation error ~CURVE^2, its rounding ~eps/CURVE^2, both ~1e-8
MAX_ITER = 60
FTOL = 1e-14  # relative improvement below which a start has converged
ARMIJO = 1e-4
SHRINK = 0.1  # the ladder of trial steps: 1, 1/10, ...
TRIALS = 10
FIRST_MOVE = 0.1  # the gradient ladder's longest step moves no coordinate by more than this


def _derivatives(f: Callable[[np.ndarray], np.ndarray], z: np.ndarray, lb: np.ndarray,
                 ub: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """f, its gradient (central differences, one-sided at a bound, 0 where lb = ub) and its Hessian (central
    differences at the point moved CURVE inside the bounds) at the rows of z (m, n), in one call of f."""
    m, n = z.shape
    up, dn = np.minimum(z + STEP, ub), np.maximum(z - STEP, lb)
    room = (ub - lb) > 2 * CURVE
    c = np.where(room, np.clip(z, lb + CURVE, ub - CURVE), z)
    i, j = np.triu_indices(n, 1)
    e = np.eye(n) * CURVE
    pts = [z[:, None, :],
           np.repeat(z[:, None, :], n, axis=1) + np.where(np.eye(n, dtype=bool), (up - z)[:, None, :], 0.0),
           np.repeat(z[:, None, :], n, axis=1) + np.where(np.eye(n, dtype=bool), (dn - z)[:, None, :], 0.0),
           c[:, None, :], c[:, None, :] + e, c[:, None, :] - e,
           c[:, None, :] + e[i] + e[j], c[:, None, :] + e[i] - e[j], c[:, None, :] - e[i] + e[j],
           c[:, None, :] - e[i] - e[j]]
    sizes = [p.shape[1] for p in pts]
    v = f(np.concatenate(pts, axis=1).reshape(-1, n)).reshape(m, -1)
    v0, vu, vd, vc, vp, vm, vpp, vpm, vmp, vmm = np.split(v, np.cumsum(sizes)[:-1], axis=1)
    width = up - dn
    g = np.divide(vu - vd, width, out=np.zeros((m, n)), where=width > 0)
    h = np.zeros((m, n, n))
    h[:, np.arange(n), np.arange(n)] = (vp + vm - 2 * vc) / CURVE**2
    off = (vpp - vpm - vmp + vmm) / (4 * CURVE**2)
    h[:, i, j] = h[:, j, i] = off
    both = room[:, :, None] & room[:, None, :]
    return v0[:, 0], g, np.where(both, h, 0.0)


def _newton(g: np.ndarray, h: np.ndarray, free: np.ndarray) -> np.ndarray:
    """The ascent direction -H'^-1 g on the free coordinates, H' = -|H| (eigenvalues by absolute value, floored)."""
    n = g.shape[1]
    mask = free[:, :, None] & free[:, None, :]
    hf = np.where(mask, h, 0.0) + np.where(np.eye(n, dtype=bool) & ~mask, 1.0, 0.0)  # held coordinates: identity
    lam, vec = np.linalg.eigh(hf)
    mag = np.abs(lam)
    mag = np.maximum(mag, 1e-10 * np.max(mag, axis=1, keepdims=True) + 1e-300)
    d = np.einsum("mij,mj->mi", vec, np.einsum("mji,mj->mi", vec, np.where(free, g, 0.0)) / mag)
    return np.where(free, d, 0.0)


def ascend(f: Callable[[np.ndarray], np.ndarray], z0: np.ndarray, lb: np.ndarray,
           ub: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Maximise ``f`` over the box [lb, ub] from every row of ``z0``.

    Parameters
    ----------
    f : (M, n) -> (M,), finite values (vectorised over points).
    z0, lb, ub : (m, n): the starts and each start's bounds (lb = ub holds a coordinate).

    Returns
    -------
    z, value : (m, n) and (m,): the end points, never worse than the starts.
    """
    z = np.clip(np.asarray(z0, dtype=float), lb, ub)
    m, n = z.shape
    value = np.full(m, -np.inf)
    active = np.ones(m, dtype=bool)
    ladder = SHRINK ** np.arange(TRIALS)
    for _ in range(MAX_ITER):
        rows = np.nonzero(active)[0]
        if rows.size == 0:
            break
        value[rows], g, h = _derivatives(f, z[rows], lb[rows], ub[rows])
        zr, lo, hi = z[rows], lb[rows], ub[rows]
        free = (hi > lo) & ~((zr <= lo) & (g < 0)) & ~((zr >= hi) & (g > 0))  # not held at a bound
        scale = np.max(np.abs(np.where(free, g, 0.0)), axis=1)
        directions = np.stack([_newton(g, h, free),
                               np.where(free, g, 0.0) * (FIRST_MOVE / np.where(scale > 0, scale, 1.0))[:, None]], 1)
        steps = directions[:, :, None, :] * ladder[None, None, :, None]  # (r, 2, TRIALS, n)
        trial = np.clip(zr[:, None, None, :] + steps, lo[:, None, None, :], hi[:, None, None, :]).reshape(
            rows.size, 2 * TRIALS, n)
        v = f(trial.reshape(-1, n)).reshape(rows.size, 2 * TRIALS)
        rise = np.sum(g[:, None, :] * (trial - zr[:, None, :]), axis=2)
        ok = (v >= value[rows, None] + ARMIJO * rise) & (v > value[rows, None])
        moved = ok.any(axis=1)
        best = np.argmax(ok, axis=1)  # the first passing trial: Newton's longest, else the gradient's longest
        pick = np.nonzero(moved)[0]
        gain = v[pick, best[pick]] - value[rows[pick]]
        z[rows[pick]], value[rows[pick]] = trial[pick, best[pick]], v[pick, best[pick]]
        active[rows[~moved]] = False
        active[rows[pick[gain <= FTOL * np.maximum(1.0, np.abs(value[rows[pick]]))]]] = False
    left = np.nonzero(~np.isfinite(value))[0]
    if left.size:
        value[left] = f(z[left])
    return z, value
