"""Problem -> Design: multi-start exchange loops, the best screened design, independent verification and proof.

The chain, in the spirit of cvxpy's reductions: the problem's structures
become an NLP layout (:mod:`.structure`), the family and specs become
working-set data (:mod:`.screen`), IPOPT solves (:mod:`.nlp`) inside the
exchange loop (:mod:`.exchange`), and the NLP vector maps back to a
:class:`qftopt.lti.design.Design`, which :func:`qftopt.verify.sampled.certify` must pass. The interval
proof (:mod:`qftopt.verify.rigorous`) then runs on it within a budget: a counterexample it finds joins the
working set and the exchange loop goes on (an exact separation oracle), so the design returned is proved,
or verified with the proof's unresolved fractions. The candidates (every start's screened result, and a warm
start's own design) are examined best first, and the design that stands replaces the incumbent only if it is
better (:mod:`.incumbent`): a warm start from a certified design never ends worse than it. A design that
passes the sampled check is first re-solved with the NLP's margins shrunk (:mod:`.margins`), then, with
``polish_time``, polished by trust-region steps that each pass the dense screen (:mod:`.polish`); the levels kept
are proved from the largest margin down, and a smaller margin's design replaces the one before if it stands, is
better, and is proved unless the one before was not. When the global stage finds no start, the exchange loop
runs from fallback starts (:func:`.start.fallback_points`) before the solve reports "not converged". With ``reduced``, the structures one real zero and pole
smaller are solved first and their design is one more start (:mod:`.reduced`). Last, a lower
bound on the objective over every certified design of the design's structure (:mod:`.lowerbound`) within
its own budget gives the gap.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from .. import parallel
from ..errors import ProblemError
from ..lti.design import Design
from ..problem.model import Problem
from ..qft import family as fam
from ..verify import verdict
from ..verify.sampled import Report, certify
from . import degenerate, exchange, margins, polish
from . import incumbent as inc
from .frequencies import spec_edges
from .lowerbound import LowerBound, lower_bound
from .reduced import reduced_start
from .screen import Screen
from .start import design_point, fallback_points, initial_points, reference_point
from .structure import Layout


@dataclass
class Solution:
    """What :func:`solve` returns. ``status`` is "proved", "verified" (:mod:`qftopt.verify.verdict`) or "not
    converged"; never "infeasible", which would need a proof that no controller of the structure exists."""

    status: str
    design: Design | None  # None unless proved or verified
    report: Report | None  # the certificate of the returned design, or of the best failed candidate
    starts: list[exchange.StartResult]
    timings: dict[str, float]
    binding: list[dict] = field(default_factory=list)
    degenerate: list[str] = field(default_factory=list)
    best: exchange.StartResult | None = None  # the start that gave the design
    changes: list[dict] = field(default_factory=list)  # against the [reference], when its structure matches
    family: fam.PlantFamily | None = None  # the check family the design was certified on
    resolved: dict = field(default_factory=dict)  # corners removed from the box edge, and the objective before
    responses: object = None  # qftopt.qft.dense.Responses of ``family`` on the check grid (kept for the metrics)
    reason: str = ""  # why not converged, e.g. "locally infeasible from 4 starts"
    refuted: int = 0  # designs that passed the sampled check and that the interval proof refuted
    lower_bound: LowerBound | None = None  # on the objective of the design's structure (None: not computed)
    margins: list[dict] = field(default_factory=list)  # the margin continuation's levels (:mod:`.margins`)

    @property
    def margin(self) -> exchange.Margin | None:
        """The NLP's margin of the design returned (None without a design, or for a design given: ``initial``)."""
        return None if self.design is None else self.best.margin

    @property
    def ok(self) -> bool:
        """A design is returned: proved, or verified (nothing violated, not everything proved)."""
        return self.status in (verdict.PROVED, verdict.VERIFIED)

    def describe(self) -> str:
        """The status with its reason, e.g. ``not converged (locally infeasible from 4 starts)``."""
        return f"{self.status} ({self.reason})" if self.reason else self.status

    def gap_line(self) -> str | None:
        """``objective X dB, lower bound Y dB (gap Z dB)``, or None without a design or a bound."""
        if self.design is None or self.lower_bound is None:
            return None
        return self.lower_bound.gap_line(self.best.objective)


