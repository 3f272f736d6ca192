"""``check --rigorous``: proofs over the whole parameter box and frequency band, by branch and bound.

For every spec and every plant model, the domain (the model's free parameters) x (the spec's band) is
covered by boxes. A box is *proved* when the interval enclosure (:mod:`qftopt.verify.interval`, the same
expression trees and the same :func:`qftopt.qft.specs.closed_loop` formulas as the certificate) of the
spec's excess is at most the certificate's tolerance (``verify.TOLERANCE``: 1e-9 relative, or dB for
tracking) on the whole box. A box is a *violation* when the ordinary NumPy backend at its centre exceeds
the tolerance: the spec is then ``violated`` at that point. Otherwise the box is split, in the
coordinate of largest smear |df/dx_i (X)| r_i (the one that widens the mean-value enclosure most;
the widest relative coordinate when the enclosure is unbounded), at its midpoint (geometric for
log-spaced parameters and for frequency). The time limit ends the search with ``unresolved`` and the
fraction of the (unit parameter box) x (log frequency over the check band) volume left, and the
frequencies of the boxes left.

Bands: magnitudes are enclosed as |h|^2 = t^2k |n|^2 / |d|^2 (:class:`qftopt.verify.interval.Lau`). Up to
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
"""

from __future__ import annotations

import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from ..problem import expr as ex
from ..problem.model import Problem
from ..qft import family as fam
from ..qft import specs as sp
from . import boxsearch as bx
from . import interval as iv

TOLERANCE = 1e-9  # = verify.TOLERANCE (not imported: verify pulls in scipy.optimize)
TIME_LIMIT = 60.0  # s, default of --time-limit
BATCH = 1024  # boxes per vectorised enclosure
MIN_PASS = 0.5  # s: no further pass with less time left
VANISHING = 1e-6  # an excess above -VANISHING at w -> 0 is a margin that vanishes there (tracking with integral action)
DESCRIBE = 4096  # boxes left whose centres the report of an unresolved spec evaluates
SPLIT_AT_ZERO = 1.0 / 16  # a box [0, h] in t splits at h / 16: towards w = 0 (or infinity) geometrically
# decades of frequency that weigh as a whole parameter range when the widest coordinate is split (an unbounded
# enclosure): |1 + L| holds 0 over a wide frequency interval long before over a wide parameter one. On the pump's
# P1 sensitivity, 20 s left 43 % of the volume at 8 decades, 1.5 % at 0.25 and none at 0.05.
FREQUENCY_UNIT = 0.05


