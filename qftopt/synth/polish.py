"""Feasible polish from the incumbent: a trust-region exchange whose every accepted step passes the dense screen.

The exchange loop ends where its NLP, on the working pairs with a margin to spare, has a local optimum; between
working pairs the dense certificate may hold with room left. From a design that stands, the polish seeds the
working set with the design's near-active pairs over the whole screen grid (every plant and frequency where a
spec's excess is a local maximum along frequency within NEAR_DB of its bound, not only the design frequencies),
then repeats: solve the NLP with every variable within a trust region of the current design (the layout's
scaled coordinates: log units, a quarter of it for dampings, :func:`.nlp.solve`), screen the step densely (the
grid, its peaks refined between grid frequencies, then the box search between grid plants), and accept it only
if every spec holds and every closed loop is stable. An accepted step grows the trust region and adds the new
design's near-active pairs; a rejected one shrinks it and adds the screen's violators (the exchange method's
cut; the box search's plants join the screen). The polish stops when a step no longer improves the objective,
the region has shrunk below MIN_TRUST, after MAX_STEPS steps, or when its time budget is spent; the caller
certifies the design it returns (:mod:`.solve`), and polishes again with the certificate's worst points if it
fails.

Not for ``noise_effort`` (its objective, the dense noise peak, is an epigraph variable the working set only
bounds from below) nor for a tracking spec in spread mode (the prefilter is fitted after the loop).
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass

import numpy as np

from ..problem.model import Problem
from ..qft import dense
from ..qft import specs as sp
from ..verify import verdict
from ..verify.boxsearch import BoxPoint, family_of
from ..verify.sampled import Report
from . import exchange, nlp, spreadmode
from .frequencies import subset
from .screen import CHUNK, Screen, pair_response
from .structure import Layout
from .workingset import Multipliers

SECONDS = verdict.POLISH_TIME  # the polish's time budget (s) in the API and the CLI; a step already begun ends
NEAR_DB = 0.5  # dB: a pair whose excess is within this of its bound (a relative 5.9 % on a magnitude spec) seeds
MAX_PAIRS = 100  # near-active pairs per spec and design, those of largest excess first
TRUST0, TRUST_MAX, MIN_TRUST = 0.05, 1.0, 1e-4  # log units: the trust region's first, largest and last radius
GROW, SHRINK = 2.0, 0.5  # its factor after an accepted and after a rejected step
MAX_STEPS = 20
WARM = True  # each step's NLP starts from the last accepted design's multipliers (a new pair's at zero)
IMPROVE = 1e-7  # natural log units: a step that improves the objective by less ends the polish
# the NLP's margin: the steps are accepted by the screen, so the margin only needs to exceed IPOPT's constraint
# tolerance (1e-7 in log-squared units, about 4e-7 dB) and what the certificate's refinement between grid
# frequencies adds (the screen grid is the check grid)
MARGIN = exchange.Margin(2e-4, 5e-4)


@dataclass
class Polish:
    """What the polish did: ``result`` (a StartResult whose ``x`` passed the screen; None if no step was
    accepted), the objective before and after, the steps tried and accepted, and its seconds."""

    result: exchange.StartResult | None
    before: float
    after: float
    steps: int
    accepted: int
    seconds: float
    reason: str  # why it stopped

    def to_dict(self) -> dict:
        return {"before": self.before, "after": self.after, "steps": self.steps, "accepted": self.accepted,
                "seconds": self.seconds, "reason": self.reason}


def applies(problem: Problem) -> bool:
    """Whether the polish runs on ``problem`` (not noise_effort, no tracking spec in spread mode)."""
    return problem.objective.minimize != "noise_effort" and spreadmode.spread_index(problem) is None


def near_active(problem: Problem, screen: Screen, layout: Layout, x: np.ndarray,
                near_db: float = NEAR_DB, limit: int = MAX_PAIRS) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per spec, the pairs (rows, frequencies, excess) of design ``x`` at each local maximum of a row's excess along
    the screen's frequencies that is within ``near_db`` of the bound (violated ones too), at most ``limit`` per
    spec, largest excess first: the semi-infinite constraint's candidate active points over the whole grid. Each
    maximum is refined between its grid neighbours (the vertex of the parabola through the three in log frequency,
    where its exact excess is larger than the grid point's), so that the pair stands for the peak the certificate
    refines to, not the grid point below it."""
    w, s = screen.w, 1j * screen.w
    G, F = layout.controller.evaluate(x, s), layout.prefilter.evaluate(x, s)
    floor = [-near_db if spec.kind == "tracking" else 10 ** (-near_db / 20) - 1 for spec in problem.specs]
    found = [([], [], []) for _ in problem.specs]
    for start in range(0, screen.family.size, CHUNK):
        sel = np.arange(start, min(screen.family.size, start + CHUNK))
        P, Pd = screen.store.block(sel)
        loop = sp.Loop(P=P, G=G, F=F, H=screen.H, Pd=Pd)
        for k, spec in enumerate(problem.specs):
            e = dense.excess(spec, loop, w, problem.constants)
            pad = np.pad(e, ((0, 0), (1, 1)), constant_values=-np.inf)
            i, j = np.nonzero((e >= pad[:, :-2]) & (e >= pad[:, 2:]) & (e > floor[k]))
            found[k][0].append(sel[i])
            found[k][1].append(j)
            found[k][2].append(e[i, j])
    out = []
    for k, (rows, cols, vals) in enumerate(found):
        rows, cols, vals = (np.concatenate(a) for a in (rows, cols, vals))
        top = np.argsort(vals, kind="stable")[::-1][:limit]
        rows, cols, vals = rows[top].astype(int), cols[top], vals[top]
        wk = _vertex(screen, layout, x, k, rows, cols, vals)
        ek = pair_excess(problem, screen, layout, x, k, rows, wk)
        better = np.isfinite(ek) & (ek > vals)
        out.append((rows, np.where(better, wk, w[cols]), np.where(better, ek, vals)))
    return out


