"""A convex prefilter step (a linear program, HiGHS): the prefilter that best centres the tracking spread.

With the controller G fixed, the tracking spec asks at each frequency that

    |T_L| / min_i |T0_i|  <=  |F(jw)|  <=  |T_U| / max_i |T0_i|,     T0_i = G P_i / (1 + G P_i H).

With F = N/D in Bode form (N(0) = dc gain, D(0) = 1), R(x) = |N(jw)|^2 (or |D(jw)|^2) is a
polynomial in x = w^2 whose coefficients enter linearly. With the other side fixed, "R between
the two curves, with the largest relative margin t" is a linear program in (R's coefficients, t);
each row is normalised by its own curve, so every row is O(1). A prefilter with zeros gets its
numerator this way for each of a few quasi-random pole placements (the best margin wins); an
all-pole prefilter gets its denominator directly. A bound on lim s^r F (``max_hf_gain``) is one
more linear row. Spectral factorisation of R(-s^2) gives minimum-phase zeros or stable poles,
which are matched to the structure's real corners and complex pairs. The NLP then refines G and
F jointly.
"""

from __future__ import annotations

import contextlib
import functools
import itertools
import os
import sys

import numpy as np
from scipy.stats import qmc

from ..problem.model import Problem
from ..qft import specs as sp
from .screen import Screen
from .structure import Layout
from .windows import outline

DENSITY = 8  # LP frequencies per decade of the tracking band
DENSE = 120  # frequencies where the squared magnitudes must stay nonnegative
POLE_PLACEMENTS = 16  # quasi-random denominators tried for a prefilter with zeros, besides the current one
CEILING_SAMPLES = 4096
CEILING_SLACK = 1.1
CEILING_UNBOUNDED = 1e3  # a structure that can lift |F| this far is taken as unbounded
MIN_MARGIN = -0.5  # a fit that misses the bounds by up to this relative margin still seeds the NLP


