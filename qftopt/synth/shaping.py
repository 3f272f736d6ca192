"""The global stage: bounds-first loop shaping over thousands of quasi-random controller shapes.

This is how a QFT engineer shapes a loop, made exhaustive. A *shape* is the controller with unit gain,
G1(s); with the gain g the nominal loop is L0 = g G1 P0 H, so at each design
frequency the shape fixes the phase of L0 and g only slides its magnitude. The QFT
bounds of every spec are computed once at the design frequencies over the design
family, on phase windows that cover the phases of all shapes (:mod:`.windows`). The
bound at a shape's phase forbids a union of magnitude intervals, i.e. a union of
log-gain intervals; their union over the design frequencies is one sort and sweep
(:func:`qftopt.qft.spread.union`), and its complement is the set of gains for which
the nominal loop clears every bound. No search over g is needed.

Shapes come from :mod:`.shapes` (Sobol draws, perturbations), the Nyquist test's unstable gains from
:mod:`.stablegains`, the starts from the ranked candidates by :mod:`.walk`; the work is shared by ``--jobs``
processes (:mod:`.stagework`).

Each shape gives a candidate at the lowest point of each of its first allowed gain
intervals (plus a small margin). Candidates are ranked by the objective, which is
monotone in g for ``gain_at`` and ``hf_gain`` and estimated on the template corners
for ``noise_effort``. A first pass ranks every shape on COARSE_ROWS phase rows per
frequency; the EXACT best are evaluated again, each at its own phases. The spread bound
assumes a prefilter of any shape, so shapes are also checked for a prefilter that the
structure can realise (the convex step of :mod:`.prefilter`, with few pole placements),
and cross-entropy rounds perturb the best realisable shapes (REFINE_SIGMAS). The starts
are then taken in rank order: the nominal closed loops must be stable, the prefilter is
fitted, the start must differ from those already taken, and every closed loop of the
screened family must be stable.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..problem.model import Problem
from ..qft import family as fam
from ..qft.spread import union
from .frequencies import stage_frequencies
from .prefilter import PrefilterFitter, gain_ceiling
from .screen import Screen
from .shapes import draw_shapes, perturb
from .stablegains import MIN_WIDTH_DB, unstable_gains
from .stagework import StageWork, first_passing
from .structure import Layout
from .walk import FIT_MARGIN, QUICK_PLACEMENTS, prefilter_guess, walk
from .windows import WindowBounds, stage_data, window_bounds

SHAPES_LOG2 = 12  # 4096 shapes
COARSE_ROWS = 32  # phase rows per frequency of the first pass over every shape
EXACT = 64  # shapes of the second pass, each at its own phases
REFINE_SIGMAS = (0.5, 0.35, 0.2)  # log-corner spread of the refinement rounds around the elite shapes
ELITE, PER_ELITE = 16, 24  # elite shapes per round, and perturbations of each
UNREALISABLE = 1e6  # rank penalty of a shape without a realisable prefilter
SEED_SCAN = 400  # shapes of the coarse ranking scanned for realisable seeds
ELITE_SCAN = 48  # best shapes checked for a realisable prefilter when the elite is chosen
GAIN_MARGIN_DB = 0.5  # into an allowed gain interval, at most half its width
INTERVALS = 3  # candidates per shape: the lowest allowed intervals


@dataclass
class StageResult:
    starts: list[np.ndarray]
    shapes: int
    feasible: int  # shapes with at least one gain interval that clears every bound
    examined: int
    seconds: float
    best_objective: float  # the estimate of the best start, before the NLP
    binding: list[str] = field(default_factory=list)  # with no start: the specs that no shape clears alone


def _binding_specs(problem: Problem, bounds: WindowBounds, L1: np.ndarray, phase: np.ndarray,
                   unstable) -> list[str]:
    """The specs whose bounds alone (with the nominal Nyquist test) no drawn shape clears at any gain."""
    out = []
    for spec in problem.specs:
        lo, _ = allowed_gains(bounds, L1, phase, unstable, which=spec.label)
        if not np.any(~np.isnan(lo)):
            out.append(spec.label)
    return out


def allowed_gains(bounds: WindowBounds, L1: np.ndarray, phase: np.ndarray,
                  extra: tuple[np.ndarray, np.ndarray] | None = None,
                  which: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Allowed intervals of 20 log10 g for loops L0 = g L1 at the bound frequencies.

    Parameters
    ----------
    bounds : the bounds on phase windows that cover ``phase``.
    L1 : (n_shapes, n_freq) complex, the nominal loop of each shape at unit gain.
    phase : (n_shapes, n_freq) degrees, the phase of L1 (any branch).
    extra : more forbidden intervals of 20 log10 g, (n_shapes, m) each (the Nyquist test's).
    which : one spec's label to use its bounds alone (default: all specs).

    Returns
    -------
    lo, hi : (n_shapes, n_int) dB, sorted disjoint allowed intervals, nan-padded.
    """
    with np.errstate(divide="ignore"):
        m0 = 20 * np.log10(np.abs(L1))
    lo, hi = bounds.forbidden(phase, which)
    lo, hi = lo - m0[..., None], hi - m0[..., None]
    n = L1.shape[0]
    lo, hi = lo.reshape(n, -1), hi.reshape(n, -1)
    if extra is not None and extra[0].shape[1]:
        lo, hi = np.concatenate([lo, extra[0]], axis=1), np.concatenate([hi, extra[1]], axis=1)
    f_lo, f_hi = union(lo, hi)
    # the complement of the forbidden union: gaps below, between and above the merged intervals
    first = np.where(np.isnan(f_lo[:, :1]), np.inf, f_lo[:, :1])
    a_lo = np.concatenate([np.full((n, 1), -np.inf), f_hi], axis=1)
    a_hi = np.concatenate([first, f_lo[:, 1:], np.full((n, 1), np.inf)], axis=1)
    last = np.sum(~np.isnan(f_hi), axis=1)  # after the last merged interval, the gap is open above
    a_hi[np.arange(n), last] = np.inf
    with np.errstate(invalid="ignore"):  # inf - inf: an interval that is empty anyway
        wide = a_hi - a_lo > MIN_WIDTH_DB
    valid = wide & ~np.isnan(a_lo) & (np.arange(a_lo.shape[1])[None, :] <= last[:, None])
    return np.where(valid, a_lo, np.nan), np.where(valid, a_hi, np.nan)


