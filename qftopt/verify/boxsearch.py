"""The worst point of each spec over the whole parameter box, not only over its grid.

The check family is a grid of the parameter box, and a resonance or a crossover can peak at a
parameter value between grid points. For each spec and each plant model, a bounded local search
(SLSQP) maximises the spec's excess (:func:`qftopt.qft.specs.violation`) over the parameters that the
model uses and log frequency, inside the parameter box and the spec's band (within the range of the
frequency grid). The searches start from the worst grid plants of the model at their worst grid
frequency, and from the best few of a seeded, scrambled Sobol set of interior plants, screened on the
frequency grid first. Every candidate is evaluated through the problem's expression trees and
:mod:`qftopt.qft.specs`, the code that evaluates the grid (:func:`scan`): no formula is typed twice.

Coordinates: a parameter with min < max maps to u in [0, 1], linearly or logarithmically as its
``spacing`` says, and frequency is t = ln w. Gradients are central differences (one-sided on the faces
of the box); the 2 d + 1 points of one gradient are evaluated in one vectorised call. SLSQP rather than
L-BFGS-B: SciPy's L-BFGS-B calls BLAS on its tiny matrices, and OpenBLAS's threads on a loaded 2-core
machine made the pump's search take 2.6 s (0.36 s with one BLAS thread) against SLSQP's 0.27 s, for
the same maxima.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize
from scipy.stats import qmc

from ..problem import expr as ex
from ..problem.model import Parameter, Problem, Spec
from ..qft import dense, sampling
from ..qft import specs as sp
from ..qft.dense import excess
from ..qft.family import PlantFamily, build

GRID_STARTS = 3  # searches per spec and model from its worst grid plants
SOBOL_LOG2 = 3  # 2**3 interior plants per model: each parameter's range has one of them in each eighth
SOBOL_STARTS = 2  # searches per spec and model from the best of them
SEED = 0
STEP = 1e-6  # finite-difference step in u (unit range) and in ln w
MAX_ITER = 60  # SLSQP iterations per search
HUGE = 1e300  # finite stand-in for an infinite excess, so that the search's arithmetic stays finite

Response = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Responses:
    """G(jw) and F(jw): callables of frequencies (rad/s, any shape) that return complex arrays of that shape."""

    controller: Response
    prefilter: Response

    @classmethod
    def of(cls, design, problem: Problem) -> Responses:
        """From a :class:`qftopt.lti.design.Design` (as it runs in ``problem``'s loop, sampled or not:
        :func:`qftopt.qft.sampling.responses`) or a pair of callables ``(G, F)``."""
        if isinstance(design, Responses):
            return design
        if hasattr(design, "controller"):
            return cls(*sampling.responses(problem, design))
        g, f = design
        return cls(g, f)


@dataclass(frozen=True)
class BoxPoint:
    """A plant of the box at one frequency.

    model: index into ``problem.plants``; parameters: the model's uncertain parameters by name; frequency: rad/s;
    excess: :func:`qftopt.qft.specs.violation` there (relative for magnitude specs, dB for tracking; > 0 violates).
    """

    model: int
    parameters: dict[str, float]
    frequency: float
    excess: float


def grid_loop(family: PlantFamily, responses: Responses, w: np.ndarray, rows: np.ndarray,
              H: np.ndarray | None = None, with_disturbance: bool = False) -> sp.Loop:
    """The loop of plants ``rows`` x frequencies ``w``: P, Pd of shape (n_rows, n_freq); G, F, H of (n_freq,)."""
    return sp.Loop(
        P=family.response(w, "tf", rows),
        G=responses.controller(w),
        F=responses.prefilter(w),
        H=family.problem.sensor_response(w) if H is None else H,
        Pd=family.response(w, "disturbance", rows) if with_disturbance else None,
    )


def pair_loop(family: PlantFamily, responses: Responses, w: np.ndarray, with_disturbance: bool = False) -> sp.Loop:
    """The loop of pairs, plant i of ``family`` at frequency ``w[i]``; every array of shape (n,)."""
    P = np.empty(w.size, complex)
    Pd = np.empty(w.size, complex) if with_disturbance else None
    for k, model in enumerate(family.problem.plants):
        sel = np.nonzero(family.model == k)[0]
        if sel.size:
            env = family.env(sel, column=False)
            P[sel] = ex.freqresp(model.tf, w[sel], env)
            if with_disturbance:
                Pd[sel] = ex.freqresp(model.disturbance, w[sel], env)
    return sp.Loop(P=P, G=responses.controller(w), F=responses.prefilter(w),
                   H=family.problem.sensor_response(w), Pd=Pd)


def scan(problem: Problem, family: PlantFamily, responses: Responses, w: np.ndarray,
         progress=None, store: dense.Responses | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Every spec over every plant of ``family`` at every frequency ``w`` (rad/s): :func:`qftopt.qft.dense.spec_rows`
    with the design's G and F; ``store`` holds the family's responses at ``w`` when they were kept.

    Returns
    -------
    row_max : (n_specs, n_plants), the largest excess of each plant (-inf where the spec's band misses ``w``).
    row_arg : (n_specs, n_plants) int, the index into ``w`` where it occurs.
    """
    w = np.asarray(w, dtype=float)
    return dense.spec_rows(problem, family, w, responses.controller(w), responses.prefilter(w), store=store,
                           progress=progress)


