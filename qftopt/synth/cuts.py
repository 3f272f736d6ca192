"""Cuts of the lower bound's relaxation: dense checks of a candidate controller on a few plants over the whole
check grid, and the rows (:mod:`.relaxation`) that exclude it where it fails.

A candidate of the relaxation (a box's centre shape at its lowest gain) that fails a spec at a check frequency
and a check plant cannot be certified, and the rows of that pair are conditions that every certified design
meets: they join the relaxation.
"""

from __future__ import annotations

import numpy as np

from ..problem.model import Problem
from ..qft import specs as sp
from ..qft.dense import needs_disturbance
from ..qft.family import PlantFamily
from ..verify.sampled import TOLERANCE
from . import relaxation as rx

CUT_FREQUENCIES = 2  # worst frequencies (local maxima of the excess) cut per spec and candidate
CUT_PLANTS = 8  # plants per magnitude cut: the worst at that frequency
CUT_PAIRS = 3  # plants of largest and of smallest |T| whose ordered pairs make a spread cut
MAX_CUTS_AT = 8  # cuts at one frequency, at most


class Cuts:
    """Dense checks of a candidate controller on a few plants over the whole check grid, and the rows (cuts)
    that exclude it where it fails: a candidate of the relaxation that fails a spec at a check frequency and a
    check plant cannot be certified, and the rows of that pair join the relaxation.

    Parameters
    ----------
    rows : the check family's rows screened (each a plant the certificate checks).
    """

    def __init__(self, problem: Problem, family: PlantFamily, rows: np.ndarray):
        self.problem = problem
        self.w = np.asarray(problem.grid.check, dtype=float)
        with np.errstate(all="ignore"):
            self.P = family.response(self.w, rows=rows)
            self.Pd = family.response(self.w, "disturbance", rows=rows) if needs_disturbance(problem) else None
        self.H = problem.sensor_response(self.w)
        self.f_range = rx.prefilter_range(problem, self.w)
        self.ok = np.all(np.isfinite(self.P), axis=0)
        if self.Pd is not None:
            self.ok &= np.all(np.isfinite(self.Pd), axis=0)

    def add(self, rows: rx.Rows, G: np.ndarray) -> int:
        """Add to ``rows`` the cuts of the controller with response ``G`` on the check grid; the number added."""
        problem, P, H = self.problem, self.P, self.H
        loop = sp.Loop(P=P, G=G[None, :], F=1.0, H=H[None, :], Pd=self.Pd)
        added = 0
        for k, spec in enumerate(problem.specs):
            band = sp.applies(spec, self.w) & self.ok
            if not np.any(band):
                continue
            with np.errstate(all="ignore"):
                f = np.abs(sp.closed_loop(spec.kind, loop))
                if spec.kind == "tracking":
                    up, low = sp.tracking_bounds(spec, self.w, problem.constants)
                    e = np.log(np.nanmax(f, 0) / np.nanmin(f, 0)) - np.log(up / low) - 2 * TOLERANCE / rx.DB
                    if self.f_range is not None:  # each plant's band through the prefilter's range of |F|
                        g_lo, g_hi = rx.band_limits(up, low, *self.f_range)
                        e_rows = np.maximum(np.log(f / g_hi[None, :]), np.log(g_lo[None, :] / f))
                        e = np.maximum(e, np.nanmax(e_rows, 0))
                else:
                    e_rows = f / sp.bound_magnitude(spec, self.w, problem.constants)[None, :] - 1.0 - TOLERANCE
                    e = np.nanmax(e_rows, 0)
            e = np.where(band & np.isfinite(e), e, -np.inf)
            for j in _peaks(e, CUT_FREQUENCIES):
                if rows.cut_parts.get(float(self.w[j]), 0) > MAX_CUTS_AT:
                    continue
                if spec.kind == "tracking":
                    order = np.argsort(f[:, j])
                    pick = np.unique(np.concatenate([order[:CUT_PAIRS], order[-CUT_PAIRS:]]))
                    up, low = sp.tracking_bounds(spec, self.w[j : j + 1], problem.constants)
                    part = rx.spread_rows(P[pick, j], H[j], float(up[0] / low[0]) * 10 ** (2 * TOLERANCE / 20))
                    if self.f_range is not None:
                        worst = np.argsort(e_rows[:, j])[::-1][:CUT_PLANTS]
                        worst = worst[e_rows[worst, j] > 0]
                        band = rx.band_rows(P[worst, j], H[j], *(float(g[0]) for g in rx.band_limits(
                            up, low, self.f_range[0][j : j + 1], self.f_range[1][j : j + 1])))
                        part = tuple(np.concatenate([a, b]) for a, b in zip(part, band))
                else:
                    pick = np.argsort(e_rows[:, j])[::-1][:CUT_PLANTS]
                    pick = pick[e_rows[pick, j] > 0]
                    gamma = float(sp.bound_magnitude(spec, self.w[j : j + 1], problem.constants)[0]) * (1 + TOLERANCE)
                    part = rx.magnitude_rows(spec.kind, P[pick, j], None if self.Pd is None else self.Pd[pick, j], H[j],
                                           gamma)
                rows.add(self.w[j], (*part, np.full(part[0].size, k)))
                added += part[0].size
        return added


def _peaks(e: np.ndarray, n: int) -> np.ndarray:
    """Indices of the ``n`` largest positive local maxima of ``e`` along frequency."""
    left = np.concatenate([[-np.inf], e[:-1]])
    right = np.concatenate([e[1:], [-np.inf]])
    j = np.nonzero((e > 0) & (e >= left) & (e >= right))[0]
    return j[np.argsort(e[j])[::-1][:n]]
