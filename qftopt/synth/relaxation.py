"""The relaxation behind the lower bound: every magnitude spec and the tracking spread at a finite set of
(plant, frequency) pairs, each pair one quadratic inequality in the magnitude of the loop.

With the controller ``G = c G1`` (:mod:`.shapebox`) and ``q_i = P_i H``, each plant's loop is
``L_i = m e^{j theta} q_i``, m = c |G1(jw)| > 0 and theta = arg G1(jw). Every spec kind is a linear-fractional
function of the plant's own loop, f_i = (alpha_i L_i + beta_i)/(1 + L_i) (the coefficients read off
:func:`qftopt.qft.specs.closed_loop` by :func:`qftopt.qft.bounds.lft_coefficients`), so |f_i| <= gamma is

    (|alpha_i|^2 - gamma^2) |q_i|^2 m^2 + 2 m Re(e^{j theta} q_i (alpha_i conj(beta_i) - gamma^2)) + |beta_i|^2 - gamma^2 <= 0,

and the tracking spread (the prefilter is common to all plants, so |T_i| / |T_k| <= delta = |T_U| / |T_L| is
necessary for every ordered pair), with a_i = |alpha_i q_i|^2 (f_i = alpha_i L_i/(1 + L_i)),

    (a_i |q_k|^2 - delta^2 a_k |q_i|^2) m^2 + 2 m Re(e^{j theta} (a_i q_k - delta^2 a_k q_i)) + a_i - delta^2 a_k <= 0.

When the prefilter's gain is fixed (``dc_gain``) and it is continuous, |F(jw)| lies in an enclosure over its
structure's box (:func:`prefilter_range`), and T_L <= |F f_i| <= T_U bounds each plant's own |f_i| between
|T_L| / max|F| and |T_U| / min|F|: two rows of the first form (the lower one with every coefficient negated).

All are ``A m^2 + 2 m Re(e^{j theta} kappa) + C <= 0``. Over a box of shapes theta lies in an interval, and
replacing the middle term by its minimum over that interval gives a quadratic whose solution set contains
that of every shape of the box: the forbidden magnitudes are exact per row (:func:`qftopt.qft.bounds.quadratic_forbidden`).
Their union over rows, shifted by the box's range of log|G1| and intersected over frequencies, leaves the
gains c that some shape of the box might use; its lowest point bounds the objective over the box from below.

A design certified by the sampled certificate meets every spec at every check frequency for every plant of
the check family, to the certificate's tolerance; the pairs here are such plants at such frequencies, with
the bounds widened by that tolerance, so no certified design of the structure is excluded. Closed-loop
stability is not part of these rows; :mod:`.instability` adds it for a few plants.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..problem.model import Problem, Structure
from ..qft import bounds as qb
from ..qft import specs as sp
from ..qft.dense import needs_disturbance
from ..qft.family import PlantFamily
from ..qft.spread import union
from ..verify.sampled import TOLERANCE
from . import shapebox as sb
from .windows import outline

DB = 20.0 / np.log(10.0)  # natural log to dB
BASE_PLANTS = 96  # template plants per design frequency, at most (the cuts add the ones a candidate fails on)
SPREAD_PLANTS = 24  # of them, those whose ordered pairs bound the tracking spread
PREFILTER_SLACK = 1e-6  # relative widening of the prefilter's |F| range (IPOPT relaxes bounds by 1e-8)
MAX_ITER = 200  # passes of the intersection sweep (each moves past at least one gap; the bound holds at any pass)


@dataclass(frozen=True)
class Block:
    """Inequalities ``A m^2 + 2 m Re(e^{j theta} kappa) + C <= 0`` at some frequencies.

    Attributes
    ----------
    w : (n_freq,) rad/s, points of the problem's check grid.
    A, C : (n_freq, n_rows) real; nan pads frequencies with fewer rows.
    kappa : (n_freq, n_rows) complex.
    spec : (n_freq, n_rows) int, the index of the spec of each row (-1 padding).
    """

    w: np.ndarray
    A: np.ndarray
    kappa: np.ndarray
    C: np.ndarray
    spec: np.ndarray

    @classmethod
    def of(cls, w: np.ndarray, rows: list[tuple]) -> Block:
        """From per-frequency (A, kappa, C, spec) row arrays."""
        width = max([r[0].size for r in rows] + [1])
        A = np.full((w.size, width), np.nan)
        C = np.full((w.size, width), np.nan)
        kappa = np.zeros((w.size, width), complex)
        spec = np.full((w.size, width), -1)
        for j, r in enumerate(rows):
            n = r[0].size
            A[j, :n], kappa[j, :n], C[j, :n], spec[j, :n] = r
        return cls(np.asarray(w, float), A, kappa, C, spec)

    @property
    def size(self) -> int:
        return int(np.sum(self.spec >= 0))


class Rows:
    """The relaxation: the rows at the design frequencies, and the cuts added where a candidate failed.

    Rows are kept per frequency and evaluated in blocks of frequencies with similar row counts (each block is
    padded to its widest frequency; a frequency's rows stay in one block, where their forbidden sets are merged
    before the controller's magnitude range widens them)."""

    def __init__(self, parts: dict[float, list[tuple]], used: np.ndarray):
        self.parts = parts  # frequency (rad/s) -> list of (A, kappa, C, spec) row arrays
        self.used = used  # the check-family rows of the base rows' plants
        self.cut_parts: dict[float, int] = {}  # cuts added at each frequency
        self._blocks: list[Block] | None = None
        self._joined: dict[float, tuple] = {}  # each frequency's rows as one (A, kappa, C, spec)

    def _rows_at(self, w: float) -> tuple:
        if w not in self._joined:
            self._joined[w] = tuple(np.concatenate([p[i] for p in self.parts[w]]) for i in range(4))
        return self._joined[w]

    @property
    def blocks(self) -> list[Block]:
        if self._blocks is None:  # rebuilt once after a batch of additions
            keys = [k for k in sorted(self.parts) if self.parts[k]]
            count = np.array([self._rows_at(k)[0].size for k in keys])
            bucket = np.ceil(np.log2(np.maximum(count, 1))).astype(int)
            self._blocks = [Block.of(np.array([keys[j] for j in sel]), [self._rows_at(keys[j]) for j in sel])
                            for sel in (np.nonzero(bucket == b)[0] for b in np.unique(bucket))]
        return self._blocks

    @property
    def w(self) -> np.ndarray:
        return np.array(sorted(k for k, v in self.parts.items() if v))

    @property
    def size(self) -> int:
        return sum(b.size for b in self.blocks)

    def add(self, w: float, part: tuple) -> None:
        """Add rows (A, kappa, C, spec) at the check frequency ``w``."""
        self.parts.setdefault(float(w), []).append(part)
        self.cut_parts[float(w)] = self.cut_parts.get(float(w), 0) + 1
        self._joined.pop(float(w), None)
        self._blocks = None


def check_points(problem: Problem, w: np.ndarray) -> np.ndarray:
    """The check-grid frequency nearest to each of ``w`` (rad/s, log distance), unique and sorted."""
    wc = np.asarray(problem.grid.check, dtype=float)
    j = np.clip(np.searchsorted(wc, w), 1, wc.size - 1)
    near = np.where(np.abs(np.log(w / wc[j - 1])) < np.abs(np.log(wc[j] / w)), j - 1, j)
    return np.unique(wc[near])


def magnitude_rows(kind, P, Pd, H, gamma):
    """(A, kappa, C) of |f_i| <= gamma for the plants P (n,) at one frequency (the module's first inequality)."""
    alpha, beta = qb.lft_coefficients(kind, P, H, Pd)
    q = P * H
    return (np.abs(alpha) ** 2 - gamma**2) * np.abs(q) ** 2, q * (alpha * np.conj(beta) - gamma**2), \
        np.abs(beta) ** 2 - gamma**2 * np.ones(P.shape)


def spread_rows(P, H, delta):
    """(A, kappa, C) of |T_i| <= delta |T_k| for every ordered pair of the plants P (n,) at one frequency."""
    alpha, _ = qb.lft_coefficients("tracking", P, H)
    q = P * H
    a = np.abs(alpha * q) ** 2
    i, k = np.nonzero(~np.eye(P.size, dtype=bool))
    d2 = delta**2
    return a[i] * np.abs(q[k]) ** 2 - d2 * a[k] * np.abs(q[i]) ** 2, a[i] * q[k] - d2 * a[k] * q[i], a[i] - d2 * a[k]


def prefilter_range(problem: Problem, w: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """An enclosure [lo, hi] (linear, (n_freq,)) of |F(jw)| over every prefilter of the problem's ``[prefilter]``
    structure (its box and damping range, its fixed dc_gain) at the frequencies ``w``; None when the prefilter's
    gain is free or it is sampled (then |F| is not bounded by its shape)."""
    pf = problem.prefilter
    if pf.dc_gain is None or pf.sampling is not None:
        return None
    lo, hi = sb.root_box(pf)
    # the shape normalised at w = 0: F = dc_gain G1(jw) / G1(0), each factor's ratio enclosed exactly
    with np.errstate(divide="ignore", invalid="ignore"):  # log 0 of the normalisation; no integrators to meet it
        _, _, lm_lo, lm_hi = sb.enclose(pf, lo[None], hi[None], np.asarray(w, float), w_ref=0.0)
    # widened by PREFILTER_SLACK: a solver may leave a corner at the box's edge a little outside it
    return pf.dc_gain * np.exp(lm_lo[0]) * (1 - PREFILTER_SLACK), pf.dc_gain * np.exp(lm_hi[0]) * (1 + PREFILTER_SLACK)


def band_rows(P, H, g_lo, g_hi):
    """(A, kappa, C) of g_lo <= |f_i| <= g_hi for the plants P (n,) at one frequency, f_i = T_i / F (the tracking
    spec's closed loop without its prefilter); a bound of 0 or inf gives no rows."""
    parts = []
    if np.isfinite(g_hi):
        parts.append(magnitude_rows("tracking", P, None, H, g_hi))
    if g_lo > 0:  # |f| >= g: the reversed inequality, every coefficient negated
        parts.append(tuple(-r for r in magnitude_rows("tracking", P, None, H, g_lo)))
    if not parts:
        return np.zeros(0), np.zeros(0, complex), np.zeros(0)
    return tuple(np.concatenate([p[i] for p in parts]) for i in range(3))


def band_limits(up, low, f_lo, f_hi):
    """The band (g_lo, g_hi) of |T_i / F|: [|T_L|, |T_U|] to the certificate's tolerance (dB), divided by the
    prefilter's range [f_lo, f_hi] of |F|; arrays of one shape."""
    tol = 10 ** (TOLERANCE / 20)
    with np.errstate(divide="ignore", invalid="ignore"):
        g_hi = np.where(f_lo > 0, up * tol / f_lo, np.inf)
        g_lo = np.where(np.isfinite(f_hi), low / tol / f_hi, 0.0)
    return g_lo, g_hi


def _spaced(rows: np.ndarray, n: int) -> np.ndarray:
    """At most ``n`` of ``rows``, evenly spaced over them."""
    return rows if rows.size <= n else np.unique(rows[np.linspace(0, rows.size - 1, n).round().astype(int)])


def build_rows(problem: Problem, family: PlantFamily, w: np.ndarray) -> Rows:
    """The rows of every spec at the frequencies ``w`` (points of the check grid) over the template outline
    of ``family`` (:func:`.windows.outline`; a subset of plants is still a relaxation), SPREAD_PLANTS of them
    for the tracking spread's ordered pairs."""
    w = np.asarray(w, dtype=float)
    with np.errstate(all="ignore"):
        P_all = family.response(w)
        Pd_all = family.response(w, "disturbance") if needs_disturbance(problem) else None
    H_all = problem.sensor_response(w)
    f_range = prefilter_range(problem, w)
    per_freq, used = [], set()
    for j, wj in enumerate(w):
        ok = np.isfinite(P_all[:, j]) & (P_all[:, j] != 0)
        if Pd_all is not None:
            ok &= np.isfinite(Pd_all[:, j])
        good = np.nonzero(ok)[0]
        parts = []
        if good.size:
            nominal = int(np.argmin(np.abs(good - family.nominal)))
            keep = _spaced(good[outline(P_all[good, j], nominal)], BASE_PLANTS)
            for k, spec in enumerate(problem.specs):
                if not sp.applies(spec, np.array([wj]))[0]:
                    continue
                if spec.kind == "tracking":
                    up, low = sp.tracking_bounds(spec, np.array([wj]), problem.constants)
                    delta = float(up[0] / low[0]) * 10 ** (2 * TOLERANCE / 20)  # each side to the tolerance (dB)
                    pick = _spaced(keep, SPREAD_PLANTS)
                    rows = spread_rows(P_all[pick, j], H_all[j], delta)
                    used.update(pick.tolist())
                    if f_range is not None:  # each plant's own band, through the prefilter's range of |F|
                        g_lo, g_hi = band_limits(up[0], low[0], f_range[0][j], f_range[1][j])
                        band = band_rows(P_all[keep, j], H_all[j], float(g_lo), float(g_hi))
                        rows = tuple(np.concatenate([a, b]) for a, b in zip(rows, band))
                        used.update(keep.tolist())
                else:
                    gamma = float(sp.bound_magnitude(spec, np.array([wj]), problem.constants)[0]) * (1 + TOLERANCE)
                    Pd = None if Pd_all is None else Pd_all[keep, j]
                    rows = magnitude_rows(spec.kind, P_all[keep, j], Pd, H_all[j], gamma)
                    used.update(keep.tolist())
                finite = np.isfinite(rows[0]) & np.isfinite(rows[1]) & np.isfinite(rows[2])
                parts.append((rows[0][finite], rows[1][finite], rows[2][finite], np.full(int(finite.sum()), k)))
        per_freq.append(parts)
    return Rows({float(wj): ps for wj, ps in zip(w, per_freq)}, np.array(sorted(used), dtype=int))


def _min_cos(psi_lo: np.ndarray, psi_hi: np.ndarray) -> np.ndarray:
    """min of cos over [psi_lo, psi_hi]: -1 where the interval holds an odd multiple of pi."""
    k_lo = np.ceil((psi_lo - np.pi) / (2 * np.pi))
    k_hi = np.floor((psi_hi - np.pi) / (2 * np.pi))
    return np.where(k_lo <= k_hi, -1.0, np.minimum(np.cos(psi_lo), np.cos(psi_hi)))


def allowed_magnitudes(rows: Block, ph_lo: np.ndarray, ph_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Magnitudes 20 log10 m that some loop phase in [ph_lo, ph_hi] may allow at each frequency.

    Parameters
    ----------
    ph_lo, ph_hi : (n_boxes, n_freq) rad, the phase interval of G1(jw) per box.

    Returns
    -------
    lo, hi : (n_boxes, n_freq, n_int) dB, sorted disjoint allowed intervals, nan-padded.
    """
    n, nf = ph_lo.shape
    arg, mod = np.angle(rows.kappa)[None], np.abs(rows.kappa)[None]
    B = 2.0 * mod * _min_cos(ph_lo[..., None] + arg, ph_hi[..., None] + arg)
    f_lo, f_hi = qb.quadratic_forbidden(np.broadcast_to(rows.A[None], B.shape), B,
                                        np.broadcast_to(rows.C[None], B.shape))
    f_lo, f_hi = union(f_lo.reshape(n * nf, -1), f_hi.reshape(n * nf, -1))
    # the complement: below the first forbidden interval, between them, above the last
    a_lo = np.concatenate([np.full((n * nf, 1), -np.inf), f_hi], axis=1)
    a_hi = np.concatenate([f_lo, np.full((n * nf, 1), np.nan)], axis=1)
    a_hi = np.where(np.isnan(a_hi), np.inf, a_hi)
    with np.errstate(invalid="ignore"):
        valid = ~np.isnan(a_lo) & (a_hi > a_lo)
    return np.where(valid, a_lo, np.nan).reshape(n, nf, -1), np.where(valid, a_hi, np.nan).reshape(n, nf, -1)


def lowest_common(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The lowest point of the intersection over frequencies of unions of intervals, per box.

    Parameters
    ----------
    lo, hi : (n_boxes, n_freq, n_int), closed intervals [lo, hi], nan-padded (any order).

    Returns
    -------
    x : (n_boxes,) the infimum of the intersection (+inf if it is empty, -inf if unbounded below). Each pass
        moves to the next interval start at a frequency that excludes the current point, so the value is a
        lower bound of the infimum after any number of passes (MAX_ITER).
    at : (n_boxes,) int, the frequency whose interval start is x (the last to raise it).
    """
    lo_i = np.where(np.isnan(lo), np.inf, lo)
    first = np.min(lo_i, axis=2)
    at = np.argmax(first, axis=1)
    x = first[np.arange(at.size), at]
    for _ in range(MAX_ITER):
        with np.errstate(invalid="ignore"):
            inside = np.any((lo_i <= x[:, None, None]) & (x[:, None, None] <= hi), axis=2)
            nxt = np.min(np.where(lo_i > x[:, None, None], lo_i, np.inf), axis=2)
        cand = np.where(inside, x[:, None], nxt)
        who = np.argmax(cand, axis=1)
        new = cand[np.arange(who.size), who]
        moved = (new != x) & ~np.isinf(x)
        if not np.any(moved):
            break
        at = np.where(moved, who, at)
        x = np.where(np.isinf(x), x, new)
    return x, at


def _allowed_gains(block: Block, st: Structure, lo: np.ndarray, hi: np.ndarray, w_ref: float):
    """Allowed intervals of 20 log10 c for the boxes at the block's frequencies, (n_boxes, n_freq, n_int)."""
    ph_lo, ph_hi, lm_lo, lm_hi = sb.enclose(st, lo, hi, block.w, w_ref=w_ref)
    a_lo, a_hi = allowed_magnitudes(block, ph_lo, ph_hi)
    # m = c |G1|: log c = log m - log|G1|, over the box's range of log|G1|
    with np.errstate(invalid="ignore"):
        c_lo = a_lo - DB * lm_hi[..., None]
        c_hi = a_hi - DB * lm_lo[..., None]
    n, nf, k = c_lo.shape
    out_lo, out_hi = union(c_lo.reshape(n * nf, k), c_hi.reshape(n * nf, k))
    return out_lo.reshape(n, nf, -1), out_hi.reshape(n, nf, -1)


def _pad(a: np.ndarray, k: int) -> np.ndarray:
    return np.concatenate([a, np.full(a.shape[:2] + (k - a.shape[2],), np.nan)], axis=2)


def lowest_gain(rows: Rows, st: Structure, lo: np.ndarray, hi: np.ndarray, c_lo: np.ndarray, c_hi: np.ndarray,
                w_ref: float, binding: bool = False):
    """The lowest objective gain (natural log of c) in [c_lo, c_hi] that any shape of each box may have.

    Parameters
    ----------
    st : the controller structure; lo, hi : (n_boxes, dimension) boxes of shapes (:mod:`.shapebox`).
    c_lo, c_hi : (n_boxes,) natural log, the boxes' interval of the objective gain (-inf and inf allowed).
    w_ref : the shape's normalisation (:func:`.shapebox.enclose`).
    binding : also return the frequency that sets each value.

    Returns
    -------
    (n_boxes,) natural log; +inf where no gain of the interval is allowed. With ``binding``, also (n_boxes,)
    rad/s, the frequency whose rows set the value (nan where the box's own gain interval does).
    """
    blocks = rows.blocks
    parts = [_allowed_gains(b, st, lo, hi, w_ref) for b in blocks]
    own = np.full((lo.shape[0], 1, 1), np.nan)  # the box's own gain interval, as one more "frequency"
    parts.append((own.copy(), own.copy()))
    parts[-1][0][:, 0, 0], parts[-1][1][:, 0, 0] = DB * np.asarray(c_lo, float), DB * np.asarray(c_hi, float)
    k = max(p[0].shape[2] for p in parts)
    a_lo = np.concatenate([_pad(p[0], k) for p in parts], axis=1)
    a_hi = np.concatenate([_pad(p[1], k) for p in parts], axis=1)
    x, at = lowest_common(a_lo, a_hi)
    if not binding:
        return x / DB
    return x / DB, np.concatenate([b.w for b in blocks] + [[np.nan]])[at]