def points_family(problem: Problem, model: np.ndarray, values: Mapping[str, np.ndarray]) -> PlantFamily:
    """A :class:`PlantFamily` of given plants: ``model`` (n,) and some parameters' values (n,); the rest nominal."""
    model = np.asarray(model, dtype=int)
    full = {p.name: np.asarray(values[p.name], dtype=float) if p.name in values else np.full(model.size, p.nominal)
            for p in problem.parameters}
    return PlantFamily(problem=problem, model=model, values=full, nominal=0)


@dataclass(frozen=True)
class _Box:
    """A model's parameters, those with min < max (free), and the map from unit coordinates u in [0, 1]."""

    model: int
    used: tuple[Parameter, ...]
    free: tuple[Parameter, ...]

    @classmethod
    def of(cls, problem: Problem, model: int) -> _Box:
        used = tuple(p for p in problem.parameters if p.name in problem.plants[model].parameters)
        return cls(model, used, tuple(p for p in used if p.min < p.max))

    @property
    def dim(self) -> int:
        return len(self.free)

    def values(self, u: np.ndarray) -> dict[str, np.ndarray]:
        """u (n, dim) -> name -> (n,) for every used parameter; the faces u = 0 and 1 map to min and max exactly."""
        out = {p.name: np.full(u.shape[0], p.nominal) for p in self.used}
        for j, p in enumerate(self.free):
            x = np.clip(u[:, j], 0.0, 1.0)
            v = p.min * (p.max / p.min) ** x if p.spacing == "log" else p.min + x * (p.max - p.min)
            out[p.name] = np.where(x <= 0, p.min, np.where(x >= 1, p.max, v))
        return out

    def coords(self, values: Mapping[str, np.ndarray], n: int) -> np.ndarray:
        """name -> (n,) -> u (n, dim)."""
        x = {p.name: np.atleast_1d(np.asarray(values[p.name], dtype=float)) for p in self.free}
        cols = [np.log(x[p.name] / p.min) / np.log(p.max / p.min) if p.spacing == "log"
                else (x[p.name] - p.min) / (p.max - p.min) for p in self.free]
        return np.clip(np.stack(cols, axis=1), 0.0, 1.0) if cols else np.zeros((n, 0))

    def family(self, problem: Problem, u: np.ndarray) -> PlantFamily:
        return points_family(problem, np.full(u.shape[0], self.model), self.values(u))


@dataclass
class BoxSearch:
    """What :func:`search` found.

    Attributes
    ----------
    maxima : per spec, the distinct end points of its local searches, worst first.
    plants : the distinct plants among the end points, and the Sobol plants: the plants whose closed-loop
        poles the certificate takes in addition to the grid's.
    searches : the number of local searches.
    seconds : wall time.
    """

    maxima: list[list[BoxPoint]]
    plants: PlantFamily
    searches: int
    seconds: float


