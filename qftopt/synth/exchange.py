"""The exchange loop of one start: solve on a working set, screen densely, add the worst violators, repeat.

Closed-loop stability is kept by continuity. A start is only accepted if all
its closed loops are stable; the stability and sensitivity specs bound
``|1 + L|`` away from zero at every working pair, and the screen adds every
dense point where they fail, so the Nyquist curve of no plant can cross -1
unseen between rounds. Whatever the argument, the screen computes the
closed-loop poles of every plant each round, and a round whose design has
an unstable loop is never accepted: its critical frequencies (the minimum of
``|1 + L|``) join the working set of the stability and sensitivity specs.

Each round starts from the last converged round's primal and dual solution (WARM_ROUNDS: IPOPT's warm start
with a small barrier parameter; a pair carried over keeps its multipliers), and the working set shrinks as well
as it grows: pairs far from binding for two rounds leave it, and the screen puts them back if they are violated
again (:mod:`.workingset`).

Between full screens (every FULL_EVERY rounds) a round screens only near the last full screen's worst plants and
frequencies (:meth:`.screen.Screen.focus`); a round whose focused screen finds no violation, or none to add, screens
in full before it ends, so that a round that declares convergence (or gives up) has seen every plant and frequency.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field

import numpy as np

from ..problem.model import Problem
from ..qft.family import PlantFamily
from . import nlp, nyquist, spreadmode
from .frequencies import stage_frequencies, subset, working_frequencies
from .screen import RowWorst, Screen, block_data
from .structure import Layout
from .workingset import Multipliers, WorkingSet

MARGIN_DB = 0.02  # NLP constraints hold with 0.02 dB to spare
TRACKING_SHARE = 0.05  # and a tracking constraint at most this fraction of the window between its bounds
MAX_ROUNDS = 15
MAX_FAILURES = 3  # a round that stops at IPOPT's iteration cap continues from its last iterate, this often in a row
ADD_PER_SPEC = 8  # new plants per violated spec and round
INITIAL_ROWS_PER_SPEC = 3
DIVERGED = 0.25  # a round whose design destabilises this fraction of the family is undone
TRUST = 0.5  # log units: the trust region of the round after such a round (halved up to three times)
NOISE_TOLERANCE = 2e-3  # log-squared units (0.009 dB): the noise peak between working points
WARM_ROUNDS = True  # a round starts from the last converged round's primal and dual solution
FULL_EVERY = 3  # a full screen at least every this many rounds, focused screens (Screen.focus) between


@dataclass(frozen=True)
class Margin:
    """What the NLP's constraints hold to spare, so that the dense certificate, which has none, passes between
    working points: ``db`` (dB) on every spec, and on tracking at most ``share`` of the window between its bounds
    (they close in on each other at low frequency, |T_U|, |T_L| -> 1)."""

    db: float = MARGIN_DB
    share: float = TRACKING_SHARE

    @property
    def log2(self) -> float:
        """``db`` in the NLP's log-squared units."""
        return 2 * np.log(10 ** (self.db / 20))

    def to_dict(self) -> dict:
        return {"db": self.db, "tracking_share": self.share}


@dataclass
class Round:
    index: int
    pairs: int
    plants: int
    nlp_status: str
    iterations: int
    build_seconds: float
    nlp_seconds: float
    screen_seconds: float
    worst_excess: float
    stable: bool
    objective: float
    dropped: int = 0  # pairs that left the working set after this round (:meth:`.workingset.WorkingSet.shrink`)
    solved_pairs: int = 0  # the pairs of this round's NLP (``pairs``: after the round's changes, the next round's)
    focused: bool = False  # the round's screen looked only near the last full screen's worst points