@dataclass
class Outcome:
    """The ending of one spec (or of closed-loop stability) over every model.

    kind: the spec kind, or "closed_loop" for closed-loop stability.
    status: "proved", "violated" (``point``: plant, parameters, frequency, excess by the NumPy backend;
    for "closed_loop" the frequency is the imaginary part of a pole and the excess its real part + min_decay)
    or "unresolved" (``left``: the fraction of the box x band volume not proved; ``where``: per model,
    the frequency range of the boxes left; ``reason``).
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


@dataclass
class RigorousReport:
    ok: bool  # every spec and stability proved
    specs: list[Outcome]
    stability: Outcome
    seconds: float
    time_limit: float
    tolerance: float = TOLERANCE

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class _Task:
    """One branch and bound: a model, a frequency form, the enclosure to bound, and the initial boxes."""

    model: int
    form: str
    free: list  # the model's parameters with min < max
    lo: np.ndarray  # (n_vars, n_boxes): free parameters, then t
    hi: np.ndarray
    enclose: Callable  # (lo, hi, grad) -> Dual
    test: str  # "bound" (|h|^2 <= threshold) or "zero" (0 not in the enclosure)
    threshold: float = 0.0
    violated: Callable | None = None  # (model, values, w) -> (excess (B,), frequency (B,)) by NumPy, > TOL violates


def prove(problem: Problem, design, time_limit: float = TIME_LIMIT, progress: bool = False) -> RigorousReport:
    """Prove (or refute, or name what is left of) every spec and the closed-loop stability over the box.

    The time limit is shared: each spec and stability get an equal part of what is left when they start; the
    time that proved specs leave goes, in further passes, to the unresolved ones, which resume their boxes.
    """
    t0 = time.perf_counter()
    if problem.sampling is not None:
        return _sampled_unresolved(problem)
    responses = bx.Responses.of(design, problem)
    w_top = float(problem.grid.check[-1])
    sigma = float(problem.grid.min_decay)
    w_lo, w_hi = float(problem.grid.check[0]), float(problem.grid.check[-1])
    jobs = [_Job.of(spec.label, spec.kind, (spec.min_frequency, spec.max_frequency),
                    _spec_tasks(problem, design, responses, spec, w_top), w_lo, w_hi) for spec in problem.specs]
    jobs.append(_Job.of("closed-loop stability", "closed_loop", (0.0, np.inf),
                        _stability_tasks(problem, design, sigma, w_top), w_lo, w_hi))
    pending = jobs
    while pending:
        for i, job in enumerate(pending):
            budget = (time_limit - (time.perf_counter() - t0)) / (len(pending) - i)
            _run(job, problem, budget, progress)
        pending = [j for j in jobs if j.tasks]
        if time_limit - (time.perf_counter() - t0) < MIN_PASS:
            break
    outcomes = [j.outcome for j in jobs]
    stab = outcomes.pop()
    if stab.status == "proved":
        member = _stable_member(problem, design, sigma)
        if member:
            stab.status, stab.reason = "unresolved", member
        else:
            stab.reason = (f"no root on Re s = -{sigma:.3g} over the box and band, |L| < 1 above {w_top:g} rad/s, "
                           "and each model's nominal plant has every computed pole left of it")
    if progress:
        print(file=sys.stderr)
    ok = all(o.status == "proved" for o in [*outcomes, stab])
    return RigorousReport(ok, outcomes, stab, time.perf_counter() - t0, float(time_limit))


SAMPLED = ("the interval backend has no enclosure of the sampled loop's exp(-jwT) (the hold, the delay and "
           "Tustin's warping) nor of its discrete closed-loop poles; the sampled certificate (qftopt check) covers it")


def _sampled_unresolved(problem: Problem) -> RigorousReport:
    """A sampled loop ([controller] sample_time): every spec and stability unresolved, with the reason."""
    band = (0.0, float(problem.sampling.nyquist))
    specs = [Outcome(s.label, s.kind, "unresolved", (s.min_frequency, min(s.max_frequency, band[1])), left=1.0,
                     reason=SAMPLED) for s in problem.specs]
    return RigorousReport(False, specs, Outcome("closed-loop stability", "closed_loop", "unresolved", band, left=1.0,
                                                reason=SAMPLED), 0.0, 0.0)


# ---------------------------------------------------------------------------------------------- tasks


def _free(problem: Problem, model: int) -> list:
    return [p for p in problem.parameters if p.name in problem.plants[model].parameters and p.min < p.max]


def _enclosure(problem: Problem, design, model: int, free: list, form: str, sigma: float, what: Callable,
               disturbance: bool = False, cancel: bool = True) -> Callable:
    """(lo, hi, grad) -> what(loop, ev): the loop of ``model`` over the boxes, in the interval backend."""
    m = problem.plants[model]

    def run(lo, hi, grad):
        xs = iv.variables(lo, hi, grad)
        ctx = iv.Context(xs[-1], cancel)
        s = iv.frequency(form, ctx, sigma)
        const = lambda v: iv.Lau.of(iv.Dual.lift(v), ctx)
        env = {k: const(v) for k, v in problem.constants.items()}
        env.update({p.name: const(p.nominal if p.min == p.max else p.min) for p in problem.parameters})
        env.update({p.name: iv.Lau.of(xs[j], ctx) for j, p in enumerate(free)})
        ev = lambda e: ex.evaluate(e, s, env, exp=iv.no_exp, num=const)
        loop = sp.Loop(P=ev(m.tf), G=iv.tf_value(design.controller, s), F=iv.tf_value(design.prefilter, s),
                       H=ev(problem.sensor), Pd=ev(m.disturbance) if disturbance else None)
        return what(loop, ev)

    return run


def _boxes(free: list, t_edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The full parameter box once per frequency interval [t_edges[i], t_edges[i+1]]."""
    n = t_edges.size - 1
    lo = np.array([[p.min] * n for p in free] + [t_edges[:-1].tolist()]).reshape(len(free) + 1, n)
    hi = np.array([[p.max] * n for p in free] + [t_edges[1:].tolist()]).reshape(len(free) + 1, n)
    return lo, hi


def _low_edges(a: float, b: float) -> np.ndarray:
    """[a, b] cut at the decades in between (and at b / 1e3 when a = 0)."""
    start = a if a > 0 else b / 1e3
    inner = 10.0 ** np.arange(np.ceil(np.log10(start)), np.floor(np.log10(b)) + 1)
    inner = inner[(inner > start) & (inner < b)]
    return np.unique(np.concatenate([[a], [start] if a == 0 else [], inner, [b]]))


