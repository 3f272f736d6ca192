"""Controller shapes for the global stage: quasi-random draws over a structure's search box, and perturbations.

A shape is a controller vector with log gain 0. Corner frequencies are drawn log-uniformly over the
search box within a decade of the design band, dampings uniformly over their box, corners sorted within
each group (a symmetry). A quarter of the real corners sit at the top edge of the box, where they are
effectively absent, so the shapes of every smaller structure are drawn too: a richer structure is never
searched with fewer shapes than the one it contains.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import qmc

from .structure import Block

PIN = 0.25  # probability that a real corner is pinned at the box's top edge


def draw_shapes(block: Block, band: tuple[float, float], n_log2: int, seed: int) -> np.ndarray:
    """Quasi-random shapes of ``block`` with log gain 0, shape (2**n_log2, block.size).

    Corner frequencies are log-uniform over the box within a decade of ``band`` (rad/s).
    """
    st = block.structure
    lo = max(np.log(st.box[0]), np.log(band[0] / 10))
    hi = min(np.log(st.box[1]), np.log(band[1] * 10))
    if lo >= hi:
        lo, hi = np.log(st.box[0]), np.log(st.box[1])
    dims = st.real_zeros + st.real_poles + 2 * (st.complex_zeros + st.complex_poles)
    n = 2**n_log2 if dims else 1  # a pure gain (with integrators) has one shape
    u = qmc.Sobol(max(dims, 1), scramble=True, seed=seed).random_base2(n_log2)[:n, :dims]
    rng = np.random.default_rng(seed)
    X = np.zeros((n, block.size))
    col, k = int(block.free_gain), 0
    for count in (st.real_zeros, st.real_poles):
        v = lo + (hi - lo) * u[:, k : k + count]
        v = np.where(rng.random(v.shape) < PIN, np.log(st.box[1]), v)
        X[:, col : col + count] = np.sort(v, axis=1)
        col, k = col + count, k + count
    d0, d1 = st.damping
    for _ in range(st.complex_zeros + st.complex_poles):
        X[:, col] = lo + (hi - lo) * u[:, k]
        X[:, col + 1] = d0 + (d1 - d0) * u[:, k + 1]
        col, k = col + 2, k + 2
    return X


def perturb(block: Block, elite: np.ndarray, sigma: float, n: int, rng: np.random.Generator,
             lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``n`` perturbations of each elite shape: log corners by N(0, sigma), dampings by N(0, sigma/4), in the
    box, corners sorted within their group; log gain 0."""
    sl = block.slices()
    Y = np.repeat(elite, n, axis=0)
    damp = np.zeros(block.size, bool)
    for name in ("czeros", "cpoles"):
        damp[sl[name].start + 1 : sl[name].stop : 2] = True
    Y = Y + rng.normal(0.0, 1.0, Y.shape) * np.where(damp, sigma / 4, sigma)
    Y = np.clip(Y, lo, hi)
    Y[:, 0] = 0.0
    for name in ("zeros", "poles"):
        Y[:, sl[name]] = np.sort(Y[:, sl[name]], axis=1)
    return Y