RESOLVE_TOLERANCE = 0.01  # natural-log units of the objective (0.09 dB of a gain)
MAX_REFUTATIONS = 8  # proofs that refute a design of one start, each answered by a round of the exchange loop
MIN_PROVE = 0.5  # s: no proof with less budget left
# a smaller margin's design is proved within this share of the time the proof of the design it would replace took:
# at a vanishing margin the proof either closes about as fast or not at all (the pump's 0.002 dB design leaves 25 %
# of tracking open after 415 s, where its 0.02 dB design is proved in 63 s idle), and the design proved stays
FINER_PROOF_SHARE = 0.5
# a smaller margin's (or the polish's) design is proved only if it improves on the proved design by more than this
# (natural-log units of the objective: 0.01 dB of a gain); the polish's steps often gain a thousandth of a dB
FINER_MIN_GAIN = 0.01 / (20 / np.log(10))
POLISH_TRIES = 3  # polishes of one design: the later ones with the points where the certificate refuted the earlier
FINER_PROOF_MIN = 5.0  # s: but at least this (a small problem's proofs take a second or less)


def _run_start(s: dict, i: int) -> exchange.StartResult:
    """Start ``i`` of the state ``s`` (problem, layout, screen, x0, x_ref, progress), in-process or in a worker."""
    size = s["screen"].family.size
    try:
        return exchange.run(s["problem"], s["layout"], s["screen"], s["x0"][i], start=i, x_ref=s["x_ref"],
                            progress=s["progress"])
    finally:
        s["screen"].truncate(size)  # the box plants a start added are its own