def candidate_gains(a_lo: np.ndarray, a_hi: np.ndarray) -> np.ndarray:
    """One gain (dB) per allowed interval: its lowest point plus a margin; (n, INTERVALS), nan-padded.

    An interval open below (no bound asks for gain there) gets its top minus the margin; a shape
    that no bound constrains at all gets 0 dB.
    """
    margin = np.minimum(GAIN_MARGIN_DB, 0.5 * (a_hi - a_lo))
    with np.errstate(invalid="ignore"):
        g = np.where(np.isfinite(a_lo), a_lo + margin, np.where(np.isfinite(a_hi), a_hi - GAIN_MARGIN_DB, 0.0))
    g = np.where(np.isnan(a_lo), np.nan, g)
    rank = np.cumsum(~np.isnan(g), axis=1) - 1
    out = np.full((g.shape[0], INTERVALS), np.nan)
    r, c = np.nonzero(~np.isnan(g) & (rank < INTERVALS))
    out[r, rank[r, c]] = g[r, c]
    return out


def _noise_proxy(problem: Problem, G: np.ndarray, P: np.ndarray, H: np.ndarray) -> np.ndarray:
    """max |G H/(1 + G P H)| over the given plants and frequencies; G (n, nw), P (nw, rows)."""
    with np.errstate(all="ignore"):
        v = np.abs(G[:, :, None] * H[None, :, None] / (1 + G[:, :, None] * P[None] * H[None, :, None]))
    return np.log(np.nanmax(v.reshape(v.shape[0], v.shape[1] * v.shape[2]), axis=1))  # n may be 0 (no shapes)