class PrefilterFitter:
    """The convex prefilter step for one problem and screen: plant responses at the LP frequencies and the
    LPs' fixed rows are kept, so that a fit costs a few LP solves."""

    def __init__(self, problem: Problem, layout: Layout, screen: Screen, frequencies: np.ndarray | None = None):
        """``frequencies`` (rad/s): LP frequencies besides the default ones (those of the tracking band outside
        it are dropped), e.g. where the spread of the controller alone is tightest (:mod:`.spreadmode`)."""
        self.problem, self.layout = problem, layout
        self.spec = next((s for s in problem.specs if s.kind == "tracking"), None)
        st = layout.prefilter.structure
        self.nz, self.npl = st.real_zeros + 2 * st.complex_zeros, st.real_poles + 2 * st.complex_poles
        self.active = self.spec is not None and self.nz + self.npl > 0
        if not self.active:
            return
        self.w = _lp_frequencies(problem, self.spec)
        if frequencies is not None:
            extra = np.asarray(frequencies, dtype=float)
            self.w = np.union1d(self.w, extra[(extra >= self.spec.min_frequency) & (extra <= self.spec.max_frequency)])
        self.active = self.w.size >= max(self.nz, self.npl) + 1
        self.s = 1j * self.w
        P = screen.family.response(self.w)
        # min and max of |T0| over a template lie on its outline: keep the plants on the outline at any frequency
        keep = np.unique(np.concatenate([outline(P[:, j], screen.family.nominal) for j in range(self.w.size)]))
        self.P = P[keep]
        self.H = problem.sensor_response(self.w)
        self.up, self.lo = sp.tracking_bounds(self.spec, self.w, problem.constants)
        self.wc = float(np.sqrt(self.w[0] * self.w[-1]))
        self.dc2 = float(np.exp(2 * layout.prefilter.log_gain(np.zeros(layout.size))))
        self._lps: dict = {}

    def __getstate__(self) -> dict:
        """For a worker process: the LPs (HiGHS objects) are built again there, on first use."""
        return {**self.__dict__, "_lps": {}} if self.active else dict(self.__dict__)

    def _lp(self, has_lo: np.ndarray, has_hi: np.ndarray, side: str) -> _Centre:
        key = (has_lo.tobytes(), has_hi.tobytes(), side)
        if key not in self._lps:
            m, c0 = (self.nz, self.dc2) if side == "zeros" else (self.npl, 1.0)
            self._lps[key] = _Centre(self.w, self.wc, has_lo, has_hi, m, c0, self.layout.prefilter.structure, side)
        return self._lps[key]

    def fit(self, x: np.ndarray, placements: int = POLE_PLACEMENTS,
            need: float = MIN_MARGIN) -> tuple[np.ndarray, float] | None:
        """``x`` with the prefilter corners replaced by the LP's best-centred fit, and the fit's relative margin.

        ``placements`` quasi-random pole placements are tried besides the current poles (fewer: faster,
        coarser). Returns ``(x, inf)`` when there is nothing to fit (no tracking spec, or a prefilter without
        corners), and None when no fit comes within ``need`` (at least MIN_MARGIN) of the bounds. A margin below
        0 means the fit misses the bounds somewhere at the LP frequencies.

        No prefilter at all has a margin above min over w of (hi - lo) / (hi + lo) (hi, lo: the bounds on
        |F|^2): when that is below ``need``, no LP is solved.
        """
        if not self.active:
            return x, np.inf
        layout, block, s = self.layout, self.layout.prefilter, self.s
        loop = sp.Loop(P=self.P, G=layout.controller.evaluate(x, s), F=1.0, H=self.H)
        with np.errstate(all="ignore"):
            t0 = np.abs(sp.closed_loop("tracking", loop))
            hi2, lo2 = (self.up / t0.max(axis=0)) ** 2, (self.lo / t0.min(axis=0)) ** 2
        if not np.all(np.isfinite(hi2) & np.isfinite(lo2) & (hi2 > 0)):
            return None
        need = max(need, MIN_MARGIN)
        # lo2 (1 + t) <= |F|^2 <= hi2 (1 - t) has no room for t >= need (an all-pole fit is returned with any
        # margin unless the caller asks for one)
        if (self.nz or need > MIN_MARGIN) and np.min((hi2 - lo2) / (hi2 + lo2)) < need:
            return None
        wc, dc2 = self.wc, self.dc2
        if self.nz == 0:  # all-pole: dc^2 / R_D between lo2 and hi2
            with np.errstate(divide="ignore"):
                lower, upper = dc2 / hi2, dc2 / lo2
            fit = self._lp(lower > 0, np.isfinite(upper), "poles").solve(lower, upper, dc2)
            if fit is None:
                return None
            y = _with_corners(layout, x, np.zeros(0), _spectral(fit[1], wc, 1.0))
            return y, _realised_margin(layout, y, s, lo2, hi2)
        lp = self._lp(lo2 > 0, np.isfinite(hi2), "zeros")
        best = None
        for xp in _pole_placements(layout, x, self.w, placements):
            d2 = np.abs(block.factors(xp, s, "poles")) ** 2
            fit = lp.solve(lo2 * d2, hi2 * d2, _top(layout, xp, wc))
            if fit is None:
                continue
            y = _with_corners(layout, xp, _spectral(fit[1], wc, dc2), None)
            margin = _realised_margin(layout, y, s, lo2, hi2)
            if best is None or margin > best[1]:
                best = y, margin
        return best if best is not None and best[1] >= need else None


def _realised_margin(layout: Layout, x: np.ndarray, s: np.ndarray, lo2: np.ndarray, hi2: np.ndarray) -> float:
    """The relative margin of the prefilter in ``x`` itself: matching the factorised corners to the
    structure (a real pair made complex, dampings clipped to their box) can change |F|."""
    f2 = np.abs(layout.prefilter.evaluate(x, s)) ** 2
    with np.errstate(divide="ignore"):
        return float(min(np.min(f2 / lo2 - 1.0, initial=np.inf), np.min(1.0 - f2 / hi2, initial=np.inf)))