def solve(problem: Problem, starts: int = 4, seed: int = 0, jobs: int = 2, progress=None,
          initial: Design | None = None, prove_time: float | None = verdict.PROVE_TIME,
          bound_time: float | None = None, reduced: bool = False, polish_time: float | None = None,
          fallback: bool = True) -> Solution:
    """Synthesise a controller and prefilter for ``problem``, verify it and prove it.

    Parameters
    ----------
    starts : number of initial designs (the reference first, when its structure matches).
    seed : seed of the random starts; the result is deterministic for a given seed (and a proof budget that
        does not run out).
    jobs : worker processes for the starts (the machine has 2 cores).
    progress : callable(str) for progress lines.
    initial : a design to start from first (a warm start, e.g. a neighbouring problem's design); ignored
        when its structure differs from the problem's.
    prove_time : seconds for the interval proof of the design that passes the sampled check (None or 0: no
        proof, the result is at best "verified"). A violation the proof finds joins the exchange loop's working
        set, and the loop goes on; the budget is shared by every proof of the solve.
    bound_time : seconds for the lower bound on the objective of the returned design's structure
        (:func:`.lowerbound.lower_bound`, with the design as its incumbent); past it the best node bound is
        kept, labelled "unfinished". None or 0 (the default here, so that the studies' many solves take no
        bound): no bound. :func:`qftopt.api.solve` and ``qftopt solve`` ask for ``verdict.BOUND_TIME``.
    reduced : without ``initial``, first solve the structures with one real zero and pole fewer on a block
        (:mod:`.reduced`, no proof, no bound) and start from the best of their designs too, so that a richer
        structure never ends worse than those. False here (the studies' many solves), True in
        :func:`qftopt.api.solve` and ``qftopt solve``.
    polish_time : seconds for the feasible polish (:mod:`.polish`) of each design that passes the sampled check,
        after the margin continuation (a step that has begun ends, and the certificate follows). None or 0 (the
        default here, for the studies' many solves): no polish. :func:`qftopt.api.solve` and ``qftopt solve`` ask
        for ``polish.SECONDS``.
    fallback : when the global stage finds no start, run the exchange loop from fallback starts
        (:func:`.start.fallback_points`) before reporting "not converged". The reduced structures' solves, which
        only supply a start, go without.
    """
    t0 = time.perf_counter()
    layout = Layout.of(problem.controller, problem.prefilter)
    ref_point = reference_point(problem, layout)
    x_ref = ref_point if problem.objective.minimize == "nearest_reference" else None
    if problem.objective.minimize == "nearest_reference" and x_ref is None:
        raise ProblemError("reference", "nearest_reference needs a [reference] with the structure of "
                                        "[controller] and [prefilter]")
    x_init = None if initial is None else design_point(layout, initial)
    extra, t_reduced, init_margin = 0, 0.0, None  # the margin of a design given: none
    if reduced and x_init is None:
        t1 = time.perf_counter()
        got = reduced_start(problem, layout, solve, starts, seed, jobs, progress)
        if got is not None:
            (x_init, init_margin), extra = got, 1
        t_reduced = time.perf_counter() - t1
    # after the reduced structures' solves, which build a screen of the same family: not two at once in memory
    family = fam.build(problem, problem.grid.check_parameter_points)
    screen = Screen(problem, family, screen_frequencies(problem))
    x0, stage = initial_points(problem, layout, screen, max(1, starts) + extra, seed, x_ref=ref_point,
                               progress=progress, initial=x_init, jobs=jobs)
    fallback = fallback and not x0  # the global stage's test is conservative (the design frequencies, a nominal loop and
    # the QFT bounds' discretisation): the exchange loop still tries the controllers nearest to meeting the specs
    if fallback:
        x0 = fallback_points(problem, layout, screen, max(1, starts), seed)
        if progress:
            progress(f"the global stage found no start: the exchange loop tries {len(x0)} fallback starts "
                     f"(the controllers of a small scan nearest to meeting the specs)")
    t_setup = time.perf_counter() - t0
    if not x0:
        why = f"none of {stage.shapes} shapes of the controller structure has a stable nominal loop that clears the QFT bounds"
        binding = [{"spec": label, "plant": "nominal", "parameters": {}, "frequency": float("nan"),
                    "excess": float("nan"), "reason": why} for label in stage.binding or ["global stage"]]
        return Solution(verdict.NOT_CONVERGED, None, None, [], {"setup": t_setup, "total": t_setup}, binding=binding)
    if progress:
        progress(f"{family.size} plants x {len(problem.grid.check)} check frequencies, "
                 f"{layout.size} variables, {len(x0)} starts ({t_setup:.2f} s setup)")
    state = {"problem": problem, "layout": layout, "screen": screen, "x0": x0, "x_ref": x_ref, "progress": progress}
    if jobs > 1 and len(x0) > 1 and not (parallel.forked() or parallel.picklable(progress)):
        state["progress"] = None  # a spawned worker cannot take this callback; the parent still reports
    results = parallel.pmap(_run_start, state, len(x0), jobs)
    t_search = time.perf_counter() - t0 - t_setup
    timings = {"setup": t_setup, "search": t_search, "certify": 0.0, "prove": 0.0}
    if reduced and initial is None:
        timings["reduced"] = t_reduced  # part of the setup
    # with hf_gain, a corner at the box's top edge lowers k_hf without a better loop: such candidates
    # (resolved below) come after the others (:func:`.incumbent.rank`); a warm start's own design is one more
    candidates = [r for r in results if r.status == "screened"]
    if x_init is not None:
        candidates.append(inc.initial_candidate(problem, layout, x_init, results[0], x_ref, init_margin))
    candidates.sort(key=lambda r: (*inc.rank(problem, layout, r.x, r.objective), r.start))
    report, binding, refuted = None, [], 0
    store = screen.check_grid(np.asarray(problem.grid.check, dtype=float), family.size)  # no plant evaluated twice
    budget = {"left": float(prove_time or 0.0), "total": float(prove_time or 0.0), "jobs": jobs}
    best, best_rank, best_problem = None, None, problem  # the incumbent: the best design that stands so far
    for r in candidates:
        if not inc.better(inc.rank(problem, layout, r.x, r.objective), best_rank):
            continue  # cannot beat the incumbent (a refutation raised its objective above the next candidates')
        design = _design(problem, layout, r)
        t1 = time.perf_counter()
        report = certify(problem, design, family=family, store=store)
        timings["certify"] += time.perf_counter() - t1
        if not report.ok:
            binding = _report_binding(report)
            if progress:
                progress(f"{_name(r)}: the screen passed but the sampled certificate failed; trying the next")
            continue
        spread_note(problem, design, store, report)
        sol = Solution(verdict.VERIFIED, design, report, results, timings,
                       degenerate=layout.at_box_edge(r.x[: layout.size]), best=r,
                       changes=[] if ref_point is None else layout.changes(r.x[: layout.size], ref_point),
                       family=family, responses=store)
        work = (problem, layout)
        if problem.objective.minimize != "nearest_reference":
            t1 = time.perf_counter()
            work = _resolve_degenerate(problem, layout, screen, sol, progress)
            timings["degenerate"] = timings.get("degenerate", 0.0) + time.perf_counter() - t1
        # the largest margin's design first: the easiest to prove (at a tracking margin of 1e-8 dB the proof may not
        # close); a smaller margin's design replaces it if it stands and is better, and is proved too, or neither is
        def level_rank(lv: Solution, work=work) -> tuple[bool, float]:  # the levels of one candidate share a layout
            return inc.rank(*work, lv.best.x, lv.best.objective)

        chosen, chosen_seconds = None, 0.0
        for lv in _levels(*work, screen, sol, x_ref, progress, ref_point, polish_time):
            if chosen is not None and not inc.better(level_rank(lv), level_rank(chosen)):
                continue
            proved_before = timings["prove"]
            cap = (max(FINER_PROOF_SHARE * chosen_seconds, FINER_PROOF_MIN)
                   if chosen is not None and chosen.status == verdict.PROVED else None)
            if cap is not None and level_rank(lv)[0] == level_rank(chosen)[0] \
                    and level_rank(chosen)[1] - level_rank(lv)[1] < FINER_MIN_GAIN:
                continue  # not worth its proof (at least FINER_PROOF_MIN): the proved design stays
            stands = _prove(*work, screen, lv, budget, x_ref, progress, cap=cap)
            if chosen is None:
                chosen_seconds = timings["prove"] - proved_before  # the proofs alone, not a refutation's rounds
            refuted += lv.refuted
            if not stands:
                binding, report = lv.binding, lv.report
            elif chosen is None or (inc.better(level_rank(lv), level_rank(chosen))  # still better once re-solved
                                    and (lv.status == verdict.PROVED or chosen.status != verdict.PROVED)):
                chosen = lv
            if stands and lv.refuted:
                break  # the next levels were solved without the counterexample, which would refute them too
            if stands and cap is not None and lv.status != verdict.PROVED:
                break  # a smaller margin's proof did not close within its cap: a still smaller one's is unlikely to
        if chosen is None:
            continue
        got = inc.stood_rank(problem, layout, chosen.best, chosen.resolved)
        if inc.better(got, best_rank):
            if progress and best is not None:
                progress(f"{_name(r)}: a better design stands; it replaces the incumbent")
            best, best_rank, best_problem = chosen, got, work[0]
    if best is not None:
        best.refuted = refuted
        _bound(best_problem, best, bound_time, progress)
        timings["total"] = time.perf_counter() - t0
        return best
    timings["total"] = time.perf_counter() - t0
    failed = min(results, key=lambda r: (r.binding[0]["excess"] if r.binding else np.inf))
    infeasible = sum(r.status == "locally infeasible" for r in results)
    reason = f"locally infeasible from {infeasible} starts" if infeasible == len(results) else ""
    if fallback:
        reason = (f"no shape of the global stage has a stable nominal loop that clears the QFT bounds, and the "
                  f"exchange loop did not converge from {len(results)} fallback starts"
                  + (f" ({reason})" if reason else ""))
    if refuted:
        reason = f"the interval proof refuted {refuted} designs that passed the sampled check"
    return Solution(verdict.NOT_CONVERGED, None, report, results, timings, binding=binding or failed.binding,
                    reason=reason, refuted=refuted)