def search(problem: Problem, responses: Responses, family: PlantFamily, w: np.ndarray, row_max: np.ndarray,
           row_arg: np.ndarray, extra: Sequence[BoxPoint | None] = ()) -> BoxSearch:
    """Maximise every spec's excess over each model's parameter box and the spec's band within [w[0], w[-1]].

    Parameters
    ----------
    family, w, row_max, row_arg : the grid plants, the frequency grid (rad/s, increasing) and :func:`scan` of them.
    extra : per spec, one more start (e.g. the grid's worst point refined in frequency), or None.

    Deterministic: the Sobol set is seeded (SEED) and the searches run in a fixed order.
    """
    t0 = time.perf_counter()
    boxes = [_Box.of(problem, m) for m in range(len(problem.plants))]
    sobol = join(problem, [b.family(problem, qmc.Sobol(b.dim, scramble=True, seed=SEED).random_base2(SOBOL_LOG2))
                            for b in boxes if b.dim])
    s_max, s_arg = scan(problem, sobol, responses, w)
    maxima, ends = [], []
    for k, spec in enumerate(problem.specs):
        lo, hi = max(spec.min_frequency, w[0]), min(spec.max_frequency, w[-1])
        found = []
        for b in boxes if lo <= hi else ():
            starts = [_grid_starts(b, family, w, row_max[k], row_arg[k], GRID_STARTS),
                      _grid_starts(b, sobol, w, s_max[k], s_arg[k], SOBOL_STARTS)]
            if k < len(extra) and extra[k] is not None and extra[k].model == b.model:
                starts.append(np.append(b.coords(extra[k].parameters, 1)[0], np.log(extra[k].frequency))[None])
            found += [_maximise(problem, spec, b, responses, z, lo, hi) for z in np.vstack(starts)]
        ends += found
        maxima.append(_distinct(found))
    searches, ends = len(ends), _distinct(ends, frequency=False)
    plants = join(problem, [family_of(problem, ends), sobol])
    return BoxSearch(maxima, plants, searches, time.perf_counter() - t0)


def box_worst(problem: Problem, design, family: PlantFamily | None = None, frequencies: np.ndarray | None = None,
              row_worst: Sequence[tuple[np.ndarray, np.ndarray]] | None = None,
              threshold: float = 0.0) -> list[list[BoxPoint]]:
    """Per spec, the points of the parameter box where its excess exceeds ``threshold``, worst first.

    The points are the distinct local maxima that :func:`search` finds, in (parameters, frequency).

    Parameters
    ----------
    problem : the problem; its specs, plant models and parameter box.
    design : a :class:`qftopt.lti.design.Design`, or ``(G, F)``, callables of w (rad/s, array) returning the complex
        G(jw) and F(jw) of that shape, e.g. ``(lambda w: layout.controller.evaluate(x, 1j * w), ...)``.
    family : the grid plants whose worst rows start the searches (default: the check family).
    frequencies : rad/s, increasing: the grid of the starts, whose range bounds the search (default: the check grid).
    row_worst : per spec, ``(max, arg)``: the largest excess (:func:`qftopt.qft.specs.violation`) of each plant of
        ``family`` on ``frequencies``, shape (n_plants,), and its index into ``frequencies``, e.g. from the
        exchange loop's screen; computed by :func:`scan` when omitted.
    threshold : the excess above which a point is returned (0: the violations).

    Returns
    -------
    One list per spec, in ``problem.specs`` order, of :class:`BoxPoint` (model index into ``problem.plants``,
    the model's parameters by name, frequency in rad/s, excess).
    """
    responses = Responses.of(design, problem)
    family = family or build(problem, problem.grid.check_parameter_points)
    w = np.asarray(problem.grid.check if frequencies is None else frequencies, dtype=float)
    if row_worst is None:
        row_max, row_arg = scan(problem, family, responses, w)
    else:
        row_max, row_arg = np.array([m for m, _ in row_worst]), np.array([a for _, a in row_worst])
    found = search(problem, responses, family, w, row_max, row_arg)
    return [[p for p in points if p.excess > threshold] for points in found.maxima]