def _objective(problem: Problem, layout: Layout, X: np.ndarray, lg: np.ndarray, w: np.ndarray,
               corners: np.ndarray, x_ref: np.ndarray | None) -> np.ndarray:
    """Estimated objective of shapes ``X`` (n, controller vars) at natural log gains ``lg`` (n,);
    ``corners`` (n_freq, rows) are plant responses at the frequencies ``w`` for the noise estimate."""
    minimize = problem.objective.minimize
    block = layout.controller
    Xg = X.copy()
    Xg[:, 0] = lg
    if minimize == "hf_gain":
        return block.log_hf_gain(Xg.T)
    if minimize == "gain_at":
        w = problem.objective.frequency
        return np.log(np.abs(block.evaluate(Xg.T[:, :, None], 1j * np.array([w]))[:, 0]))
    if minimize == "noise_effort":
        G = block.evaluate(Xg.T[:, :, None], 1j * w)
        return _noise_proxy(problem, G, corners, problem.sensor_response(w))
    if minimize == "nearest_reference" and x_ref is not None:
        return np.sum((Xg - x_ref[None, : block.size]) ** 2, axis=1)
    return lg


def run(problem: Problem, layout: Layout, screen: Screen, n_starts: int, seed: int = 0,
        x_ref: np.ndarray | None = None, taken: list[np.ndarray] | None = None, progress=None,
        jobs: int = 1) -> StageResult:
    """``n_starts`` stable, distinct start vectors (full NLP layout), best estimated objective first.

    ``taken`` are starts already chosen (the reference design): new starts must differ from them. ``jobs``
    processes share the window bounds, the quick prefilter checks and the unstable-gain tests (one pool,
    :mod:`.stagework`); the result does not depend on them.
    """
    t0 = time.perf_counter()
    if n_starts <= 0:
        return StageResult([], 0, 0, 0, 0.0, np.inf)
    design_family = fam.build(problem, problem.grid.parameter_points)
    w = stage_frequencies(problem, design_family, layout.controller.structure.integrators)
    wd = np.asarray(problem.grid.design, dtype=float)
    data = {**stage_data(problem, design_family, w, gain_ceiling(layout, w)), "layout": layout,
            "fitter": PrefilterFitter(problem, layout, screen), "guess": prefilter_guess(layout, wd)}
    with StageWork(data, jobs) as work:
        return _run(problem, layout, screen, n_starts, seed, x_ref, taken, progress, work, t0)