@dataclass
class StartResult:
    start: int
    status: str  # "screened" (the dense screen and the box search find no violation), "locally infeasible"
    # (IPOPT's Infeasible_Problem_Detected: a local verdict) or "not converged"
    x: np.ndarray
    objective: float
    rounds: list[Round] = field(default_factory=list)
    binding: list[dict] = field(default_factory=list)  # spec, plant row, frequency, excess
    seconds: float = 0.0
    working_set: WorkingSet | None = None  # the loop's last working set, to resume it (:func:`resume`)
    added: PlantFamily | None = None  # the plants the loop appended to the screen, in their row order
    multipliers: Multipliers | None = None  # the last converged round's, to warm-start a resumed loop
    margin: Margin | None = Margin()  # the NLP's margin of the last round; None: a design given, not solved for


def template_extremes(screen: Screen, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (row, frequency): at each frequency the plants of largest and smallest |P| and phase.

    These are the corners of the QFT template, where the spread of the
    closed-loop response over the family is decided.
    """
    j = np.clip(np.searchsorted(screen.w, w), 0, screen.w.size - 1)
    P = screen.P[:, j]
    phase = np.unwrap(np.angle(P), axis=1)
    picks = np.stack([np.argmax(np.abs(P), 0), np.argmin(np.abs(P), 0), np.argmax(phase, 0), np.argmin(phase, 0)])
    return picks.ravel(), np.tile(w, 4)


def initial_working_set(problem: Problem, screen: Screen, layout: Layout, x0: np.ndarray,
                        crossing_rule: bool) -> WorkingSet:
    """At every design frequency: the nominal plant of each model, the template corners, and the
    plants with the worst excess at x0 (a few per spec)."""
    fam = screen.family
    nominal_rows = [int(r) for r in fam.nominal_rows]
    ws = WorkingSet(len(problem.specs))
    corner_rows, corner_w = template_extremes(screen, np.asarray(problem.grid.design))
    w = np.union1d(working_frequencies(np.asarray(problem.grid.design)),
                   stage_frequencies(problem, screen.family, layout.controller.structure.integrators))
    excess = screen.excess(layout, x0)
    for k, spec in enumerate(problem.specs):
        worst_rows = np.argsort(excess[k].max)[-INITIAL_ROWS_PER_SPEC:]
        rows = sorted(set(nominal_rows) | {int(r) for r in worst_rows})
        ws_k = np.union1d(w, [f for f in (spec.min_frequency, spec.max_frequency) if w[0] < f < w[-1]])
        ws_k = ws_k[(ws_k >= spec.min_frequency) & (ws_k <= spec.max_frequency)]
        for r in rows:
            ws.add(k, [r] * ws_k.size, ws_k)
        cm = (corner_w >= spec.min_frequency) & (corner_w <= spec.max_frequency)
        ws.add(k, corner_rows[cm], corner_w[cm])
    if problem.objective.minimize == "noise_effort":
        for r in nominal_rows:
            ws.add(ws.noise, [r] * w.size, w)
    if crossing_rule:
        for r in nominal_rows:
            ws.add(ws.nyquist, [r] * w.size, w)
        ws.add(ws.nyquist, corner_rows, corner_w)
    return ws


def nyquist_applies(screen: Screen, layout: Layout) -> bool:
    """The Nyquist condition is used when it holds for every controller of the structure
    (open-loop stable plants, at most one integrator, a loop phase that starts above -180 degrees)."""
    return nyquist.applies(screen.family, layout.controller.structure.integrators, float(screen.w[0]))


def nlp_blocks(problem: Problem, screen: Screen, ws: WorkingSet, spread_k: int | None = None) -> list[nlp.SpecBlock]:
    blocks = []
    for k, spec in enumerate(problem.specs):
        if k == spread_k:  # spread mode: the pairs of plants in place of the tracking spec's pairs
            blocks.append(spreadmode.block(problem, screen, k, ws.spread))
            continue
        rows, w = ws.arrays(k)
        blocks.append(nlp.SpecBlock(spec.kind, block_data(problem, screen.family, spec, spec.kind, rows, w)))
    rows, w = ws.arrays(ws.noise)
    if problem.objective.minimize == "noise_effort":
        blocks.append(nlp.SpecBlock("noise_effort", block_data(problem, screen.family, None, "noise_effort", rows, w),
                                    noise_objective=True))
    rows, w = ws.arrays(ws.nyquist)
    blocks.append(nlp.SpecBlock("nyquist", block_data(problem, screen.family, None, "nyquist", rows, w,
                                                      phase=screen.pair_phase(rows, w))))
    rows, w = ws.arrays(ws.side)
    d = block_data(problem, screen.family, None, "side", rows, w, phase=screen.pair_phase(rows, w))
    for i, key in enumerate(ws.pairs[ws.side]):
        d[nlp.Row.UPPER, i], d[nlp.Row.LOWER, i] = ws.side_data[key]
    blocks.append(nlp.SpecBlock("side", d))
    return blocks


def add_crossing_sides(screen: Screen, layout: Layout, x: np.ndarray, ws: WorkingSet, rows: np.ndarray) -> int:
    """Record, for a design ``x`` whose closed loops are all stable, every crossing of the negative real
    axis by the loops of ``rows`` on the screen grid, with its side of -1 (:func:`.nyquist.side_excess`)."""
    ph = screen.phase_ph[rows] + np.broadcast_to(layout.controller.phase(x, screen.w), screen.w.shape)[None, :]
    with np.errstate(divide="ignore"):
        log_l2 = np.log(np.abs(layout.controller.evaluate(x, 1j * screen.w)[None, :] * screen.P[rows] * screen.H) ** 2)
    k = np.floor((ph + np.pi) / (2 * np.pi))
    i, j = np.nonzero(k[:, 1:] != k[:, :-1])
    level = -np.pi + 2 * np.pi * np.maximum(k[i, j + 1], k[i, j])
    jj = np.where(np.abs(ph[i, j] - level) <= np.abs(ph[i, j + 1] - level), j, j + 1)
    added = 0
    for ii, jc, lev in zip(i, jj, level):
        key = (int(rows[ii]), float(screen.w[jc]))
        if key in ws.pairs[ws.side]:
            continue
        ws.side_data[key] = (float(lev), 1.0 if log_l2[ii, jc] > 0 else -1.0)
        added += ws.add(ws.side, [key[0]], [key[1]])
    return added


def working_rows(ws: WorkingSet, screen: Screen) -> np.ndarray:
    """The rows of every working pair and the nominal rows, sorted."""
    rows = {r for p in ws.pairs for r, _ in p} | {int(r) for r in screen.family.nominal_rows}
    return np.array(sorted(rows), dtype=int)


def run(problem: Problem, layout: Layout, screen: Screen, x0: np.ndarray, start: int = 0,
        x_ref: np.ndarray | None = None, progress=None, working_set: WorkingSet | None = None,
        multipliers: Multipliers | None = None, margin: Margin = Margin()) -> StartResult:
    """The exchange loop from ``x0`` until the screen finds no violation and no unstable loop.

    ``working_set``: the pairs to begin with (:func:`resume`), instead of :func:`initial_working_set`'s;
    ``multipliers``: the dual solution at ``x0`` of a loop on that set, for the first round's warm start;
    ``margin``: what the NLP's constraints hold to spare (:class:`Margin`).
    """
    t_start = time.perf_counter()
    size = screen.family.size
    obj = problem.objective
    crossing_rule = nyquist_applies(screen, layout)
    spread_k = spreadmode.spread_index(problem)
    fixed = None if spread_k is None else slice(layout.prefilter.offset, layout.size)  # no constraint has F
    ws = working_set
    if ws is None:
        ws = initial_working_set(problem, screen, layout, x0, crossing_rule)
        if spread_k is not None:
            spreadmode.initial_pairs(problem, screen, layout, x0[: layout.size], spread_k, ws.spread)

    def result(status: str, binding: list[dict]) -> StartResult:
        added = subset(screen.family, np.arange(size, screen.family.size))
        return StartResult(start, status, x, nres.objective if nres else np.inf, rounds, binding,
                           time.perf_counter() - t_start, ws, added, multipliers, margin)

    fit_failure = None
    rounds: list[Round] = []
    x = np.asarray(x0, dtype=float)
    start_stable = np.all(screen.max_real_part(layout.controller.to_tf(x[: layout.size])) <= -problem.grid.min_decay)
    sides = not crossing_rule  # no crossing rule: keep every crossing on its side of -1
    if sides and start_stable:
        add_crossing_sides(screen, layout, x[: layout.size], ws, working_rows(ws, screen))
    nres = None
    failures = 0
    x_stable = x if start_stable else None
    trust = None
    noise_block = obj.minimize == "noise_effort"
    region, since_full = None, 0
    for index in range(MAX_ROUNDS):
        solved_pairs = ws.size
        blocks, keys = nlp_blocks(problem, screen, ws, spread_k), ws.block_keys(noise_block, spread_k)
        warm = multipliers.warm(keys, blocks) if WARM_ROUNDS and multipliers is not None and trust is None else None
        nres = nlp.solve(layout, blocks, x, obj.minimize, margin=margin.log2, share=margin.share,
                         frequency=obj.frequency, x_ref=x_ref, warm=warm, trust=trust, fixed=fixed)
        multipliers = Multipliers(keys, nres) if nres.success else None
        x = nres.x
        t0 = time.perf_counter()
        xd = x[: layout.size]
        focused = region is not None and since_full + 1 < FULL_EVERY
        excess = screen_excess(problem, screen, layout, xd, spread_k, region if focused else None)
        if focused and max(e.worst for e in excess) <= 0:  # a round that may converge screens in full
            focused, excess = False, screen_excess(problem, screen, layout, xd, spread_k)
        maxre = screen.max_real_part(layout.controller.to_tf(xd))
        unstable = np.nonzero(~(maxre <= -problem.grid.min_decay))[0]
        # pairs far from binding leave before the violators join (a violated one comes back, and stays)
        dropped = ws.shrink(keys, nres.slack, spread_k) if nres.success and unstable.size == 0 else 0
        added = add_violators(problem, screen, layout, xd, ws, excess, unstable)
        if focused and added == 0:  # nothing new near the last worst points: the round ends with a full screen
            focused, excess = False, screen_excess(problem, screen, layout, xd, spread_k)
            added = add_violators(problem, screen, layout, xd, ws, excess, unstable)
        worst = [e.worst for e in excess]
        if progress:
            for k, e in enumerate(excess):
                if worst[k] > 0:
                    i, j = e.where
                    progress(f"    {problem.specs[k].label}: worst at {screen.family.model_name(i)} "
                             f"w={screen.w[j]:.4g}, {int((e.max > 0).sum())} plants violate"
                             + (" (focused screen)" if focused else ""))
        if sides and unstable.size == 0:
            added += add_crossing_sides(screen, layout, xd, ws, working_rows(ws, screen))
        noise_added = _add_noise(problem, screen, layout, x, ws)
        nyq = screen.nyquist_excess(layout, xd, region if focused else None) if len(ws.pairs[ws.nyquist]) else None
        if nyq is not None:
            added += add_worst(ws, ws.nyquist, nyq, screen.w)
        if focused:
            since_full += 1
        else:
            since_full = 0
            region = screen.focus([e for k, e in enumerate(excess) if k != spread_k] + ([nyq] if nyq else []))
        rounds.append(Round(index, ws.size, ws.plants, nres.status, nres.iterations, nres.build_seconds,
                            nres.seconds, time.perf_counter() - t0, max(worst), unstable.size == 0, nres.objective,
                            dropped, solved_pairs, focused))
        if progress:
            progress(f"start {start} round {index}: {nres.status}, {nres.iterations} it, objective "
                     f"{nres.objective:.4f}, worst excess " + "/".join(f"{v:+.2g}" for v in worst) + ", "
                     f"{'stable' if unstable.size == 0 else f'{unstable.size} unstable'}, working set "
                     f"{rounds[-1].pairs} pairs / {rounds[-1].plants} plants ({dropped} dropped)")
        if max(worst) <= 0 and unstable.size == 0 and not noise_added:
            if spread_k is not None:  # the controller meets the spread: fit the prefilter, screen tracking
                fitted, fit_failure = spreadmode.fit_prefilter(problem, screen, layout, xd, spread_k,
                                                               excess[spread_k], ws.spread)
                if fitted is None:
                    break
                x = np.concatenate([fitted.x, x[layout.size :]])
                xd, excess = fitted.x, fitted.excess
                if progress:
                    progress(f"start {start} round {index}: spread met; prefilter fitted (relative margin "
                             f"{fitted.margin:.3g}), tracking screened")
            box_added = add_box_violators(problem, screen, layout, xd, ws)
            if not box_added:
                return result("screened", [])
            added += box_added
            if progress:
                progress(f"start {start} round {index}: the grid passes; the box search adds {box_added} plants "
                         f"between grid points")
        if nres.status == "Infeasible_Problem_Detected" or (added == 0 and not noise_added and nres.success):
            break
        failures = 0 if nres.success else failures + 1
        if failures >= MAX_FAILURES or not np.all(np.isfinite(x)):
            break  # IPOPT stopped short (iteration cap) in several rounds in a row: abandon the start
        if unstable.size == 0:
            x_stable, trust = x, None
        elif unstable.size > DIVERGED * screen.family.size:
            # the round left the stable region for much of the family: back to the last stable design,
            # whose critical frequencies the working set now holds, with a trust region that halves each time
            trust = TRUST if trust is None else trust / 2
            if x_stable is None or trust < TRUST / 8:
                break
            x = x_stable
    infeasible = nres is not None and nres.status == "Infeasible_Problem_Detected"
    if rounds and rounds[-1].focused:  # the binding specs come from a full screen
        excess = screen_excess(problem, screen, layout, xd, spread_k)
    # the last round's screen already belongs to the final x
    binding = ([] if fit_failure is None else [fit_failure]) + _binding(problem, screen, excess, maxre)
    return result("locally infeasible" if infeasible else "not converged", binding)


def resume(problem: Problem, layout: Layout, screen: Screen, r: StartResult, points: list[tuple[int | None, object]],
           x_ref: np.ndarray | None = None, progress=None, margin: Margin | None = None) -> StartResult:
    """Continue the exchange loop of ``r`` from its design and working set, with ``points`` added: pairs (spec index,
    :class:`qftopt.verify.boxsearch.BoxPoint`), e.g. the counterexamples of the interval proof (the exchange method
    with an exact separation oracle); ``margin``: the NLP's (default: ``r``'s). A spec index None is an unstable
    closed loop: the point's plant joins the screen, and the working set of every stability and sensitivity spec at
    the point's frequency.

    The screen is left as it was; the result's ``added`` holds ``r``'s plants, then the points', then the new loop's.
    """
    from ..verify.boxsearch import family_of

    size = screen.family.size
    ws = copy.deepcopy(r.working_set)
    try:
        screen.add_plants(r.added)
        rows = screen.add_plants(family_of(problem, [p for _, p in points]))
        for (k, p), row in zip(points, rows):
            ks = [k] if k is not None else [i for i, s in enumerate(problem.specs) if s.kind in ("stability", "sensitivity")]
            for i in ks:
                ws.add(i, [row], [max(p.frequency, float(screen.w[0]))])  # a real pole has frequency 0
        out = run(problem, layout, screen, r.x, start=r.start, x_ref=x_ref, progress=progress, working_set=ws,
                  multipliers=r.multipliers, margin=margin or r.margin or Margin())
        out.added = subset(screen.family, np.arange(size, screen.family.size))
    finally:
        screen.truncate(size)
    out.rounds = r.rounds + out.rounds
    out.seconds += r.seconds
    return out


def screen_excess(problem: Problem, screen: Screen, layout: Layout, x: np.ndarray, spread_k: int | None,
            region=None) -> list[RowWorst]:
    """Every spec's excess on the screen (on ``region`` only, when given: :meth:`.screen.Screen.focus`)."""
    excess = screen.excess(layout, x, region)
    if spread_k is not None:  # the controller's spread, not the tracking of the prefilter it has yet
        excess[spread_k] = spreadmode.screen_spread(problem, screen, layout, x, spread_k)
    return excess