def join(problem: Problem, parts: Sequence[PlantFamily]) -> PlantFamily:
    """The plants of several families, in order (its nominal row is the first)."""
    return points_family(problem, np.concatenate([f.model for f in parts] + [np.zeros(0, int)]),
                         {p.name: np.concatenate([f.values[p.name] for f in parts] + [np.zeros(0)])
                          for p in problem.parameters})


def family_of(problem: Problem, points: Sequence[BoxPoint]) -> PlantFamily:
    """The plants of box points as a family (parameters a point's model does not use at nominal)."""
    values = {p.name: np.array([q.parameters.get(p.name, p.nominal) for q in points], dtype=float)
              for p in problem.parameters}
    return points_family(problem, np.array([q.model for q in points], dtype=int), values)


def _grid_starts(b: _Box, family: PlantFamily, w: np.ndarray, vmax: np.ndarray, varg: np.ndarray,
                 n: int) -> np.ndarray:
    """(n', dim + 1) starts: the ``n`` worst plants of model ``b`` in ``family`` at their worst w (not -inf)."""
    rows = np.nonzero((family.model == b.model) & (vmax > -np.inf))[0]
    rows = rows[np.argsort(vmax[rows], kind="stable")[::-1][:n]]
    u = b.coords({k: v[rows] for k, v in family.values.items()}, rows.size)
    return np.column_stack([u, np.log(w[varg[rows]])])


def _maximise(problem: Problem, spec: Spec, b: _Box, responses: Responses, z0: np.ndarray,
              lo: float, hi: float) -> BoxPoint:
    """One bounded local search of ``spec``'s excess over (u, ln w) from ``z0``; never worse than its start."""
    lb = np.append(np.zeros(b.dim), np.log(lo))
    ub = np.append(np.ones(b.dim), np.log(hi))
    z0 = np.clip(z0, lb, ub)
    n = z0.size

    def excess_at(z: np.ndarray) -> np.ndarray:  # (m, n) -> (m,)
        wz = np.clip(np.exp(z[:, -1]), lo, hi)  # exp(ln lo) may round below lo, out of the band
        loop = pair_loop(b.family(problem, z[:, :-1]), responses, wz, spec.kind == "disturbance")
        return np.clip(excess(spec, loop, wz, problem.constants), -HUGE, HUGE)

    def negated(z: np.ndarray) -> tuple[float, np.ndarray]:
        z = np.clip(z, lb, ub)
        up, dn = np.minimum(z + STEP, ub), np.maximum(z - STEP, lb)
        pts = np.tile(z, (2 * n + 1, 1))
        pts[1 + np.arange(n), np.arange(n)] = up
        pts[1 + n + np.arange(n), np.arange(n)] = dn
        v = excess_at(pts)
        width = up - dn
        grad = np.divide(v[1 : n + 1] - v[n + 1 :], width, out=np.zeros(n), where=width > 0)
        return -float(v[0]), -grad

    v0 = float(excess_at(z0[None])[0])
    res = minimize(negated, z0, jac=True, method="SLSQP", bounds=list(zip(lb, ub)),
                   options={"maxiter": MAX_ITER, "ftol": 1e-13})
    z, v = (np.clip(res.x, lb, ub), -float(res.fun)) if -res.fun > v0 else (z0, v0)
    params = {k: float(a[0]) for k, a in b.values(z[None, :-1]).items()}
    return BoxPoint(b.model, params, float(np.clip(np.exp(z[-1]), lo, hi)), v)


def _distinct(points: Sequence[BoxPoint], frequency: bool = True) -> list[BoxPoint]:
    """Worst first, one of each plant (and frequency) to 6 significant digits."""
    seen, out = set(), []
    for p in sorted(points, key=lambda q: -q.excess):
        key = (p.model, *(f"{v:.6g}" for v in p.parameters.values()), f"{p.frequency:.6g}" if frequency else "")
        if key not in seen:
            seen.add(key)
            out.append(p)
    return out
