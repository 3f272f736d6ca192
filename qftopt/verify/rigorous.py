"""``check --rigorous``: proofs over the whole parameter box and frequency band, by branch and bound.

For every spec and every plant model, the domain (the model's free parameters) x (the spec's band) is
covered by boxes (:mod:`qftopt.verify.bnb`). A box is *proved* when an interval enclosure
(:mod:`qftopt.verify.enclosures`: the same expression trees and the same :func:`qftopt.qft.specs.closed_loop`
formulas as the certificate) of the spec's excess is at most the certificate's tolerance (``verify.TOLERANCE``:
1e-9 relative, or dB for tracking) on the whole box. A box is a *violation* when the ordinary NumPy backend at
its centre exceeds the tolerance: the spec is then ``violated`` at that point. Otherwise the box is reduced to
a face where the excess is monotone, or split. The time limit (or a budget of boxes) ends the search with
``unresolved`` and the fraction of the (unit parameter box) x (log frequency over the check band) volume left,
and the frequencies of the boxes left.

Bands: magnitudes are enclosed as |h|^2 = t^2k |n|^2 / |d|^2 (:class:`qftopt.verify.laurent.Lau`). Up to
Omega (the spec's max_frequency, or the check grid's top for an unbounded band) the coordinate is t = w
with the integrators split off as powers of t, so a box [0, w1] is bounded where |L| is infinite. Above
Omega it is t = 1/w on [0, 1/Omega]: the relative degree is a power of t, and t = 0 is w = infinity.
That is the tail argument: the whole band, w -> 0 and w -> infinity included, is covered by finitely
many boxes, or the boxes left are named.

Closed-loop stability over the box (with the certificate's margin: every pole at Re s <= -min_decay):
zero exclusion. The characteristic polynomial chi(s) = d_G d_P d_H + n_G n_P n_H (built by the same
arithmetic as :class:`qftopt.problem.poly.Rational`) has no root on the line Re s = -min_decay for
0 <= w <= Omega (its value set's enclosure excludes 0), |L| < 1 above Omega (so chi = d_L (1 + L) has no
root there, and its degree is that of d_L, whose leading coefficient is enclosed away from 0 at t = 0),
and one member of each model (its nominal plant) has every computed pole left of the line; the roots
depend continuously on the parameters of a connected box, so no member has a root right of it. The
one member's poles are computed in floating point (the certificate's), and the report says so.

Scheduling: every (spec, model, side, frequency form) is one branch and bound. In a pass each gets an equal
share of the half of the time left (PASS_SHARE, times ``jobs``, the worker processes that run them side by side through the
``pmap`` passed in, e.g. :func:`qftopt.parallel.pmap`); the time that proved ones leave goes, in further passes, to
the unresolved ones, which resume their boxes. From the second pass on, a search that at its last pass's rate would
not close in the time left stops early, unresolved with that reason, and so do all when together they would not
(:func:`hopeless`). Workers get the problem, the design
and the boxes as data and rebuild their enclosures, so they run under spawn as under fork. A budget of boxes
(``max_boxes``) instead of seconds gives the same result on any machine.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from ..problem.model import Problem
from ..qft import family as fam
from . import bnb
from . import enclosures as en
from . import interval as iv
from .interval import INF

TOLERANCE = bnb.TOLERANCE
TIME_LIMIT = 60.0  # s, default of --time-limit
MIN_PASS = 0.5  # s: no further pass with less time left
PASS_SHARE = 0.5  # a pass has this share of the time left: the rates it measures tell which searches cannot close
VANISHING = 1e-6  # an excess above -VANISHING at w -> 0 is a margin that vanishes there (tracking with integral action)
DESCRIBE = 4096  # boxes left whose centres the report of an unresolved spec evaluates


def projection(before: float, after: float, seconds: float) -> float:
    """Seconds that a search whose open volume went from ``before`` to ``after`` in its last pass of ``seconds`` needs
    for the rest, at that pass's rate: 0 if it closed or the pass was shorter than MIN_PASS (too short to judge), inf
    if it resolved nothing. Optimistic: the volume left is the hardest, and is resolved ever more slowly."""
    if not after > 0 or seconds < MIN_PASS:
        return 0.0
    done = before - after
    return after / done * seconds if done > 0 else INF


def hopeless(needs: dict, left: float, jobs: int) -> dict:
    """The searches that will not close in the ``left`` seconds of the time limit, with why: {search: reason}.

    ``needs``: {search: its :func:`projection`}. A search that needs more than the time left (on one process of its
    own) stops; if the others together need more than the time left on ``jobs`` processes, the proof cannot close
    and they all stop. Nothing stops without a time limit, or when no further pass would run (the limit ends it).
    """
    if not MIN_PASS < left < INF:
        return {}
    out = {}
    for i, need in needs.items():
        if need > left:
            out[i] = ("stopped early: its last pass resolved none of the volume left" if need == INF else
                      f"stopped early: at its last pass's rate it needs at least {need:.3g} s, more than the "
                      f"{left:.3g} s left")
    rest = [i for i in needs if i not in out]
    total = sum(needs[i] for i in rest)
    if rest and total > left * min(jobs, len(rest)):
        why = (f"stopped early: at their last pass's rates the {len(rest)} searches left need at least {total:.3g} s "
               f"of processor time, more than the {left:.3g} s left on {min(jobs, len(rest))} processes")
        out.update({i: why for i in rest})
    return out


@dataclass
class Outcome:
    """The ending of one spec (or of closed-loop stability) over every model.

    kind: the spec kind, or "closed_loop" for closed-loop stability.
    status: "proved", "violated" (``point``: plant, parameters, frequency, excess by the NumPy backend;
    for "closed_loop" the frequency is the imaginary part of a pole and the excess its real part + min_decay)
    or "unresolved" (``left``: the fraction of the box x band volume not proved; ``where``: per model,
    the frequency range of the boxes left; ``reason``).
    boxes: boxes evaluated; faces: boxes reduced to a face by the monotonicity test; seconds: summed over the
    branch and bounds (with several jobs, more than the wall time); cpu: their processor time (the same work on a
    loaded machine: seconds grow, cpu much less).
    """

    name: str
    kind: str
    status: str
    band: tuple[float, float]
    boxes: int = 0
    seconds: float = 0.0
    left: float = 0.0
    point: dict | None = None
    where: list[str] = field(default_factory=list)
    reason: str = ""
    faces: int = 0
    cpu: float = 0.0


@dataclass
class RigorousReport:
    ok: bool  # every spec and stability proved
    specs: list[Outcome]
    stability: Outcome
    seconds: float
    time_limit: float
    tolerance: float = TOLERANCE
    max_boxes: int | None = None  # the box budget of each branch and bound, if one was given

    def to_dict(self) -> dict:
        return asdict(self)


def _serial(fn: Callable, data, n: int, jobs: int, chunksize: int = 1) -> list:
    return [fn(data, i) for i in range(n)]


def prove(problem: Problem, design, time_limit: float = TIME_LIMIT, progress: bool = False, *,
          max_boxes: int | None = None, jobs: int = 1, pmap: Callable | None = None,
          methods: en.Methods = en.ALL) -> RigorousReport:
    """Prove (or refute, or name what is left of) every spec and the closed-loop stability over the box.

    Parameters
    ----------
    time_limit : seconds of wall time, shared by the branch and bounds (see the module's scheduling).
    progress : lines on stderr.
    max_boxes : at most this many box evaluations per branch and bound (over all passes): a budget that does not
        depend on the machine's speed, for results that are the same everywhere (with a time limit that is not hit).
    jobs : worker processes, through ``pmap``.
    pmap : ``pmap(fn, data, n, jobs, chunksize=1) -> [fn(data, i) for i in range(n)]`` on worker processes, each
        taking one item at a time, e.g. :func:`qftopt.parallel.pmap`; serial if None.
    methods : the techniques used (all by default).
    """
    t0 = time.perf_counter()
    if problem.sampling is not None:
        return _sampled_unresolved(problem)
    keys = en.keys(problem)
    outcomes = [Outcome(s.label, s.kind, "unresolved", (float(s.min_frequency), float(s.max_frequency)))
                for s in problem.specs]
    outcomes.append(Outcome("closed-loop stability", "closed_loop", "unresolved", (0.0, np.inf)))
    tasks = [en.build(problem, design, k, methods) for k in keys]
    total = np.zeros(len(outcomes))
    for k, t in zip(keys, tasks):
        total[k.job] += t.vol.sum()
    boxes = {i: (t.lo, t.hi, t.vol) for i, t in enumerate(tasks)}  # the open boxes of each unfinished search
    used = np.zeros(len(keys), dtype=np.int64)
    unsupported = np.zeros(len(outcomes))
    stopped = {}  # the open boxes of the searches stopped early (:func:`hopeless`)
    needs = {}  # each search's projection of the time it needs (:func:`projection`)
    pass_no = 0
    while boxes:
        left_time = time_limit - (time.perf_counter() - t0)
        if pass_no and left_time < MIN_PASS:
            break
        pass_no += 1
        # the most open boxes first, the tails (one box each, quick) last: each worker takes the next search when it is
        # free, so the pass ends about when its work divided by the jobs is done
        order = sorted(boxes, key=lambda i: (keys[i].form == "high", -boxes[i][2].size, i))
        budget = max(left_time, 0.0) * min(jobs, len(order)) / len(order) * PASS_SHARE
        cap = [np.inf if max_boxes is None else max_boxes - used[i] for i in order]
        data = (problem, design, methods, progress, [(keys[i], *boxes[i], budget, cap[j]) for j, i in enumerate(order)])
        results = (pmap or _serial)(_search, data, len(order), jobs, chunksize=1)
        for i, res in zip(order, results):
            out = outcomes[keys[i].job]
            if isinstance(res, str):
                out.reason = f"{problem.plants[keys[i].model].name}: {res} has no interval enclosure"
                unsupported[keys[i].job] += tasks[i].vol.sum()
                del boxes[i]
                continue
            used[i] += res.boxes
            out.boxes, out.faces, out.seconds = out.boxes + res.boxes, out.faces + res.reduced, out.seconds + res.seconds
            out.cpu += res.cpu
            if res.point is not None and out.status != "violated":
                out.status, out.point = "violated", _point(problem, tasks[i], res)
                out.reason = "the NumPy backend exceeds the bound at this point"
            needs[i] = projection(boxes[i][2].sum() / total[keys[i].job], res.vol.sum() / total[keys[i].job],
                                  res.seconds)
            boxes[i] = (res.lo, res.hi, res.vol)
            if res.vol.size == 0 or out.status == "violated":
                del boxes[i]
        for i in [i for i in boxes if outcomes[keys[i].job].status == "violated"]:
            del boxes[i]
        if pass_no > 1:  # the first pass's rates are those of its easy start
            for i, why in hopeless({i: needs[i] for i in boxes}, t0 + time_limit - time.perf_counter(), jobs).items():
                outcomes[keys[i].job].reason = f"{problem.plants[keys[i].model].name}: {why}"
                stopped[i] = boxes.pop(i)
        if progress:
            print("\r" + "; ".join(f"{o.name}: {o.boxes} boxes" for o in outcomes).ljust(100)[:160], end="",
                  file=sys.stderr, flush=True)
        if max_boxes is not None and all(used[i] >= max_boxes for i in boxes):
            break
    boxes.update(stopped)
    for j, out in enumerate(outcomes):
        if out.status == "violated":
            continue
        mine = [i for i in boxes if keys[i].job == j]
        volume = sum(boxes[i][2].sum() for i in mine) + unsupported[j]
        out.status = "unresolved" if mine or unsupported[j] else "proved"
        # the boxes' volumes are floating-point sums of halvings: a whole box left can sum to 1 + 1 ulp
        out.left = min(1.0, float(volume / (total[j] or 1.0))) if out.status == "unresolved" else 0.0
        out.where = [_describe(problem, tasks[i], *boxes[i][:2]) for i in mine]
        if mine and not out.reason.startswith(tuple(m.name + ":" for m in problem.plants)):
            out.reason = "time limit reached" if max_boxes is None or any(used[i] < max_boxes for i in mine) \
                else "box budget reached"
    stab = outcomes.pop()
    if stab.status == "proved":
        sigma = float(problem.grid.min_decay)
        member = _stable_member(problem, design, sigma)
        if member:
            stab.status, stab.reason = "unresolved", member
        else:
            stab.reason = (f"no root on Re s = -{sigma:.3g} over the box and band, |L| < 1 above "
                           f"{float(problem.grid.check[-1]):g} rad/s, and each model's nominal plant has every "
                           "computed pole left of it")
    if progress:
        print(file=sys.stderr)
    ok = all(o.status == "proved" for o in [*outcomes, stab])
    return RigorousReport(ok, outcomes, stab, time.perf_counter() - t0, float(time_limit), max_boxes=max_boxes)


def _search(data, i: int):
    """One branch and bound, in a worker or in the caller: a :class:`bnb.Result` with its seconds, or why not."""
    problem, design, methods, progress, items = data
    key, lo, hi, vol, budget, cap = items[i]
    task = en.build(problem, design, key, methods)
    task.lo, task.hi, task.vol = lo, hi, vol
    name = problem.specs[key.job].label if key.job < len(problem.specs) else "closed-loop stability"
    show = bnb.report_progress(name, problem.plants[key.model].name, key.form, budget) if progress else None
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        res = bnb.run(task, budget, cap, show)
    except (iv.Unsupported, fam.NotRational) as exc:
        return str(exc)
    res.seconds, res.cpu = time.perf_counter() - t0, time.process_time() - c0
    return res


SAMPLED = ("the interval backend has no enclosure of the sampled loop's exp(-jwT) (the hold, the delay and "
           "Tustin's warping) nor of its discrete closed-loop poles; the sampled certificate (qftopt check) covers it")


def _sampled_unresolved(problem: Problem) -> RigorousReport:
    """A sampled loop ([controller] sample_time): every spec and stability unresolved, with the reason."""
    band = (0.0, float(problem.sampling.nyquist))
    specs = [Outcome(s.label, s.kind, "unresolved", (s.min_frequency, min(s.max_frequency, band[1])), left=1.0,
                     reason=SAMPLED) for s in problem.specs]
    return RigorousReport(False, specs, Outcome("closed-loop stability", "closed_loop", "unresolved", band, left=1.0,
                                                reason=SAMPLED), 0.0, 0.0)


def _point(problem: Problem, task: bnb.Task, res: bnb.Result) -> dict:
    names = en.free(problem, task.model)
    return {"plant": problem.plants[task.model].name,
            "parameters": {p.name: float(res.point[j]) for j, p in enumerate(names)},
            "frequency": res.frequency, "excess": res.excess}


def _stable_member(problem: Problem, design, sigma: float) -> str:
    """'' if every model's nominal plant has every closed-loop pole at Re s < -sigma, else why not."""
    from . import boxsearch as bx

    for k, m in enumerate(problem.plants):
        try:
            poles = fam.closed_loop_poles(bx.points_family(problem, np.array([k]), {}), design.controller)[0]
        except fam.NotRational:
            return f"{m.name}: the poles of a delay plant cannot be computed"
        top = np.nanmax(poles.real) if np.any(np.isfinite(poles)) else np.nan
        if not top < -sigma:
            return f"{m.name}: the nominal plant has a closed-loop pole at real part {top:.4g} > -{sigma:.3g}"
    return ""


def _describe(problem: Problem, task: bnb.Task, lo: np.ndarray, hi: np.ndarray) -> str:
    """Where the boxes left lie, and (for a spec) the centre nearest the bound among the last DESCRIBE of them."""
    w = np.sort(np.concatenate([bnb.omega(task.form, lo[-1]), bnb.omega(task.form, hi[-1])]))
    text = f"{problem.plants[task.model].name}: {lo.shape[1]} boxes left at {w[0]:.4g}-{w[-1]:.4g} rad/s"
    if task.violated is None or task.test == "zero":  # stability's centres: their poles say nothing about the bound
        return text
    names = en.free(problem, task.model)
    c = 0.5 * (lo[:, -DESCRIBE:] + hi[:, -DESCRIBE:])
    with np.errstate(all="ignore"):
        e, wc = task.violated(c)
    j = int(np.argmax(e))
    params = ", ".join(f"{p.name}={c[i, j]:.4g}" for i, p in enumerate(names))
    text += f" (of the last {e.size} centres, nearest the bound: excess {e[j]:.3g} at {wc[j]:.4g} rad/s, {params})"
    if task.form == "low" and np.any(lo[-1] == 0):
        c0 = np.array([[p.nominal] for p in names] + [[1e-6 * float(problem.grid.check[0])]])
        with np.errstate(all="ignore"):
            e0 = float(task.violated(c0)[0][0])
        if e0 > -VANISHING:
            text += (f"; the margin vanishes as w -> 0 (excess {e0:.2g} at {c0[-1, 0]:.2g} rad/s, nominal plant), so "
                     "the boxes at w = 0 are proved only where the enclosure sees the sign of what is left")
    return text


def format_rigorous(report: RigorousReport, title: str = "") -> str:
    lines = [title] if title else []
    lines.append(f"{'spec':<24} {'result':<11} {'boxes':>9} {'s':>7}  detail")
    for o in [*report.specs, report.stability]:
        if o.status == "violated":
            p = o.point
            params = "".join(f", {k}={v:.4g}" for k, v in p["parameters"].items())
            detail = f"at {p['plant']}, {p['frequency']:.5g} rad/s{params}: excess {p['excess']:.3g}"
            if o.kind == "closed_loop":
                detail = (f"at {p['plant']}{params}: a closed-loop pole with imaginary part {p['frequency']:.4g} "
                          f"right of Re s = -min_decay by {p['excess']:.3g}")
        elif o.status == "unresolved":
            detail = f"{100 * o.left:.3g} % of box x band left ({o.reason}); " + "; ".join(o.where)
        else:
            lo, hi = o.band
            detail = o.reason or f"over the whole box, {lo:g} <= w <= {hi:g} rad/s"
        lines.append(f"{o.name:<24} {o.status:<11} {o.boxes:>9} {o.seconds:>7.1f}  {detail}")
    lines.append(f"proved means excess <= {report.tolerance:g} (the certificate's tolerance) at every point; "
                 f"{report.seconds:.1f} s of {report.time_limit:g} s")
    lines.append("PROVED" if report.ok else "NOT PROVED: " + ", ".join(
        o.name for o in [*report.specs, report.stability] if o.status != "proved"))
    return "\n".join(lines)