def add_worst(ws: WorkingSet, k: int, e: RowWorst, w: np.ndarray) -> int:
    """Add the worst frequency of each of the ADD_PER_SPEC worst violating rows (spread mode: the extreme pair
    at each of the ADD_PER_SPEC worst frequencies)."""
    if isinstance(e, spreadmode.SpreadWorst):
        return spreadmode.add_pairs(ws.spread, e, w, ADD_PER_SPEC)
    added = 0
    for r in np.argsort(e.max)[::-1][:ADD_PER_SPEC]:
        if e.max[r] <= 0:
            break
        added += ws.add(k, [r], [w[e.arg[r]]])
    return added


def add_violators(problem, screen, layout, x, ws, excess, unstable) -> int:
    """Add the worst violators of each spec (``excess``, a screen of ``x``) to ``ws``, and for each row in
    ``unstable`` its critical frequency (the minimum of |1 + L|) to every stability and sensitivity spec's pairs."""
    added = sum(add_worst(ws, k, e, screen.w) for k, e in enumerate(excess))
    if unstable.size:
        loop = screen.loop(layout, x, unstable)
        crit = np.argmin(np.abs(1 + loop.L), axis=1)
        for k, spec in enumerate(problem.specs):
            if spec.kind in ("stability", "sensitivity"):
                added += ws.add(k, unstable, screen.w[crit])
    return added