def gain_ceiling(layout: Layout, w: np.ndarray) -> float | None:
    """An estimate of the largest |F(jw)| over ``w`` that a prefilter of the structure can reach (with its
    DC gain, damping box and ``max_hf_gain``), or None where it is unbounded or nothing is fitted.

    Sampled over CEILING_SAMPLES quasi-random prefilters of the box (times CEILING_SLACK): the global stage
    uses it as a lower tracking bound |T0| >= |T_L| / ceiling, and an estimate is all it needs.
    """
    block = layout.prefilter
    st = block.structure
    if st.real_zeros + st.complex_zeros + st.real_poles + st.complex_poles == 0:
        return None
    lo, hi = block.bounds()
    u = qmc.Sobol(block.size, scramble=True, seed=2).random(CEILING_SAMPLES)
    X = lo + (hi - lo) * u
    for name in ("zeros", "poles"):
        sl = block.slices()[name]
        X[:, sl.start - block.offset : sl.stop - block.offset] = np.sort(X[:, sl.start - block.offset : sl.stop - block.offset], axis=1)
    Xf = np.zeros((CEILING_SAMPLES, layout.size))
    Xf[:, block.offset :] = X
    if st.max_hf_gain is not None:
        Xf = Xf[block.log_hf_gain(Xf.T) <= np.log(st.max_hf_gain)]
    if Xf.shape[0] == 0:
        return None
    ceiling = float(np.max(np.abs(block.evaluate(Xf.T[:, :, None], 1j * w)))) * CEILING_SLACK
    return ceiling if ceiling < CEILING_UNBOUNDED else None


def _top(layout: Layout, x: np.ndarray, wc: float) -> float:
    """The top coefficient of |D(jw)|^2 in powers of (w/wc)^2: prod (wc/p)^2 over real poles, (wc/w)^4 over pairs."""
    sl = layout.prefilter.slices()
    log_top = 2 * np.sum(np.log(wc) - x[sl["poles"]]) + 4 * np.sum(np.log(wc) - x[sl["cpoles"]][::2])
    return float(np.exp(log_top))


def _pole_placements(layout: Layout, x: np.ndarray, w: np.ndarray, n: int) -> list[np.ndarray]:
    """``x`` itself, then ``n`` copies with quasi-random prefilter poles over the band."""
    block = layout.prefilter
    st, sl = block.structure, block.slices()
    out = [x]
    n_real, n_pair = st.real_poles, st.complex_poles
    if n_real + n_pair == 0:
        return out
    lo = max(np.log(st.box[0]), np.log(w[0]))
    hi = min(np.log(st.box[1]), np.log(w[-1]))
    if n == 0:
        return out
    u = _unit_placements(n_real + 2 * n_pair, n)
    for row in u:
        y = x.copy()
        y[sl["poles"]] = np.sort(lo + (hi - lo) * row[:n_real])
        for j in range(n_pair):
            y[sl["cpoles"].start + 2 * j] = lo + (hi - lo) * row[n_real + 2 * j]
            y[sl["cpoles"].start + 2 * j + 1] = st.damping[0] + (st.damping[1] - st.damping[0]) * row[n_real + 2 * j + 1]
        out.append(y)
    return out


@functools.lru_cache(maxsize=16)
def _unit_placements(dim: int, n: int) -> np.ndarray:
    """``n`` points of a scrambled Sobol set in [0, 1]^dim (seeded: the same for every fit)."""
    u = qmc.Sobol(dim, scramble=True, seed=1).random(n)
    u.setflags(write=False)
    return u


def _lp_frequencies(problem: Problem, spec) -> np.ndarray:
    design = np.asarray(problem.grid.design, dtype=float)
    decades = np.log10(design[-1] / design[0])
    w = np.union1d(design, np.geomspace(design[0], design[-1], int(np.ceil(DENSITY * decades)) + 1))
    return w[(w >= spec.min_frequency) & (w <= spec.max_frequency)]


