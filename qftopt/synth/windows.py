"""QFT bounds on phase windows: the bounds of every spec at the phases where the candidate loops are.

A bound on a fixed phase grid (the Nichols chart's 5 or 10 degrees) is exact at its grid phases
only, and at low frequency a tracking bound's edge moves by several dB per degree of phase: on
the founding problem at 0.05 rad/s the edge is at 30.3 dB for -90 degrees, 28.4 dB for -91 and
35.3 dB for -95. The global stage knows the phase of every candidate nominal loop at every
design frequency before it asks for a bound, so each frequency gets its own rows
(:func:`qftopt.qft.spec_bound` per row): half of them evenly over the candidates' phase range
(the whole circle where the phases spread over it), half at the quantiles of the candidates'
phases, where most shapes are. A candidate takes the bound of its nearest row.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .. import qft
from ..family import PlantFamily
from ..problem import Problem
from ..spread import union

N_PHASE = 64  # rows per frequency


@dataclass(frozen=True)
class WindowBounds:
    """Forbidden magnitudes (dB) of the nominal loop on a phase window per design frequency.

    Attributes
    ----------
    w : (n_freq,) rad/s.
    phase : (n_freq, n_phase) degrees, increasing: the phase of each row.
    lower, upper : (n_freq, n_phase, n_int) dB, forbidden open intervals of |L0|, nan-padded.
    by_spec : spec label -> (lower, upper) of that spec alone, same layout.
    seconds : wall time.
    """

    w: np.ndarray
    phase: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    by_spec: dict[str, tuple[np.ndarray, np.ndarray]]
    seconds: float

    def rows(self, phase_deg: np.ndarray) -> np.ndarray:
        """Nearest row of each phase, (n, n_freq) int; phases on the branch the rows were built from."""
        out = np.empty(phase_deg.shape, dtype=int)
        for j in range(self.w.size):
            rows = self.phase[j]
            k = np.clip(np.searchsorted(rows, phase_deg[:, j]), 1, rows.size - 1)
            out[:, j] = np.where(phase_deg[:, j] - rows[k - 1] < rows[k] - phase_deg[:, j], k - 1, k)
        return out

    def forbidden(self, phase_deg: np.ndarray, which: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Forbidden |L0| intervals (dB) at the nearest rows of ``phase_deg`` (n, n_freq): (n, n_freq, n_int) each."""
        lo, hi = (self.lower, self.upper) if which is None else self.by_spec[which]
        j = np.arange(self.w.size)[None, :]
        k = self.rows(phase_deg)
        return lo[j, k], hi[j, k]


def _pad(arrays: list[np.ndarray], width: int) -> np.ndarray:
    out = np.full((len(arrays), arrays[0].shape[0], width), np.nan)
    for j, a in enumerate(arrays):
        out[j, :, : a.shape[1]] = a
    return out


def window_bounds(problem: Problem, family: PlantFamily, w: np.ndarray, phase_deg: np.ndarray,
                  n_phase: int = N_PHASE) -> WindowBounds:
    """Bounds of every spec over ``family`` at the frequencies ``w`` on windows covering ``phase_deg``.

    Parameters
    ----------
    phase_deg : (n_candidates, n_freq) continuous phases (degrees) of the candidate nominal loops.
    """
    t0 = time.perf_counter()
    w = np.asarray(w, dtype=float)
    with np.errstate(all="ignore"):
        P_all = family.response(w)
        need_pd = any(s.kind == "disturbance" for s in problem.specs)
        Pd_all = family.response(w, "disturbance") if need_pd else None
    H_all = problem.sensor_response(w)
    even = np.linspace(phase_deg.min(axis=0), phase_deg.max(axis=0), n_phase // 2, axis=1)
    quantiles = np.quantile(phase_deg, np.linspace(0.0, 1.0, n_phase - n_phase // 2), axis=0).T
    row_phase = np.sort(np.concatenate([even, quantiles], axis=1), axis=1)
    combined_lo, combined_hi = [], []
    per_spec: dict[str, tuple[list, list]] = {s.label: ([], []) for s in problem.specs}
    for j, wj in enumerate(w):
        phases = row_phase[j]
        P = P_all[:, j]
        ratio = np.exp(1j * np.radians(phases))[:, None] * (P / P[family.nominal])[None, :]
        los, his = [], []
        for spec in problem.specs:
            lo, hi = qft.spec_bound(spec, problem, ratio, P, H_all[j], wj, None if Pd_all is None else Pd_all[:, j])
            per_spec[spec.label][0].append(lo)
            per_spec[spec.label][1].append(hi)
            los.append(lo)
            his.append(hi)
        lo, hi = union(np.concatenate(los, 1), np.concatenate(his, 1))
        combined_lo.append(lo)
        combined_hi.append(hi)
    width = max(a.shape[1] for a in combined_lo)
    by_spec = {}
    for label, (los, his) in per_spec.items():
        k = max(a.shape[1] for a in los)
        by_spec[label] = (_pad(los, k), _pad(his, k))
    return WindowBounds(w, row_phase, _pad(combined_lo, width), _pad(combined_hi, width), by_spec,
                        time.perf_counter() - t0)