def _levels(problem: Problem, layout: Layout, screen: Screen, sol: Solution, x_ref, progress,
            ref: np.ndarray | None, polish_time: float | None = None) -> list[Solution]:
    """``sol`` (verified), then the design of each level of the margin continuation that was kept
    (:func:`.margins.continuation`), best last; every one records the levels tried (``margins``). ``ref``: the
    [reference]'s point, for the changes."""
    def check(r: exchange.StartResult):
        design = _design(problem, layout, r)
        report = certify(problem, design, family=sol.family, store=sol.responses)
        spread_note(problem, design, sol.responses, report)
        return design, report

    t1 = time.perf_counter()
    levels = margins.continuation(problem, layout, screen, sol.best, check, x_ref, progress)
    sol.timings["margins"] = sol.timings.get("margins", 0.0) + time.perf_counter() - t1
    first = {"db": None, "tracking_share": None} if sol.best.margin is None else sol.best.margin.to_dict()
    sol.margins = [{**first, "status": "kept", "objective": float(sol.best.objective), "seconds": 0.0}] + [
        lv.to_dict() for lv in levels]
    out = [sol]

    def level(r: exchange.StartResult, design: Design, report: Report) -> Solution:
        return dataclasses.replace(sol, design=design, report=report, best=r,
                                   degenerate=layout.at_box_edge(r.x[: layout.size]),
                                   changes=layout.changes(r.x[: layout.size], ref) if sol.changes
                                   and not sol.resolved else sol.changes)

    for lv in levels:
        if lv.status == "kept":
            out.append(level(lv.result, lv.design, lv.report))
    if polish_time and polish.applies(problem):
        _polish(problem, layout, screen, sol, out, check, level, x_ref, progress, polish_time)
    return out  # every level shares ``sol.margins`` (dataclasses.replace copies the reference)