def add_box_violators(problem, screen, layout, x, ws) -> int:
    """The exchange over the continuous parameter box: the local maxima of each spec's excess between
    grid points (:func:`qftopt.verify.boxsearch.box_worst`) that violate it join the screen and the working set."""
    from ..verify.boxsearch import box_worst, family_of

    G = lambda w: layout.controller.evaluate(x, 1j * np.asarray(w))
    F = lambda w: layout.prefilter.evaluate(x, 1j * np.asarray(w))
    found = box_worst(problem, (G, F), family=screen.family, frequencies=screen.w, store=screen.store)
    points = [(k, p) for k, pts in enumerate(found) for p in pts[:ADD_PER_SPEC]]
    if not points:
        return 0
    rows = screen.add_plants(family_of(problem, [p for _, p in points]))
    return sum(ws.add(k, [r], [p.frequency]) for (k, p), r in zip(points, rows))


def _add_noise(problem, screen, layout, x, ws) -> bool:
    """For minimize = noise_effort: add the dense peak if the epigraph variable is below it."""
    if problem.objective.minimize != "noise_effort":
        return False
    peak, i, j = screen.noise_peak(layout, x[: layout.size])
    if 2 * np.log(peak) <= x[layout.size] + NOISE_TOLERANCE:
        return False
    return ws.add(ws.noise, [i], [screen.w[j]]) > 0


def _binding(problem: Problem, screen: Screen, excess: list[RowWorst], maxre: np.ndarray) -> list[dict]:
    """The violated specs, each with its worst plant and frequency, then an unstable loop if any."""
    fam = screen.family
    out = []
    for spec, e in zip(problem.specs, excess):
        i, j = e.where
        if e.worst > 0:
            out.append({"spec": spec.label, "plant": fam.model_name(i), "parameters": fam.parameters_of(i),
                        "frequency": float(screen.w[j]), "excess": e.worst})
    if np.any(~(maxre <= -problem.grid.min_decay)):
        i = int(np.argmax(np.where(np.isnan(maxre), np.inf, maxre)))
        out.append({"spec": "closed-loop stability", "plant": fam.model_name(i), "parameters": fam.parameters_of(i),
                    "frequency": float("nan"), "excess": float(maxre[i])})
    return out