def _spec_tasks(problem, design, responses, spec, w_top) -> list[_Task]:
    a, b = float(spec.min_frequency), float(spec.max_frequency)
    omega = b if np.isfinite(b) else max(w_top, a)
    if spec.kind == "tracking":
        thr = iv._dn(10.0 ** (TOLERANCE / 10))
        sides = [lambda loop, ev: (sp.closed_loop("tracking", loop) / ev(spec.upper)).magnitude2(),
                 lambda loop, ev: (ev(spec.lower) / sp.closed_loop("tracking", loop)).magnitude2()]
    else:
        thr = iv._dn((1.0 + TOLERANCE) ** 2)
        sides = [lambda loop, ev: (sp.closed_loop(spec.kind, loop) / ev(spec.bound)).magnitude2()]
    dist = spec.kind == "disturbance"

    def violated(model, values, w):
        f = bx.points_family(problem, np.full(w.size, model), values)
        return bx.excess(spec, bx.pair_loop(f, responses, w, dist), w, problem.constants)

    tasks = []
    for k in range(len(problem.plants)):
        free = _free(problem, k)
        ranges = [("low", _low_edges(a, omega))] if a < omega else []
        if not np.isfinite(b):
            ranges.append(("high", np.array([0.0, 1.0 / max(a, omega)])))
        for form, edges in ranges:
            lo, hi = _boxes(free, edges)
            for what in sides:
                tasks.append(_Task(k, form, free, lo, hi, _enclosure(problem, design, k, free, form, 0.0, what, dist),
                                   "bound", thr, violated))
    return tasks


def _stability_tasks(problem, design, sigma, w_top) -> list[_Task]:
    def unstable(model, values, w):
        f = bx.points_family(problem, np.full(w.size, model), values)
        poles = fam.closed_loop_poles(f, design.controller)
        re = np.where(np.isnan(poles.real), -np.inf, poles.real)
        j = np.argmax(re, axis=1)
        top = re[np.arange(re.shape[0]), j]
        return top + sigma, np.abs(poles[np.arange(re.shape[0]), j].imag)  # > 0: a pole right of -sigma

    tasks = []
    for k in range(len(problem.plants)):
        free = _free(problem, k)
        lo, hi = _boxes(free, _low_edges(0.0, w_top))
        chi = _enclosure(problem, design, k, free, "plain", sigma, lambda loop, ev: (1.0 + loop.L).numerator(),
                         cancel=False)
        tasks.append(_Task(k, "plain", free, lo, hi, chi, "zero", violated=unstable))
        lo, hi = _boxes(free, np.array([0.0, 1.0 / w_top]))
        tail = _enclosure(problem, design, k, free, "high", sigma, lambda loop, ev: loop.L.magnitude2(), cancel=False)
        tasks.append(_Task(k, "high", free, lo, hi, tail, "bound", iv._dn(1.0)))
    return tasks


def _stable_member(problem: Problem, design, sigma: float) -> str:
    """'' if every model's nominal plant has every closed-loop pole at Re s < -sigma, else why not."""
    for k, m in enumerate(problem.plants):
        try:
            poles = fam.closed_loop_poles(bx.points_family(problem, np.array([k]), {}), design.controller)[0]
        except fam.NotRational:
            return f"{m.name}: the poles of a delay plant cannot be computed"
        top = np.nanmax(poles.real) if np.any(np.isfinite(poles)) else np.nan
        if not top < -sigma:
            return f"{m.name}: the nominal plant has a closed-loop pole at real part {top:.4g} > -{sigma:.3g}"
    return ""


# ---------------------------------------------------------------------------------------------- branch and bound


@dataclass
class _Job:
    """One spec (or stability): its outcome so far, the tasks with boxes still open, the volumes."""

    outcome: Outcome
    tasks: list
    total: float
    w_range: tuple[float, float]
    unsupported: float = 0.0  # volume of tasks without an enclosure

    @classmethod
    def of(cls, name, kind, band, tasks, w_lo, w_hi) -> _Job:
        total = sum(_volume(t, t.lo, t.hi, w_lo, w_hi).sum() for t in tasks) or 1.0
        tasks = sorted(tasks, key=lambda t: t.form != "high")  # the tails are quick: their time left goes on
        return cls(Outcome(name, kind, "unresolved", (float(band[0]), float(band[1]))), tasks, total, (w_lo, w_hi))


