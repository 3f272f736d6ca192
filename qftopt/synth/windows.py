"""QFT bounds on phase windows: the bounds of every spec at the phases where the candidate loops are.

A bound on a fixed phase grid (the Nichols chart's 5 or 10 degrees) is exact at its grid phases
only, and at low frequency a tracking bound's edge moves by several dB per degree of phase: on
the founding problem at 0.05 rad/s the edge is at 30.3 dB for -90 degrees, 28.4 dB for -91 and
35.3 dB for -95. The global stage knows the phase of every candidate nominal loop at every
design frequency before it asks for a bound, so each frequency gets its own rows
(:func:`qftopt.qft.bounds.spec_bound` per row): half of them evenly over the candidates' phase range
(the whole circle where the phases spread over it), half at the quantiles of the candidates'
phases, where most shapes are. A candidate takes the bound of its nearest row. With no more
candidates than rows, every candidate gets a row at its own phase, and its bound is exact.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..parallel import pmap
from ..problem.model import Problem
from ..qft import bounds as qft
from ..qft import specs as sp
from ..qft.dense import needs_disturbance
from ..qft.family import PlantFamily
from ..qft.spread import union
from .stagework import StageWork

N_PHASE = 64  # rows per frequency
OUTLINE_ALL = 96  # templates of at most this many plants are used whole
DIRECTIONS = 48
PHASE_BINS = 24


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


def _floor_bound(problem: Problem, ratio: np.ndarray, P: np.ndarray, H: complex, w: float,
                 f_ceiling: float) -> tuple[np.ndarray, np.ndarray]:
    """Forbidden |L0| (dB) where some plant's |T0_i| < |T_L| / f_ceiling, at one frequency; (n_phase, n_int)."""
    spec = next((s for s in problem.specs if s.kind == "tracking"), None)
    n_phase = ratio.shape[0]
    if spec is None or not sp.applies(spec, np.array([w]))[0]:
        return np.full((n_phase, 1), np.nan), np.full((n_phase, 1), np.nan)
    alpha, beta = qft.lft_coefficients("tracking", P, H)
    gamma = float(sp.tracking_bounds(spec, np.array([w]), problem.constants)[1][0]) / f_ceiling
    au = alpha[None, :] * ratio
    # |f|^2 - gamma^2 = (A m^2 + B m + C) / |1 + u m|^2; forbidden where it is negative
    A = np.abs(au) ** 2 - gamma**2 * np.abs(ratio) ** 2
    B = 2.0 * np.real(au * np.conj(beta[None, :]) - gamma**2 * ratio)
    C = np.broadcast_to(np.abs(beta) ** 2 - gamma**2, A.shape)
    lo, hi = qft.quadratic_forbidden(-A, -B, -C)
    return union(lo.reshape(n_phase, -1), hi.reshape(n_phase, -1))


def outline(P: np.ndarray, nominal: int) -> np.ndarray:
    """Rows of the plants on a template's outline in Nichols coordinates (phase in degrees, magnitude in dB,
    relative to the nominal plant): the extremes along DIRECTIONS directions (the convex hull) and, in each of
    PHASE_BINS phase slices, the largest and smallest magnitude (the outline's concave parts), plus the nominal.

    A closed-loop magnitude is a Moebius function of each plant's loop, so its extremes over a connected
    template lie on the template's boundary; the interior plants change no bound. Families of at most
    OUTLINE_ALL plants are kept whole. The global stage only estimates: the NLP's dense screen sees every plant.
    """
    if P.size <= OUTLINE_ALL:
        return np.arange(P.size)
    with np.errstate(all="ignore"):
        r = P / P[nominal]
    ph, mag = np.degrees(np.angle(r)), 20 * np.log10(np.abs(r))
    ok = np.isfinite(ph) & np.isfinite(mag)
    if not np.any(ok):
        return np.arange(P.size)
    idx = np.nonzero(ok)[0]
    ph, mag = ph[ok], mag[ok]
    theta = np.linspace(0, 2 * np.pi, DIRECTIONS, endpoint=False)
    picks = [idx[np.argmax(np.cos(theta)[:, None] * ph[None, :] + np.sin(theta)[:, None] * mag[None, :], axis=1)]]
    edges = np.linspace(ph.min(), ph.max() + 1e-9, PHASE_BINS + 1)
    b = np.clip(np.searchsorted(edges, ph, side="right") - 1, 0, PHASE_BINS - 1)
    for k in np.unique(b):
        sel = np.nonzero(b == k)[0]
        picks.append(idx[sel[[np.argmax(mag[sel]), np.argmin(mag[sel])]]])
    return np.unique(np.concatenate(picks + [np.array([nominal])]))


def _pad(arrays: list[np.ndarray], width: int) -> np.ndarray:
    out = np.full((len(arrays), arrays[0].shape[0], width), np.nan)
    for j, a in enumerate(arrays):
        out[j, :, : a.shape[1]] = a
    return out