def _polish(problem: Problem, layout: Layout, screen: Screen, sol: Solution, out: list[Solution], check, level,
            x_ref, progress, seconds: float) -> None:
    """The feasible polish (:mod:`.polish`) of the last of ``out`` (the margin continuation's best level) within
    ``seconds``: a design it returns that passes the sampled certificate (``check``) is appended to ``out`` (made by
    ``level``); one the certificate fails is polished again from the same start, with the certificate's worst
    points in the working set, while the time lasts. Each polish is recorded in ``sol.margins``."""
    t0 = time.perf_counter()
    start, points = out[-1].best, []
    for _ in range(POLISH_TRIES):
        t1 = time.perf_counter()
        got = polish.polish(problem, layout, screen, start, x_ref, progress, seconds=seconds - (t1 - t0),
                            points=points)
        entry = {**polish.MARGIN.to_dict(), "status": "no step accepted", "objective": got.after, "seconds": 0.0,
                 "polish": got.to_dict()}
        new = []
        if got.result is not None:
            design, report = check(got.result)
            entry["status"] = "kept" if report.ok else "certificate failed"
            if report.ok:
                out.append(level(got.result, design, report))
            else:
                new = polish.report_points(problem, report)
                if progress:
                    progress("polish: the sampled certificate fails: "
                             + "; ".join(_where(b) for b in _report_binding(report)))
        entry["seconds"] = time.perf_counter() - t1
        sol.margins.append(entry)
        if progress:
            progress(f"polish: {entry['status']}, objective {got.before:.6g} -> {got.after:.6g}, {got.accepted} of "
                     f"{got.steps} steps accepted ({entry['seconds']:.1f} s; {got.reason})")
        if not new or time.perf_counter() - t0 >= seconds:
            break
        points = points + new
    sol.timings["polish"] = sol.timings.get("polish", 0.0) + time.perf_counter() - t0