class _Centre:
    """The LP "R = c0 + sum a_k (w/wc)^(2k) with lower (1 + t) <= R <= upper (1 - t), t largest" for many
    (lower, upper) curves of one sparsity pattern.

    Variables (a_1..a_m, t); every row is normalised by its own curve. ``side`` says whether R is |N|^2
    ("zeros": the other side's top coefficient then bounds F(inf) with ``max_hf_gain``) or |D|^2 ("poles",
    with |N|^2's top coefficient as the other side's). The rows that do not depend on the curves (R >= 0 on
    a wide dense grid, the top coefficient no smaller than the box allows) are built once, and each solve
    passes the matrix to HiGHS directly: a modelling layer (cvxpy, tried first) cost 2.0 ms per solve, with
    its parameters compiled once, against 0.5 ms here (HiGHS's simplex without presolve), and the global stage solves thousands of these.
    ``tests/test_prefilter_lp.py`` checks the optimum against the same LP written in cvxpy.
    """

    def __init__(self, w, wc, has_lo, has_hi, m, c0, st, side: str):
        import highspy

        self.hs = highspy
        xs = (w / wc) ** 2
        dense = (np.geomspace(w[0] / 100, w[-1] * 100, DENSE) / wc) ** 2
        V = np.vander(xs, m + 1, increasing=True)[:, 1:]
        self.V_lo, self.V_hi = V[has_lo], V[has_hi]
        self.has_lo, self.has_hi = has_lo, has_hi
        self.m, self.c0 = m, c0
        D = np.vander(dense, m + 1, increasing=True)[:, 1:] / (1 + dense[:, None]) ** m
        self.A_dense = np.hstack([-D, np.zeros((DENSE, 1))])  # -D a <= c0 / (1 + x)^m:  R >= 0
        self.b_dense = c0 / (1 + dense) ** m
        self.top_min = c0 * (wc / st.box[1]) ** (2 * m)  # the top coefficient's lower bound from the box
        self.lim2 = None if st.max_hf_gain is None else (st.max_hf_gain / wc**st.relative_degree) ** 2
        self.side = side
        n_lo, n_hi = int(has_lo.sum()), int(has_hi.sum())
        self.A = np.vstack([np.hstack([np.zeros((n_lo + n_hi, m)), np.ones((n_lo + n_hi, 1))]), self.A_dense])
        self.b = np.concatenate([np.zeros(n_lo + n_hi), self.b_dense])
        self.n_lo = n_lo
        self.index = np.tile(np.arange(self.A.shape[0], dtype=np.int32), m + 1)
        self.start = np.arange(0, self.A.size + 1, self.A.shape[0], dtype=np.int32)
        with _silenced_stdout():  # HiGHS prints a banner from C, past sys.stdout: keep --json output clean
            self.h = highspy.Highs()
        for option, value in (("output_flag", False), ("presolve", "off"), ("solver", "simplex")):
            self.h.setOptionValue(option, value)  # presolve costs more than it saves on 3 columns

    def solve(self, lower: np.ndarray, upper: np.ndarray, other_top: float) -> tuple[float, np.ndarray] | None:
        hs, m, c0 = self.hs, self.m, self.c0
        il, ih = 1.0 / lower[self.has_lo], 1.0 / upper[self.has_hi]
        # lower (1 + t) <= R:  -il V a + t <= il c0 - 1;   R <= upper (1 - t):  ih V a + t <= 1 - ih c0
        A, b, k = self.A, self.b, self.n_lo
        A[:k, :m] = -il[:, None] * self.V_lo
        A[k : k + ih.size, :m] = ih[:, None] * self.V_hi
        b[:k], b[k : k + ih.size] = il * c0 - 1.0, 1.0 - ih * c0
        top_lo, top_hi = self.top_min, hs.kHighsInf
        if self.lim2 is not None:  # |F|^2 -> (top_N / top_D) (w/wc)^(-2r) <= lim2
            if self.side == "zeros":
                top_hi = self.lim2 * other_top
            else:
                top_lo = max(top_lo, other_top / self.lim2)
        if not top_lo <= top_hi:
            return None
        lp = hs.HighsLp()
        lp.num_col_, lp.num_row_ = m + 1, A.shape[0]
        lp.col_cost_ = np.concatenate([np.zeros(m), [-1.0]])  # maximise t
        lp.col_lower_ = np.concatenate([np.full(m - 1, -hs.kHighsInf), [top_lo, -hs.kHighsInf]])
        lp.col_upper_ = np.concatenate([np.full(m - 1, hs.kHighsInf), [top_hi, 0.5]])
        lp.row_lower_, lp.row_upper_ = np.full(A.shape[0], -hs.kHighsInf), b
        lp.a_matrix_.format_ = hs.MatrixFormat.kColwise
        lp.a_matrix_.start_, lp.a_matrix_.index_ = self.start, self.index
        lp.a_matrix_.value_ = A.T.ravel()
        self.h.clearSolver()
        self.h.passModel(lp)
        self.h.run()
        if self.h.getModelStatus() != hs.HighsModelStatus.kOptimal:
            return None
        z = np.asarray(self.h.getSolution().col_value)
        if z[m] < MIN_MARGIN:
            return None
        return float(z[m]), z[:m]