def stage_data(problem: Problem, family: PlantFamily, w: np.ndarray, f_ceiling: float | None = None) -> dict:
    """What the bounds at the frequencies ``w`` need besides the phase rows: the plant and sensor responses there,
    and each frequency's template outline (:func:`outline`); the data of a :class:`.stagework.StageWork`."""
    w = np.asarray(w, dtype=float)
    with np.errstate(all="ignore"):
        P_all = family.response(w)
        Pd_all = family.response(w, "disturbance") if needs_disturbance(problem) else None
    return {"problem": problem, "family": family, "w": w, "P_all": P_all, "Pd_all": Pd_all,
            "H_all": problem.sensor_response(w), "f_ceiling": f_ceiling,
            "keep": [outline(P_all[:, j], family.nominal) for j in range(w.size)]}


def bounds_task(d: dict, item: tuple[int, np.ndarray]):
    """The bounds of every spec at frequency ``w[j]`` on the phase rows ``phases`` (degrees), and their union: a
    task of :class:`.stagework.StageWork` (or of :func:`qftopt.parallel.pmap` through :func:`_bounds_at`)."""
    j, phases = item
    problem, family, P_all, Pd_all = d["problem"], d["family"], d["P_all"], d["Pd_all"]
    wj = d["w"][j]
    keep = d["keep"][j]
    P = P_all[keep, j]
    ratio = np.exp(1j * np.radians(phases))[:, None] * (P / P_all[family.nominal, j])[None, :]
    Pd = None if Pd_all is None else Pd_all[keep, j]
    parts = [qft.spec_bound(spec, problem, ratio, P, d["H_all"][j], wj, Pd) for spec in problem.specs]
    floor = []
    if d["f_ceiling"] is not None:  # the prefilter cannot lift |T| above f_ceiling |T0|
        floor = [_floor_bound(problem, ratio, P, d["H_all"][j], wj, d["f_ceiling"])]
    lo, hi = union(np.concatenate([p[0] for p in parts + floor], 1), np.concatenate([p[1] for p in parts + floor], 1))
    return parts, lo, hi


def _bounds_at(d: dict, j: int):
    return bounds_task(d, (j, d["row_phase"][j]))


def window_bounds(problem: Problem, family: PlantFamily, w: np.ndarray, phase_deg: np.ndarray,
                  n_phase: int = N_PHASE, f_ceiling: float | None = None, jobs: int = 1,
                  work: StageWork | None = None) -> WindowBounds:
    """Bounds of every spec over ``family`` at the frequencies ``w`` on windows covering ``phase_deg``.

    Parameters
    ----------
    phase_deg : (n_candidates, n_freq) continuous phases (degrees) of the candidate nominal loops.
    f_ceiling : the largest |F(jw)| that the prefilter structure can reach, if finite: then the tracking
        spec also asks |T0_i| >= |T_L| / f_ceiling for every plant, T0 = G P/(1 + G P H) (the spread
        bound alone assumes a prefilter of any shape).
    jobs : processes for the frequencies (:func:`qftopt.parallel.pmap`).
    work : the stage's pool, whose data (:func:`stage_data`) hold ``family``'s responses at ``w`` and
        ``f_ceiling``; then ``jobs`` is the pool's.
    """
    t0 = time.perf_counter()
    w = np.asarray(w, dtype=float)
    if phase_deg.shape[0] <= n_phase:  # a row at every candidate's own phase: exact for each of them
        row_phase = np.sort(phase_deg.T, axis=1)
    else:
        even = np.linspace(phase_deg.min(axis=0), phase_deg.max(axis=0), n_phase // 2, axis=1)
        quantiles = np.quantile(phase_deg, np.linspace(0.0, 1.0, n_phase - n_phase // 2), axis=0).T
        row_phase = np.sort(np.concatenate([even, quantiles], axis=1), axis=1)
    if work is None:
        data = {**stage_data(problem, family, w, f_ceiling), "row_phase": row_phase}
        results = pmap(_bounds_at, data, w.size, jobs)
    else:
        results = work.map(bounds_task, list(enumerate(row_phase)))
    per_spec = {s.label: ([r[0][k][0] for r in results], [r[0][k][1] for r in results])
                for k, s in enumerate(problem.specs)}
    combined_lo, combined_hi = [r[1] for r in results], [r[2] for r in results]
    width = max(a.shape[1] for a in combined_lo)
    by_spec = {}
    for label, (los, his) in per_spec.items():
        k = max(a.shape[1] for a in los)
        by_spec[label] = (_pad(los, k), _pad(his, k))
    return WindowBounds(w, row_phase, _pad(combined_lo, width), _pad(combined_hi, width), by_spec,
                        time.perf_counter() - t0)