def _prove(problem: Problem, layout: Layout, screen: Screen, sol: Solution, budget: dict, x_ref, progress,
           cap: float | None = None) -> bool:
    """Prove ``sol``'s design (verified by the sampled check) within ``budget["left"]`` seconds, and within
    ``cap`` seconds of it when given. A violation the proof finds joins the start's working set and its exchange
    loop goes on (:func:`.exchange.resume`), up to MAX_REFUTATIONS times; True if the design that results stands
    (proved, or verified with the proof's unresolved fractions), False if a refutation could not be answered
    (``sol.binding`` says why)."""
    timings = sol.timings
    capped = cap is not None and cap < budget["left"]  # the cap, not the solve's budget, limits this design
    mine = min(budget["left"], cap) if capped else budget["left"]
    first = mine
    for tries in range(MAX_REFUTATIONS):
        if mine < MIN_PROVE:
            if budget["total"] > 0:
                sol.report.notes.append(_not_proved(budget["total"], cap if capped else None, first - mine,
                                                    max(mine, 0.0), tries))
            sol.status = sol.report.status
            return True
        if progress:
            progress(f"proving the design over the whole box and band (budget {mine:.0f} s"
                     + ("" if cap is None else f": a smaller margin's design, {FINER_PROOF_SHARE:g} x the last proof's time, "
                                          f"at least {FINER_PROOF_MIN:g} s")
                     + ")")
        t1 = time.perf_counter()
        found = verdict.prove(problem, sol.design, sol.report, mine, progress=progress is not None,
                              jobs=budget["jobs"], pmap=parallel.pmap)
        spent = time.perf_counter() - t1
        timings["prove"] += spent
        budget["left"] -= spent
        mine -= spent
        if not found:
            sol.status = sol.report.status
            return True
        sol.refuted += 1
        sol.binding = _report_binding(sol.report)
        if progress:
            for b in sol.binding:
                progress(f"the interval proof refutes the design: {_where(b)}; the point joins the working set")
        t1 = time.perf_counter()
        r = exchange.resume(problem, layout, screen, sol.best, found, x_ref, progress)
        timings["search"] += time.perf_counter() - t1
        if r.status != "screened":
            sol.binding = r.binding or sol.binding
            return False
        design = _design(problem, layout, r)
        t1 = time.perf_counter()
        report = certify(problem, design, family=sol.family, store=sol.responses)
        timings["certify"] += time.perf_counter() - t1
        if not report.ok:
            sol.binding, sol.report = _report_binding(report), report
            return False
        spread_note(problem, design, sol.responses, report)
        sol.design, sol.report, sol.best = design, report, r
        sol.degenerate = layout.at_box_edge(r.x[: layout.size])
        if sol.changes and x_ref is not None:
            sol.changes = layout.changes(r.x[: layout.size], x_ref)
    return False


def _not_proved(total: float, cap: float | None, spent: float, left: float, refuted: int) -> str:
    """Why the interval proof did not run on a design, in plain words: the limit it ran into (the solve's proof
    budget ``total``, or a smaller margin's ``cap``) and where that time went (``spent`` s on ``refuted`` proofs
    that refuted earlier versions of the design; ``left`` s remained)."""
    if cap is not None:
        limit = (f"a smaller margin's design gets at most {cap:.2g} s of proof ({FINER_PROOF_SHARE:g} x the time "
                 f"the proof of the design it would replace took, at least {FINER_PROOF_MIN:g} s), since the design "
                 f"proved before it stays if this one is not proved")
    else:
        limit = f"the solve's proof budget (prove_time) is {total:g} s and the proofs before used it"
    need = f"less than the {MIN_PROVE:g} s a proof needs"
    went = (f"{spent:.2g} s went to {refuted} proof{'s' if refuted != 1 else ''} that refuted earlier versions of "
            f"this design (each answered by the exchange loop), and {left:.2g} s were left, {need}" if refuted
            else f"{left:.2g} s were left, {need}")
    return f"the interval proof did not run on this design: {limit}; {went}"