@contextlib.contextmanager
def _silenced_stdout():
    sys.stdout.flush()
    saved = os.dup(1)
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
        try:
            yield
        finally:
            os.dup2(saved, 1)
            os.close(saved)


def _spectral(a: np.ndarray, w_scale: float, c0: float) -> np.ndarray:
    """Left-half-plane roots of R(-s^2) = c0 + sum a_k (-s^2 / w_scale^2)^k (the minimum-phase factor)."""
    m = a.size
    if m == 0:
        return np.zeros(0, complex)
    coeffs = np.zeros(2 * m + 1)  # ascending in s
    coeffs[0] = c0
    for k in range(1, m + 1):
        coeffs[2 * k] = a[k - 1] * (-1) ** k / w_scale ** (2 * k)
    roots = np.roots(coeffs[::-1])
    roots = roots[np.argsort(roots.real)][:m]  # the m roots of R(-s^2) farthest left
    return np.where(np.abs(roots.imag) <= 1e-9 * np.abs(roots), roots.real + 0j, roots)


def _match(roots: np.ndarray, n_real: int, n_pairs: int, damping) -> tuple[np.ndarray, list[tuple[float, float]]]:
    """Corner frequencies of ``n_real`` real corners and (frequency, damping) of ``n_pairs`` pairs.

    Roots that do not fit the split are converted: two real corners become a pair at their geometric
    mean (damping >= 1, clipped to the box), a pair becomes two real corners at its frequency.
    """
    real = sorted(float(-r.real) for r in roots if r.imag == 0)
    pairs = [(float(abs(r)), float(-r.real / abs(r))) for r in roots if r.imag > 0]
    while len(real) > n_real and len(pairs) < n_pairs:
        r1, r2 = min(itertools.pairwise(real), key=lambda p: np.log(p[1] / p[0]))
        real.remove(r1)
        real.remove(r2)
        wn = float(np.sqrt(r1 * r2))
        pairs.append((wn, (r1 + r2) / (2 * wn)))
    while len(pairs) > n_pairs and len(real) < n_real:
        wn, _ = pairs.pop()
        real += [wn, wn]
    real = np.sort(np.maximum(np.asarray(real[:n_real]), 1e-300))
    pairs = [(wn, float(np.clip(z, damping[0], damping[1]))) for wn, z in pairs[:n_pairs]]
    return real, pairs


def _with_corners(layout: Layout, x: np.ndarray, zeros: np.ndarray, poles: np.ndarray) -> np.ndarray:
    block = layout.prefilter
    st = block.structure
    sl = block.slices()
    out = x.copy()
    for roots, n_real, n_pairs, real_sl, pair_sl in ((zeros, st.real_zeros, st.complex_zeros, "zeros", "czeros"),
                                                     (poles, st.real_poles, st.complex_poles, "poles", "cpoles")):
        if roots is None:
            continue
        real, pairs = _match(roots, n_real, n_pairs, st.damping)
        out[sl[real_sl]] = np.log(real)
        for j, (wn, zeta) in enumerate(pairs):
            out[sl[pair_sl].start + 2 * j] = np.log(wn)
            out[sl[pair_sl].start + 2 * j + 1] = zeta
    return layout.clip(out)