def _run(job: _Job, problem, budget, progress) -> None:
    """One pass over the job's open tasks within ``budget`` seconds; updates its outcome."""
    t0 = time.perf_counter()
    out, left = job.outcome, []
    for i, task in enumerate(job.tasks):
        share = (budget - (time.perf_counter() - t0)) / (len(job.tasks) - i)
        try:
            res = _branch_and_bound(task, problem, share, progress, out.name)
        except (iv.Unsupported, fam.NotRational) as exc:
            out.reason = f"{problem.plants[task.model].name}: {exc} has no interval enclosure"
            job.unsupported += _volume(task, task.lo, task.hi, *job.w_range).sum()
            continue
        out.boxes += res["boxes"]
        if res["point"] is not None:
            out.status, out.point = "violated", res["point"]
            out.reason, out.where, out.left = "the NumPy backend exceeds the bound at this point", [], 0.0
            job.tasks = []
            break
        if res["lo"].shape[1]:
            left.append(replace(task, lo=res["lo"], hi=res["hi"]))
    else:
        job.tasks = left
        volume = sum(_volume(t, t.lo, t.hi, *job.w_range).sum() for t in left) + job.unsupported
        out.status = "unresolved" if left or job.unsupported else "proved"
        out.left = float(volume / job.total) if out.status == "unresolved" else 0.0
        out.where = [_describe(problem, t, t.lo, t.hi) for t in left]
        if left and not out.reason.startswith(tuple(m.name + ":" for m in problem.plants)):
            out.reason = "time limit reached"
    out.seconds += time.perf_counter() - t0
    if progress:
        print(f"\r{out.name}: {out.status}, {out.boxes} boxes, {out.seconds:.1f} s".ljust(100), end="",
              file=sys.stderr, flush=True)


def _omega(task: _Task, t: np.ndarray) -> np.ndarray:
    if task.form == "high":
        with np.errstate(divide="ignore"):
            return 1.0 / t
    return t


def _volume(task, lo, hi, w_lo, w_hi) -> np.ndarray:
    """(unit parameter volume) x (log-frequency fraction of the check band) of each box."""
    v = np.ones(lo.shape[1])
    for j, p in enumerate(task.free):
        v *= _unit(p, hi[j]) - _unit(p, lo[j])
    wa, wb = np.sort([_omega(task, lo[-1]), _omega(task, hi[-1])], axis=0)
    with np.errstate(divide="ignore"):
        u = lambda w: np.clip(np.log(np.maximum(w, 1e-300) / w_lo) / np.log(w_hi / w_lo), 0.0, 1.0)
        return v * (u(wb) - u(wa))


def _unit(p, x):
    if p.spacing == "log":
        return np.log(x / p.min) / np.log(p.max / p.min)
    return (x - p.min) / (p.max - p.min)


def _describe(problem, task, lo, hi) -> str:
    """Where the boxes left lie, and (for a spec) the centre nearest the bound among the last DESCRIBE of them."""
    w = np.sort(np.concatenate([_omega(task, lo[-1]), _omega(task, hi[-1])]))
    text = f"{problem.plants[task.model].name}: {lo.shape[1]} boxes left at {w[0]:.4g}-{w[-1]:.4g} rad/s"
    if task.violated is None:
        return text
    c = _centre(lo[:, -DESCRIBE:], hi[:, -DESCRIBE:])
    wc = _omega(task, c[-1])
    with np.errstate(all="ignore"):
        e = task.violated(task.model, {p.name: c[j] for j, p in enumerate(task.free)}, wc)
    if isinstance(e, tuple):  # stability's centres: their poles say nothing about the bound
        return text
    j = int(np.argmax(e))
    params = ", ".join(f"{p.name}={c[i, j]:.4g}" for i, p in enumerate(task.free))
    text += f" (of the last {e.size} centres, nearest the bound: excess {e[j]:.3g} at {wc[j]:.4g} rad/s, {params})"
    if task.form == "low" and np.any(lo[-1] == 0):
        w0 = np.array([1e-6 * float(problem.grid.check[0])])
        with np.errstate(all="ignore"):
            e0 = float(task.violated(task.model, {p.name: np.array([p.nominal]) for p in task.free}, w0)[0])
        if e0 > -VANISHING:
            text += (f"; the margin vanishes as w -> 0 (excess {e0:.2g} at {w0[0]:.2g} rad/s, nominal plant), so the "
                     "boxes at w = 0 cannot be proved within the tolerance")
    return text


def _centre(lo, hi):
    return 0.5 * (lo + hi)