def _bound(problem: Problem, sol: Solution, seconds: float | None, progress) -> None:
    """``sol.lower_bound`` within ``seconds``: the bound of ``problem``'s structure (the design's, after a
    degenerate corner is removed), with the design's objective as the incumbent."""
    if not seconds:
        return
    t1 = time.perf_counter()
    sol.lower_bound = lower_bound(problem, seconds=seconds, incumbent=sol.best.objective, progress=progress,
                                  family=sol.family)
    sol.timings["bound"] = time.perf_counter() - t1
    if progress:
        progress(sol.gap_line())


def _report_binding(report: Report) -> list[dict]:
    """The failed specs of a certificate as binding entries (spec, plant, parameters, frequency, excess)."""
    out = [{"spec": r.name, "plant": r.at["plant"], "parameters": r.at["parameters"],
            "frequency": r.at["frequency"], "excess": r.worst - r.bound if r.kind == "tracking" else
            r.worst / r.bound - 1} for r in report.binding()]
    if not report.stable:
        out.append({"spec": "closed-loop stability", "plant": "", "parameters": {}, "frequency": float("nan"),
                    "excess": float(report.max_closed_loop_real_part), "reason": "; ".join(report.notes)
                    or f"{report.unstable_plants} plants with a closed-loop pole right of -min_decay"})
    return out


def _where(b: dict) -> str:
    if "reason" in b:
        return f"{b['spec']}: {b['reason']}"
    params = ", ".join(f"{k}={v:.4g}" for k, v in b["parameters"].items())
    return f"{b['spec']} at {b['plant']} ({params}), {b['frequency']:.5g} rad/s, excess {b['excess']:.3g}"


def _resolve_degenerate(problem: Problem, layout: Layout, screen: Screen, sol: Solution,
                        progress) -> tuple[Problem, Layout]:
    """Replace a verified design that has corners at the box's top edge by the verified design of the
    structure without them (:mod:`.degenerate`), unless that is more than RESOLVE_TOLERANCE worse
    (gain_at, noise_effort: comparable objectives) or not verified; k_hf is then at the effective
    relative degree. For hf_gain the reduced design is always taken when it verifies: an edge zero
    lowers k_hf by the edge frequency, which is not a better design. Returns the problem and layout of the
    design kept."""
    got = degenerate.resolve(problem, layout, screen, sol.family, sol.best, progress, store=sol.responses)
    if got is None:
        return problem, layout
    comparable = problem.objective.minimize != "hf_gain"
    if comparable and got.result.objective > sol.best.objective + RESOLVE_TOLERANCE:
        return problem, layout
    sol.resolved = {"removed": got.removed, "objective_before": float(sol.best.objective),
                    "relative_degree_before": int(sol.design.controller.relative_degree),
                    "structure": {"controller": dataclasses.asdict(got.problem.controller),
                                  "prefilter": dataclasses.asdict(got.problem.prefilter)}}
    sol.design, sol.report, sol.best = got.design, got.report, got.result
    spread_note(problem, got.design, sol.responses, got.report)
    sol.degenerate = got.layout.at_box_edge(got.result.x[: got.layout.size])
    return got.problem, got.layout


def spread_note(problem: Problem, design: Design, store, report: Report) -> None:
    """For a tracking spec in spread mode, the dense spread of the design's controller as a note (information:
    the certificate's tracking is |T| between T_L and T_U for every plant, whatever the mode)."""
    from .spreadmode import summary

    line = summary(problem, store, design.controller.freqresp(store.w))
    if line is not None:
        report.notes.append(line)


def screen_frequencies(problem: Problem) -> np.ndarray:
    """The check grid plus every spec's frequency limits (a spec often peaks at its edge)."""
    w = np.asarray(problem.grid.check)
    return np.union1d(w, spec_edges(problem, w[0], w[-1]))


def _name(r: exchange.StartResult) -> str:
    return "the initial design" if r.start < 0 else f"start {r.start}"


def _design(problem: Problem, layout: Layout, r: exchange.StartResult) -> Design:
    x = r.x[: layout.size]
    g, f = layout.controller.to_tf(x), layout.prefilter.to_tf(x)
    return Design(g, f, name=f"{problem.name} (qftopt, {_name(r)})")
