"""What the interval proof bounds: per spec (or closed-loop stability), plant model and frequency form, the
enclosures of the function over boxes, the NumPy check at the boxes' centres, and the initial boxes.

Specs: |h|^2 <= threshold with h = f / bound (upper sides) or bound / f (the tracking's lower side), f the
spec's :func:`qftopt.qft.specs.closed_loop`. Two *forms* enclose the same |h|^2, and a box is proved by either:

* direct: the Lau value of h, factor by factor (:meth:`qftopt.verify.laurent.Lau.magnitude2`);
* complement: f = Y (1 - S) with S = 1/(1 + L) and Y = f / (L S), an exact identity of rational functions, whose
  Lau factors cancel with L's (tracking: Y = F / H; robust stability: Y = 1). Then
  |h|^2 = |Y / bound|^2 |1 - S|^2 (or its reciprocal for the lower side), where |1 - S|^2 = (1 - Re S)^2 + (Im S)^2
  is taken from the enclosure of S itself. Below crossover S is small, so the enclosure's absolute error is
  small there, where the direct form's relative error (the plant in the numerator and in 1 + L) is not: with
  integral action T, T_U and T_L tend to 1 as w -> 0, and only this form sees the sign of what is left.

Both come from the one ``closed_loop`` formula: Y is that formula divided by L S in the Lau arithmetic, no second
copy of a spec. Closed-loop stability: the zero exclusion of the characteristic polynomial on Re s = -min_decay
up to Omega, and |L| < 1 above it (:mod:`qftopt.verify.rigorous`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..problem import expr as ex
from ..problem.model import Problem
from ..qft import family as fam
from ..qft import specs as sp
from . import bnb, forms, jet
from . import boxsearch as bx
from . import disc as dc
from . import interval as iv
from . import laurent as lr
from .interval import INF, _dn, _up

COMPLEMENT = ("tracking", "stability")  # kinds whose closed loop is Y L S with Y free of the plant


@dataclass(frozen=True)
class Key:
    """One branch and bound: ``job`` indexes problem.specs (len(specs): closed-loop stability); ``side``: 0 or 1
    (tracking: upper, lower; stability: the characteristic polynomial, the tail)."""

    job: int
    model: int
    form: str
    side: int


@dataclass(frozen=True)
class Methods:
    """Which techniques the proof uses (all by default; the benchmark turns them off for its 'before' column)."""

    complement: bool = True
    reduce: bool = True
    discs: bool = True
    taylor: bool = True
    variants: tuple = (None, "low")  # the loop as written, and with its sums normalized (see laurent.Lau)
    tighten: bool = True  # the mean-value form of each sum factor (see enclosure)
    hints: bool = True  # a box that no form bounds splits by the smear of 1 + L's numerator


ALL = Methods()


def free(problem: Problem, model: int) -> list:
    """The model's parameters with min < max: the box's coordinates, before t."""
    return [p for p in problem.parameters if p.name in problem.plants[model].parameters and p.min < p.max]


def enclosure(problem: Problem, design, model: int, form: str, sigma: float, what: Callable,
              disturbance: bool = False, cancel: bool = True, variants: tuple = (None,),
              tighten: bool = True) -> Callable:
    """(lo, hi, grad, part=None) -> what(loop, ev): the loop of ``model`` over the boxes, in the interval backend.

    grad: True (a :class:`~qftopt.verify.interval.Dual` with derivatives in every coordinate: returns the pair
    (over the boxes, at their centres)), False (values only), "jet" (a :class:`~qftopt.verify.jet.Jet`: value and
    two derivatives in t) or "tight jet" (the same, each coefficient in its mean-value form over the parameters:
    :func:`_tightened_jets`). With derivatives, every sum factor of the loop (a polynomial of the plant, 1 + L) takes
    the mean-value form about the centre, intersected with its natural enclosure: a parameter that appears in
    several of its terms (the pump's C and m in its cubic, whose terms cancel at the hydraulic resonance) widens
    it only to second order. The centre's run goes first and records the factors in the order they are made.
    variants: the ``normalize`` modes of :class:`~qftopt.verify.laurent.Context` to evaluate the loop with; with more
    than one, ``what`` returns a tuple of forms and the tuples are joined (the same forms, once per variant);
    ``part``: the index of the one variant to evaluate (None: all).
    """
    m = problem.plants[model]
    names = free(problem, model)
    every = variants

    def once(xs, normalize, hook):
        ctx = lr.Context(xs[-1], cancel, normalize, hook)
        s = lr.frequency(form, ctx, sigma)
        const = lambda v: lr.Lau.of(ctx.lift(v), ctx)
        env = {k: const(v) for k, v in problem.constants.items()}
        env.update({p.name: const(p.nominal if p.min == p.max else p.min) for p in problem.parameters})
        env.update({p.name: lr.Lau.of(xs[j], ctx) for j, p in enumerate(names)})
        ev = lambda e: ex.evaluate(e, s, env, exp=iv.no_exp, num=const)
        loop = sp.Loop(P=ev(m.tf), G=lr.tf_value(design.controller, s), F=lr.tf_value(design.prefilter, s),
                       H=ev(problem.sensor), Pd=ev(m.disturbance) if disturbance else None)
        return what(loop, ev)

    def join(parts):
        return parts[0] if len(parts) == 1 else tuple(f for part in parts for f in part)

    def run(lo, hi, grad, part=None):
        variants = every if part is None else (every[part],)
        if grad == "tight jet" and lo.shape[0] > 1:
            return join([_tightened_jets(lambda xs, v=v: once(xs, v, None), lo, hi) for v in variants])
        if grad is not True:
            xs = jet.variables(lo, hi) if grad in ("jet", "tight jet") else iv.variables(lo, hi, False)
            return join([once(xs, v, None) for v in variants])
        c = 0.5 * (lo + hi)
        r = np.maximum(_up(hi - c), _up(c - lo))
        xc, xs = iv.variables(c, c, False), iv.variables(lo, hi, True)
        box, mid = [], []
        for v in variants:
            trace = _Trace(r)
            mid.append(once(xc, v, trace.record if tighten else None))
            box.append(once(xs, v, trace.tighten if tighten else None))
        return join(box), join(mid)

    return run


def _tightened_jets(once: Callable, lo: np.ndarray, hi: np.ndarray):
    """once(jet variables) -> Jet or tuple of Jets, with each coefficient in the mean-value form about the centre of
    the parameters (:func:`qftopt.verify.jet.tighten`): f''(0, P) then widens with the square of P's width, where the
    natural enclosure widens linearly (the Taylor form needs its sign over P)."""
    c = 0.5 * (lo + hi)
    r = np.maximum(_up(hi[:-1] - c[:-1]), _up(c[:-1] - lo[:-1]))
    c_lo, c_hi = c.copy(), c.copy()
    c_lo[-1], c_hi[-1] = lo[-1], hi[-1]
    box, mid = once(jet.dual_variables(lo, hi)), once(jet.variables(c_lo, c_hi))
    if isinstance(box, tuple):
        return tuple(jet.tighten(b, m, r) for b, m in zip(box, mid))
    return jet.tighten(box, mid, r)


class _Trace:
    """The sum factors of the centres' run, in order, for the mean-value form of the same factors over the boxes."""

    def __init__(self, r: np.ndarray):
        self.r, self.items, self.i = r, [], 0

    def record(self, f, how):
        self.items.append((how, f))
        return f

    def tighten(self, f, how):
        if self.i is None or self.i >= len(self.items) or self.items[self.i][0] != how or f.g is None:
            self.i = None  # the runs took different paths (a normalization that the box's zeros forbid): stop
            return f
        centre = self.items[self.i][1]
        self.i += 1
        return iv.Dual(forms.mean_value_complex(f, centre, self.r), f.g)


def spec_forms(kind: str, loop: sp.Loop, bound, upper: bool, methods: Methods = ALL) -> tuple:
    """Enclosures of |f / bound|^2 (``upper``) or |bound / f|^2, f = closed_loop(kind, loop): a tuple of real Duals.

    Forms: direct; complement (kinds in COMPLEMENT); the ratio form |X|^2 / |1 + L|^2 with X = f / S, |1 + L| from the
    disc of L (natural, without derivatives); and the log-derivative forms of f = X S and of f = Y (1 - S), whose
    derivatives d log|h|^2 = 2 Re(d log X - T d log L) (or 2 Re(d log Y + S d log L)) take L's factors one by one.
    Then the hints (:class:`qftopt.verify.forms.Hint`): the factors of 1 + L, to split a box that no form bounds.
    """
    f = sp.closed_loop(kind, loop)
    h = f / bound if upper else bound / f
    y = f / (loop.L * loop.S) if kind in COMPLEMENT else None
    out = [h.magnitude2()]
    if methods.complement and y is not None:
        q = (1.0 - loop.S.value()).abs2()
        out.append((y / bound).magnitude2() * q if upper else (bound / y).magnitude2() / q)
    if isinstance(loop.L.ctx.t, jet.Jet):  # the Taylor form: these two
        return tuple(out)
    hints = tuple(forms.Hint(d.v, d.g) for d in loop.S.d) if methods.hints else ()  # 1 + L's numerator: split by it
    if not methods.discs:
        return (*out, *hints)
    x = f / loop.S
    d = dc.of_lau(loop.L)
    out.append(_ratio_form(x, bound, _return_difference(loop.L, d), upper))  # (|Y|^2 / |1 + 1/L|^2 was never the best on the pump)
    value = iv.CI((np.min([o.v.re[0] for o in out], axis=0), np.min([o.v.re[1] for o in out], axis=0)))
    lam = _log_derivative(loop.L)
    if lam is None:  # at the centres (no derivatives): the forms' best value, for the mean-value form's f(c)
        return (*out, *(forms.LogDual(value) for _ in range(1 + (y is not None))), *hints)
    s_disc = _smaller((1.0 + d).recip(), dc.Disc.of(loop.S.value().v))
    out.append(_log_form(value, x / bound, -(1.0 - s_disc), lam, upper))
    if y is not None:
        out.append(_log_form(value, y / bound, s_disc, lam, upper))
    return (*out, *hints)


def _log_form(value: iv.CI, z, factor: dc.Disc, lam_l: iv.CI, upper: bool) -> forms.LogDual:
    """|h|^2 with h = z g(L) (``upper``; 1 / h otherwise), d log g = factor d log L: derivatives 2 Re(d log h)."""
    lam = _log_derivative(z)
    part = factor * dc.Disc.of(lam_l)
    with np.errstate(invalid="ignore"):
        lo, hi = _dn(part.c.real - part.r), _up(part.c.real + part.r)
    if lam is not None:
        lo, hi = iv.radd((lo, hi), lam.re)
    if not upper:
        lo, hi = -hi, -lo
    with np.errstate(invalid="ignore"):
        lo, hi = np.where(np.isnan(lo), -INF, 2 * lo), np.where(np.isnan(hi), INF, 2 * hi)
    return forms.LogDual(value, iv.CI((lo, hi)))


def _log_derivative(x) -> iv.CI | None:
    """d log x / d(coordinates) of a Lau value, (n_vars, B) complex: sum of f'/f over its factors (and k t'/t)."""
    out = None
    terms = [(f, 1) for f in x.n] + [(f, -1) for f in x.d] + ([(x.ctx.t, x.k)] if x.k else [])
    for f, k in terms:
        term = f.log_derivative()
        if term is None:
            continue
        term = term if k == 1 else term * float(k)
        out = term if out is None else out + term
    return out


def _smaller(a: dc.Disc, b: dc.Disc) -> dc.Disc:
    keep = a.r <= b.r
    return dc.Disc(np.where(keep, a.c, b.c), np.where(keep, a.r, b.r))


def _ratio_form(x, bound, den: tuple, upper: bool) -> iv.Dual:
    """|x / bound|^2 / den^2 (``upper``) or |bound / x|^2 den^2 as a real Dual without derivatives; ``den``: bounds."""
    if upper:
        m = (x / bound).magnitude2().v.re[1]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            hi = np.where(den[0] > 0, _up(m / _dn(den[0] * den[0])), INF)
    else:
        m = (bound / x).magnitude2().v.re[1]
        with np.errstate(invalid="ignore", over="ignore"):
            hi = _up(m * _up(den[1] * den[1]))
    hi = np.where(np.isnan(hi), INF, hi)
    return iv.Dual(iv.CI((np.zeros_like(hi), hi)))


def _return_difference(L, d: dc.Disc) -> tuple:
    """Bounds (lo, hi) of |1 + L| over each box: from the disc of L, and from |L| alone (|1 + L| >= |1 - |L||)."""
    r2 = L.magnitude2().v.re
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        r_lo, r_hi = np.maximum(_dn(np.sqrt(np.maximum(r2[0], 0.0))), 0.0), _up(np.sqrt(r2[1]))
        a_lo, a_hi = (1.0 + d).modulus()
        lo, hi = np.maximum.reduce([a_lo, _dn(1.0 - r_hi), _dn(r_lo - 1.0)]), np.minimum(a_hi, _up(1.0 + r_hi))
    return np.where(np.isnan(lo), 0.0, lo), np.where(np.isnan(hi), INF, hi)


def keys(problem: Problem) -> list[Key]:
    out = []
    top = float(problem.grid.check[-1])
    for i, spec in enumerate(problem.specs):
        a, b = float(spec.min_frequency), float(spec.max_frequency)
        omega = b if np.isfinite(b) else max(top, a)
        forms = (["low"] if a < omega else []) + (["high"] if not np.isfinite(b) else [])
        sides = (0, 1) if spec.kind == "tracking" else (0,)
        out += [Key(i, k, f, side) for k in range(len(problem.plants)) for f in forms for side in sides]
    n = len(problem.specs)
    out += [Key(n, k, f, side) for k in range(len(problem.plants)) for f, side in (("plain", 0), ("high", 1))]
    return out


def build(problem: Problem, design, key: Key, methods: Methods = ALL) -> bnb.Task:
    """The branch and bound's task for ``key``, with its initial boxes."""
    top = float(problem.grid.check[-1])
    names = free(problem, key.model)
    spacing = tuple("log" if p.spacing == "log" else "lin" for p in names) + ("log",)
    unit = np.array([[p.min, p.max] for p in names] + [[float(problem.grid.check[0]), top]]).reshape(-1, 2)
    if key.job == len(problem.specs):
        return _stability(problem, design, key, names, spacing, unit, top, methods)
    spec = problem.specs[key.job]
    a, b = float(spec.min_frequency), float(spec.max_frequency)
    omega = b if np.isfinite(b) else max(top, a)
    edges = _low_edges(a, omega) if key.form == "low" else np.array([0.0, 1.0 / max(a, omega)])
    dist = spec.kind == "disturbance"
    if spec.kind == "tracking":
        thr = iv._dn(10.0 ** (bnb.TOLERANCE / 10))
        upper, expr = key.side == 0, spec.upper if key.side == 0 else spec.lower
    else:
        thr, upper, expr = iv._dn((1.0 + bnb.TOLERANCE) ** 2), True, spec.bound
    what = lambda loop, ev: spec_forms(spec.kind, loop, ev(expr), upper, methods)
    responses = bx.Responses.of(design, problem)

    def violated(c):
        w = bnb.omega(key.form, c[-1])
        f = bx.points_family(problem, np.full(w.size, key.model), {p.name: c[j] for j, p in enumerate(names)})
        return bx.excess(spec, bx.pair_loop(f, responses, w, dist), w, problem.constants), w

    enclose = enclosure(problem, design, key.model, key.form, 0.0, what, dist, variants=methods.variants,
                        tighten=methods.tighten)
    vanishing = methods.taylor and edges[0] == 0 and _vanishing(names, violated, unit)
    taylor = (lambda lo, hi, tight=False, part=None: enclose(lo, hi, "tight jet" if tight else "jet", part)) \
        if vanishing else None
    task = bnb.Task(key.model, key.form, spacing, unit, *_boxes(names, edges), None, enclose, "bound", thr, violated,
                    methods.reduce, taylor, len(methods.variants))
    return _with_volume(task)


def _vanishing(names: list, violated: Callable, unit: np.ndarray) -> bool:
    """Whether the nominal plant's excess at t -> 0 (w -> 0, or infinity in the high form) is within
    ``bnb.TAYLOR_NEAR`` of the bound: a margin that vanishes there, for the Taylor form at t = 0."""
    t = 1e-6 * min(unit[-1][0], 1.0 / unit[-1][1])
    c = np.array([[p.nominal] for p in names] + [[t]])
    with np.errstate(all="ignore"):
        e = violated(c)[0][0]
    return bool(e > -bnb.TAYLOR_NEAR)


def _stability(problem, design, key, names, spacing, unit, top, methods) -> bnb.Task:
    sigma = float(problem.grid.min_decay)

    def unstable(c):
        f = bx.points_family(problem, np.full(c.shape[1], key.model), {p.name: c[j] for j, p in enumerate(names)})
        poles = fam.closed_loop_poles(f, design.controller)
        re = np.where(np.isnan(poles.real), -np.inf, poles.real)
        j = np.argmax(re, axis=1)
        rows = np.arange(re.shape[0])
        return re[rows, j] + sigma, np.abs(poles[rows, j].imag)  # > 0: a pole right of -sigma

    if key.side == 0:
        chi = enclosure(problem, design, key.model, "plain", sigma, lambda loop, ev: (1.0 + loop.L).numerator(),
                        cancel=False, tighten=methods.tighten)
        task = bnb.Task(key.model, "plain", spacing, unit, *_boxes(names, _low_edges(0.0, top)), None, chi, "zero",
                        violated=unstable)
    else:
        tail = enclosure(problem, design, key.model, "high", sigma, lambda loop, ev: (loop.L.magnitude2(),),
                         cancel=False, tighten=methods.tighten)
        task = bnb.Task(key.model, "high", spacing, unit, *_boxes(names, np.array([0.0, 1.0 / top])), None, tail,
                        "bound", iv._dn(1.0))
    return _with_volume(task)


def _with_volume(task: bnb.Task) -> bnb.Task:
    task.vol = bnb.volume(task, task.lo, task.hi)
    return task


def _boxes(names: list, t_edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The full parameter box once per frequency interval [t_edges[i], t_edges[i+1]]."""
    n = t_edges.size - 1
    lo = np.array([[p.min] * n for p in names] + [t_edges[:-1].tolist()]).reshape(len(names) + 1, n)
    hi = np.array([[p.max] * n for p in names] + [t_edges[1:].tolist()]).reshape(len(names) + 1, n)
    return lo, hi


def _low_edges(a: float, b: float) -> np.ndarray:
    """[a, b] cut at the decades in between (and at b / 1e3 when a = 0)."""
    start = a if a > 0 else b / 1e3
    inner = 10.0 ** np.arange(np.ceil(np.log10(start)), np.floor(np.log10(b)) + 1)
    inner = inner[(inner > start) & (inner < b)]
    return np.unique(np.concatenate([[a], [start] if a == 0 else [], inner, [b]]))