def _run(problem, layout, screen, n_starts, seed, x_ref, taken, progress, work: StageWork, t0) -> StageResult:
    d = work.data
    design_family, w, P, fitter, wd = d["family"], d["w"], d["P_all"], d["fitter"], np.asarray(problem.grid.design)
    P0H = P[design_family.nominal] * d["H_all"]
    block = layout.controller
    X = draw_shapes(block, (wd[0], wd[-1]), SHAPES_LOG2, seed)
    loops = lambda Y: (block.evaluate(Y.T[:, :, None], 1j * w) * P0H[None, :],
                       np.degrees(block.phase(Y.T[:, :, None], w) + np.angle(P0H)[None, :]))
    L1, phase = loops(X)
    corner_rows = np.stack([np.argmax(np.abs(P), 0), np.argmin(np.abs(P), 0)])
    corners = np.concatenate([P[corner_rows, np.arange(w.size)].T, P[design_family.nominal_rows].T], axis=1)
    estimate = lambda Y, L, ph, n_rows: _estimate(problem, layout, Y, L, ph, corners, x_ref, n_rows, work)
    # pass 1: every shape against bounds on COARSE_ROWS rows per frequency
    coarse = estimate(X, L1, phase, COARSE_ROWS)
    seconds = coarse.bounds.seconds
    # pass 2: the EXACT best distinct shapes, each against the bounds at its own phases (a tracking bound's
    # edge can move by dB per degree); then REFINE rounds around the best of them (cross-entropy style)
    chunk = 1 if work.jobs <= 1 else 4 * work.jobs  # quick checks ahead of the scans, in parallel

    def quick_ok(xgs: list[np.ndarray]) -> list[bool]:
        return work.map(_quick_task, xgs) if fitter.active else [True] * len(xgs)

    ranked_coarse = _distinct_shapes(coarse.shape[np.argsort(coarse.obj, kind="stable")], X.shape[0])
    top = ranked_coarse[:EXACT]
    in_top = set(top.tolist())
    # seeds: the best shapes, in the coarse ranking, whose prefilter the structure can realise (the spread
    # bound assumes a prefilter of any shape; a structure with F(inf) <= 1 cannot lift a sagging |T|)
    seeds = []
    if fitter.active:
        first = {int(s): i for i, s in reversed(list(enumerate(coarse.shape)))}

        def coarse_gain(s: int) -> np.ndarray:
            xg = X[s].copy()
            xg[0] = coarse.lg[first[s]]
            return xg

        scan = [int(s) for s in ranked_coarse[:SEED_SCAN] if int(s) not in in_top]
        seeds = first_passing(scan, {}, lambda ss: quick_ok([coarse_gain(s) for s in ss]), ELITE, len(scan), {},
                              chunk)
    top = np.concatenate([top, np.array(seeds, dtype=int)])
    if top.size == 0:  # no shape clears the bounds: nothing to refine
        return _no_start(problem, X, L1, phase, coarse, w, seconds, t0, progress)
    pool, pool_est = X[top], estimate(X[top], L1[top], phase[top], top.size)
    seconds += pool_est.bounds.seconds
    rng = np.random.default_rng(seed)
    lo_b, hi_b = block.bounds()
    # shape (pool row) -> whether a prefilter of the structure can place its spread; the seeds were checked
    realisable = {len(in_top) + k: True for k in range(len(seeds))}
    ahead: dict[int, bool] = {}  # checks made ahead of the scans

    def pool_gain(i: int) -> np.ndarray:
        c = int(np.argmin(np.where(pool_est.shape == i, pool_est.obj, np.inf)))
        xg = pool[i].copy()
        xg[0] = pool_est.lg[c]
        return xg

    def realisable_first(ranked: np.ndarray) -> np.ndarray:
        """The first ELITE shapes of ``ranked`` with a realisable prefilter: shapes already known count at no
        cost, at most ELITE_SCAN others are checked."""
        got = first_passing([int(i) for i in ranked], realisable, lambda ii: quick_ok([pool_gain(i) for i in ii]),
                            ELITE, ELITE_SCAN, ahead, chunk)
        return np.array(got, dtype=int)

    for sigma in REFINE_SIGMAS:
        ranked_shapes = _distinct_shapes(pool_est.shape[np.argsort(pool_est.obj, kind="stable")], pool.shape[0])
        elite = realisable_first(ranked_shapes)
        if elite.size == 0:
            break  # no realisable prefilter among the best shapes: nothing to refine
        Y = perturb(block, pool[elite], sigma, PER_ELITE, rng, lo_b, hi_b)
        est = estimate(Y, *loops(Y), Y.shape[0])
        seconds += est.bounds.seconds
        est.shape = est.shape + pool.shape[0]
        pool = np.vstack([pool, Y])
        pool_est = _Estimates(np.concatenate([pool_est.shape, est.shape]), np.concatenate([pool_est.lg, est.lg]),
                              np.concatenate([pool_est.obj, est.obj]), pool_est.bounds, None)
    # shapes whose prefilter the quick check found unrealisable go after every other estimated shape
    realisable_first(_distinct_shapes(pool_est.shape[np.argsort(pool_est.obj, kind="stable")], pool.shape[0]))
    penalty = np.array([UNREALISABLE if realisable.get(int(i)) is False else 0.0 for i in pool_est.shape])
    ranked = np.argsort(pool_est.obj + penalty, kind="stable")
    rest = np.argsort(coarse.obj, kind="stable")
    X = np.vstack([pool, X])
    shape_of = np.concatenate([pool_est.shape[ranked], coarse.shape[rest] + pool.shape[0]])
    lg = np.concatenate([pool_est.lg[ranked], coarse.lg[rest]])
    obj = np.concatenate([pool_est.obj[ranked], coarse.obj[rest]])
    starts, examined, best = walk(layout, screen, fitter, X, shape_of, lg, obj, n_starts, taken, wd)
    bounds = coarse.bounds
    result = StageResult(starts, X.shape[0], int(np.unique(coarse.shape).size), examined,
                         time.perf_counter() - t0, best)
    if not starts:
        result.binding = _binding_specs(problem, bounds, L1, phase, coarse.unstable)
    if progress:
        progress(f"global stage: {result.shapes} shapes, {result.feasible} of the first {2**SHAPES_LOG2} clear "
                 f"the bounds at {w.size} frequencies, {examined} examined, {len(starts)} starts "
                 f"({result.seconds:.2f} s, bounds {seconds:.2f} s, {work.jobs} processes)")
    return result