def _branch_and_bound(task: _Task, problem, budget: float, progress: bool, name: str) -> dict:
    t0 = time.perf_counter()
    queue = deque([(task.lo.copy(), task.hi.copy())])  # FIFO of blocks: a push or a pop never copies the queue
    n_open = task.lo.shape[1]

    def rest():
        if not queue:
            return np.zeros((task.lo.shape[0], 0)), np.zeros((task.lo.shape[0], 0))
        return np.concatenate([q[0] for q in queue], axis=1), np.concatenate([q[1] for q in queue], axis=1)

    boxes, shown = 0, 0.0
    model = problem.plants[task.model].name
    while queue:
        if time.perf_counter() - t0 > budget:
            break
        lo, hi = queue.popleft()
        if lo.shape[1] > BATCH:
            queue.appendleft((lo[:, BATCH:], hi[:, BATCH:]))
            lo, hi = lo[:, :BATCH], hi[:, :BATCH]
        n_open -= lo.shape[1]
        boxes += lo.shape[1]
        c = _centre(lo, hi)
        if task.violated is not None:
            w = _omega(task, c[-1])
            values = {p.name: c[j] for j, p in enumerate(task.free)}
            with np.errstate(all="ignore"):
                e = task.violated(task.model, values, w)
            if isinstance(e, tuple):
                e, w = e
            j = int(np.argmax(e))
            if e[j] > TOLERANCE:
                point = {"plant": model, "parameters": {k: float(v[j]) for k, v in values.items()},
                         "frequency": float(w[j]), "excess": float(e[j])}
                q_lo, q_hi = rest()
                return {"boxes": boxes, "point": point, "lo": q_lo, "hi": q_hi}
        r = np.maximum(iv._up(hi - c), iv._up(c - lo))
        with np.errstate(all="ignore"):
            box = task.enclose(lo, hi, True)
            mid = task.enclose(c, c, False)
        if task.test == "bound":
            done = iv.mean_value_upper(box, mid, r) <= task.threshold
        else:
            rect = iv.mean_value_complex(box, mid, r)
            im = (np.zeros_like(c[0]), np.zeros_like(c[0])) if rect.im is None else rect.im
            done = (rect.re[0] > 0) | (rect.re[1] < 0) | (im[0] > 0) | (im[1] < 0)
        keep = ~done
        if np.any(keep):
            a, b = _split(task, lo[:, keep], hi[:, keep], iv.smear(box, r)[:, keep], problem)
            queue.append((np.concatenate([a[0], b[0]], axis=1), np.concatenate([a[1], b[1]], axis=1)))
            n_open += 2 * a[0].shape[1]
        now = time.perf_counter()
        if progress and now - shown > (0.25 if sys.stderr.isatty() else 5.0):
            shown = now
            print(f"\r{name} | {model} {task.form}: {boxes} boxes, {n_open} open, "
                  f"{now - t0:.1f}/{budget:.0f} s".ljust(100), end="", file=sys.stderr, flush=True)
    q_lo, q_hi = rest()
    return {"boxes": boxes, "point": None, "lo": q_lo, "hi": q_hi}


def _split(task, lo, hi, smear, problem):
    """Halve each box in its coordinate of largest smear (widest relative width if the enclosure is unbounded).

    Relative width: a parameter's share of its range in its own spacing; frequency: decades / FREQUENCY_UNIT.
    """
    n, m = lo.shape
    rel = np.empty((n, m))
    for j, p in enumerate(task.free):
        rel[j] = _unit(p, hi[j]) - _unit(p, lo[j])
    with np.errstate(divide="ignore", invalid="ignore"):
        rel[-1] = np.where(lo[-1] > 0, np.log10(hi[-1] / lo[-1]) / FREQUENCY_UNIT, np.inf)
    finite = np.all(np.isfinite(smear), axis=0) & (np.max(smear, axis=0) > 0)
    axis = np.where(finite, np.argmax(np.where(np.isfinite(smear), smear, 0.0), axis=0), np.argmax(rel, axis=0))
    cols = np.arange(m)
    a_lo, a_hi, b_lo, b_hi = lo.copy(), hi.copy(), lo.copy(), hi.copy()
    x0, x1 = lo[axis, cols], hi[axis, cols]
    geometric = np.array([p.spacing == "log" for p in task.free] + [True])[axis]
    with np.errstate(invalid="ignore"):
        mid = np.where(geometric & (x0 > 0), np.sqrt(x0 * x1), 0.5 * (x0 + x1))
    mid = np.where((axis == n - 1) & (x0 == 0), x1 * SPLIT_AT_ZERO, mid)
    mid = np.clip(mid, x0, x1)
    a_hi[axis, cols] = mid
    b_lo[axis, cols] = mid
    return (a_lo, a_hi), (b_lo, b_hi)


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