def pair_excess(problem: Problem, screen: Screen, layout: Layout, x: np.ndarray, k: int, rows: np.ndarray,
                w: np.ndarray) -> np.ndarray:
    """The excess of spec ``k`` (:func:`qftopt.qft.specs.violation`) of design ``x`` at the pairs (rows[i], w[i])
    of the screen's family; shape (n_pairs,)."""
    spec = problem.specs[k]
    s = 1j * w
    Pd = pair_response(screen.family, rows, w, "disturbance") if spec.kind == "disturbance" else None
    loop = sp.Loop(P=pair_response(screen.family, rows, w), G=layout.controller.evaluate(x, s),
                   F=layout.prefilter.evaluate(x, s), H=problem.sensor_response(w), Pd=Pd)
    return dense.excess(spec, loop, w, problem.constants)


def _vertex(screen: Screen, layout: Layout, x: np.ndarray, k: int, rows: np.ndarray, cols: np.ndarray,
            vals: np.ndarray) -> np.ndarray:
    """The frequency of the vertex of the parabola in log w through each peak's grid point and its two neighbours
    (the grid point itself at the grid's ends or where the three do not curve down)."""
    w = screen.w
    inner = (cols > 0) & (cols < w.size - 1)
    out = w[cols].copy()
    if not inner.any():
        return out
    c = cols[inner]
    u = np.log(w)
    u0, u1, u2 = u[c - 1], u[c], u[c + 1]
    problem = screen.problem
    e0 = pair_excess(problem, screen, layout, x, k, rows[inner], w[c - 1])
    e2 = pair_excess(problem, screen, layout, x, k, rows[inner], w[c + 1])
    e1 = vals[inner]
    # the parabola's slope and curvature from divided differences
    d01, d12 = (e1 - e0) / (u1 - u0), (e2 - e1) / (u2 - u1)
    curv = (d12 - d01) / (u2 - u0)
    with np.errstate(all="ignore"):
        v = 0.5 * (u0 + u1) - d01 / (2 * curv)
    ok = np.isfinite(v) & (curv < 0)
    out[np.nonzero(inner)[0][ok]] = np.exp(np.clip(v[ok], u0[ok], u2[ok]))
    return out


def report_points(problem: Problem, report: Report) -> list[tuple[int, BoxPoint]]:
    """The failed specs of a sampled certificate as (spec index, point): where the certificate found each one's
    worst (a grid plant refined in frequency, or a plant of the box search between grid plants)."""
    names = [m.name for m in problem.plants]
    out = []
    for k, r in enumerate(report.specs):
        if not r.ok and r.at.get("plant") in names:
            out.append((k, BoxPoint(names.index(r.at["plant"]), dict(r.at["parameters"]), float(r.at["frequency"]),
                                    float(r.worst - r.bound))))
    return out