def _quick_task(d: dict, xg: np.ndarray) -> bool:
    """Whether the structure realises a prefilter for the controller ``xg`` within FIT_MARGIN, by the quick
    fit (QUICK_PLACEMENTS pole placements): a task of :class:`.stagework.StageWork`."""
    fit = d["fitter"].fit(np.concatenate([xg, d["guess"]]), placements=QUICK_PLACEMENTS, need=FIT_MARGIN)
    return fit is not None and fit[1] >= FIT_MARGIN


@dataclass
class _Estimates:
    shape: np.ndarray  # (n,) index of each candidate's shape
    lg: np.ndarray  # (n,) natural log gain of each candidate
    obj: np.ndarray  # (n,) its estimated objective
    bounds: WindowBounds
    unstable: tuple[np.ndarray, np.ndarray] | None


def _estimate(problem, layout, X, L1, phase, corners, x_ref, n_rows, work: StageWork) -> _Estimates:
    """Candidates (shape, gain, objective estimate) of shapes ``X`` against bounds on ``n_rows`` phase rows."""
    d = work.data
    w = d["w"]
    bounds = window_bounds(problem, d["family"], w, phase, n_phase=n_rows, f_ceiling=d["f_ceiling"], work=work)
    a_lo, a_hi = allowed_gains(bounds, L1, phase)
    clear = np.any(~np.isnan(a_lo), axis=1)  # the stability test is for shapes that clear the bounds
    # and for the gains they leave: elsewhere a gain is forbidden whether the loop is stable or not
    unstable = unstable_gains(problem, layout, d["family"], X[clear], work=work, allowed=(a_lo[clear], a_hi[clear]))
    if unstable is not None:
        full = [np.full((X.shape[0], max(u.shape[1], 1)), np.nan) for u in unstable]
        for f, u in zip(full, unstable):
            f[clear, : u.shape[1]] = u
        unstable = (full[0], full[1])
    a_lo, a_hi = allowed_gains(bounds, L1, phase, unstable)
    gains_db = candidate_gains(np.where(clear[:, None], a_lo, np.nan), np.where(clear[:, None], a_hi, np.nan))
    shape_of, slot = np.nonzero(~np.isnan(gains_db))
    lg = gains_db[shape_of, slot] / 20 * np.log(10)
    obj = _objective(problem, layout, X[shape_of], lg, w, corners, x_ref)
    return _Estimates(shape_of, lg, obj, bounds, unstable)


def _no_start(problem, X, L1, phase, coarse, w, seconds, t0, progress) -> StageResult:
    result = StageResult([], X.shape[0], 0, 0, time.perf_counter() - t0, np.inf)
    result.binding = _binding_specs(problem, coarse.bounds, L1, phase, coarse.unstable)
    if progress:
        progress(f"global stage: {X.shape[0]} shapes, none clears the bounds at {w.size} frequencies "
                 f"({result.seconds:.2f} s, bounds {seconds:.2f} s)")
    return result


def _distinct_shapes(ranked: np.ndarray, n: int) -> np.ndarray:
    """The first ``n`` distinct values of ``ranked`` (shape indices in rank order)."""
    _, first = np.unique(ranked, return_index=True)
    return ranked[np.sort(first)][:n]