def polish(problem: Problem, layout: Layout, screen: Screen, r: exchange.StartResult, x_ref: np.ndarray | None = None,
           progress=None, seconds: float = SECONDS, points: list[tuple[int, BoxPoint]] = ()) -> Polish:
    """Polish ``r`` (a result that passed the screen and the sampled certificate) within ``seconds``; ``points``
    (spec index, :class:`qftopt.verify.boxsearch.BoxPoint`), e.g. where the certificate refuted an earlier polish
    (:func:`report_points`), join the screen and the working set first.

    Returns the :class:`Polish`; its ``result`` carries the working set, the screen plants (``r``'s, then the
    points') and the last multipliers, so that a refutation of the design resumes the exchange loop from there
    (:func:`.exchange.resume`). The screen is left as it was.
    """
    t0 = time.perf_counter()
    obj = problem.objective
    size = screen.family.size
    x, value = np.asarray(r.x, dtype=float), float(r.objective)
    before = value
    steps = accepted = 0
    reason = f"{MAX_STEPS} steps"
    multipliers = r.multipliers
    ws = copy.deepcopy(r.working_set)
    crossing_rule = exchange.nyquist_applies(screen, layout)
    try:
        screen.add_plants(r.added)
        if points:
            rows = screen.add_plants(family_of(problem, [p for _, p in points]))
            for (k, p), row in zip(points, rows):
                ws.add(k, [row], [max(p.frequency, float(screen.w[0]))])

        def seed(peaks) -> None:
            for k, (rows, w, _) in enumerate(peaks):
                ws.add(k, rows, w)

        seed(near_active(problem, screen, layout, x[: layout.size]))
        trust = TRUST0
        while steps < MAX_STEPS:
            if time.perf_counter() - t0 > seconds:
                reason = "budget spent"
                break
            if trust < MIN_TRUST:
                reason = "trust region below its last radius"
                break
            steps += 1
            blocks, keys = exchange.nlp_blocks(problem, screen, ws), ws.block_keys(False, None)
            warm = multipliers.warm(keys, blocks) if WARM and multipliers is not None else None
            res = nlp.solve(layout, blocks, x, obj.minimize, margin=MARGIN.log2, share=MARGIN.share,
                            frequency=obj.frequency, x_ref=x_ref, trust=trust, warm=warm)
            xd = res.x[: layout.size]
            if not (res.success and np.all(np.isfinite(res.x))):
                trust *= SHRINK
                continue
            cand = float(nlp.objective_expr(layout, obj.minimize, res.x, obj.frequency, x_ref))
            if cand >= value - IMPROVE:
                reason = "no better step within the trust region"
                break
            # the screen's grid, then its peaks refined between grid frequencies (as the certificate refines them)
            excess = exchange.screen_excess(problem, screen, layout, xd, None)
            unstable = np.nonzero(~(screen.max_real_part(layout.controller.to_tf(xd)) <= -problem.grid.min_decay))[0]
            nyq = screen.nyquist_excess(layout, xd) if crossing_rule and ws.pairs[ws.nyquist] else None
            peaks = near_active(problem, screen, layout, xd)
            ok = (max(e.worst for e in excess) <= 0 and unstable.size == 0 and (nyq is None or nyq.worst <= 0)
                  and all(not (e > 0).any() for _, _, e in peaks))
            # and the box between the grid's plants, as the exchange loop's last step: its violators join
            box = exchange.add_box_violators(problem, screen, layout, xd, ws) if ok else 0
            ok = ok and box == 0
            if ok:
                x, value, multipliers = res.x, cand, Multipliers(keys, res)
                accepted += 1
                trust = min(trust * GROW, TRUST_MAX)
                seed(peaks)
                if not crossing_rule:
                    exchange.add_crossing_sides(screen, layout, xd, ws, exchange.working_rows(ws, screen))
            else:
                trust *= SHRINK
                exchange.add_violators(problem, screen, layout, xd, ws, excess, unstable)
                for k, (rows, w, e) in enumerate(peaks):
                    ws.add(k, rows[e > 0], w[e > 0])
                if nyq is not None and nyq.worst > 0:
                    exchange.add_worst(ws, ws.nyquist, nyq, screen.w)
            if progress:
                progress(f"polish step {steps}: {'accepted' if ok else 'rejected'} ({res.iterations} it), "
                         f"objective {cand:.6g} "
                         f"(incumbent {value:.6g}), trust region {trust:.3g}, working set {ws.size} pairs")
        added = subset(screen.family, np.arange(size, screen.family.size))
    finally:
        screen.truncate(size)
    out = None
    if accepted:
        out = exchange.StartResult(r.start, "screened", x, value, r.rounds, [], r.seconds, ws, added, multipliers,
                                   MARGIN)
    return Polish(out, before, value, steps, accepted, time.perf_counter() - t0, reason)
