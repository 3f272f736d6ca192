"""The worst point of each spec over the whole parameter box, not only over its grid.

The check family is a grid of the parameter box, and a resonance or a crossover can peak at a
parameter value between grid points. For each spec and each plant model, bounded local searches
(:mod:`qftopt.verify.ascent`, all starts at once) maximise the spec's excess (:func:`qftopt.qft.specs.violation`) over the parameters that the
model uses and log frequency, inside the parameter box and the spec's band (within the range of the
frequency grid). The searches start from every local maximum of the model's excess over the grid
(:mod:`qftopt.verify.starts`: neighbourhoods of the box x regions of frequency), from the local maxima on
each face of the box and at each band edge (searched on that face), and from the best few of a seeded
Latin hypercube of interior plants (McKay, Beckman and Conover, Technometrics 21, 1979), screened on the frequency
grid first. Every candidate is evaluated
through the problem's expression trees and :mod:`qftopt.qft.specs`, the code that evaluates the grid
(:func:`scan`): no formula is typed twice.

Coordinates: a parameter with min < max maps to u in [0, 1], linearly or logarithmically as its
``spacing`` says, and frequency is t = ln w. Gradients are central differences (one-sided on the faces
of the box), the 2 d + 1 points of every start's gradient in one vectorised call.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..problem import expr as ex
from ..problem.model import Parameter, Problem, Spec
from ..qft import dense, sampling
from ..qft import specs as sp
from ..qft.dense import excess
from ..qft.family import PlantFamily, build
from . import starts as st
from .ascent import ascend

MAX_STARTS = 24  # searches per spec and model from the local maxima of the grid, the largest first
FACE_STARTS = 2  # searches per spec, model and face (of the box, or a band edge) from its local maxima
INTERIOR = 8  # interior plants per model: each parameter's range has one of them in each eighth
INTERIOR_STARTS = 2  # searches per spec and model from the best of them
SEED = 0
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
    # from the trees: at a few hundred points a call, forming coefficients and their roots would cost more
    for k, model in enumerate(family.problem.plants):
        sel = np.nonzero(family.model == k)[0]
        if sel.size:
            env = family.env(sel, column=False)
            P[sel] = ex.freqresp(model.tf, w[sel], env)
            if with_disturbance:
                Pd[sel] = ex.freqresp(model.disturbance, w[sel], env)
    return sp.Loop(P=P, G=responses.controller(w), F=responses.prefilter(w),
                   H=family.problem.sensor_response(w), Pd=Pd)


@dataclass(frozen=True)
class Scan:
    """Every spec over a family on a frequency grid, reduced per frequency region (:func:`qftopt.verify.starts.regions`).

    max, arg : (n_specs, n_plants, n_regions), each plant's largest excess in each region (-inf outside the
        spec's band) and its index into ``w``.
    """

    w: np.ndarray
    regions: np.ndarray
    max: np.ndarray
    arg: np.ndarray

    @property
    def row_max(self) -> np.ndarray:
        """(n_specs, n_plants): each plant's largest excess."""
        return self.max.max(axis=2, initial=-np.inf)

    @property
    def row_arg(self) -> np.ndarray:
        """(n_specs, n_plants): the index into ``w`` of each plant's largest excess."""
        q = np.argmax(self.max, axis=2)
        return np.take_along_axis(self.arg, q[..., None], 2)[..., 0]


def scan(problem: Problem, family: PlantFamily, responses: Responses, w: np.ndarray,
         progress=None, store: dense.Responses | None = None) -> Scan:
    """Every spec over every plant of ``family`` at every frequency ``w`` (rad/s): :func:`qftopt.qft.dense.spec_rows`
    with the design's G and F, per frequency region; ``store`` holds the family's responses at ``w`` when they
    were kept."""
    w = np.asarray(w, dtype=float)
    q = st.regions(problem, w)
    mx, arg = dense.spec_rows(problem, family, w, responses.controller(w), responses.prefilter(w), store=store,
                              progress=progress, regions=q)
    return Scan(w, q, mx, arg)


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
    plants : the distinct plants among the end points, and the interior plants: the plants whose closed-loop
        poles the certificate takes in addition to the grid's.
    searches : the number of local searches.
    seconds : wall time.
    skipped : local maxima of the grid left without a search (beyond MAX_STARTS or FACE_STARTS per model and
        face, the smallest first).
    """

    maxima: list[list[BoxPoint]]
    plants: PlantFamily
    searches: int
    seconds: float
    skipped: int = 0


def search(problem: Problem, responses: Responses, family: PlantFamily, grid: Scan,
           extra: Sequence[BoxPoint | None] = ()) -> BoxSearch:
    """Maximise every spec's excess over each model's parameter box and the spec's band within the grid's range.

    Parameters
    ----------
    family, grid : the grid plants and :func:`scan` of them (on an increasing frequency grid, rad/s).
    extra : per spec, one more start (e.g. the grid's worst point refined in frequency), or None.

    Deterministic: the interior plants are seeded (SEED) and the searches run in a fixed order.
    """
    t0 = time.perf_counter()
    w = grid.w
    boxes = [_Box.of(problem, m) for m in range(len(problem.plants))]
    interior = join(problem, [b.family(problem, latin_hypercube(b.dim, INTERIOR, SEED)) for b in boxes if b.dim])
    s_grid = scan(problem, interior, responses, w)
    s_max, s_arg = s_grid.row_max, s_grid.row_arg
    maxima, ends, left = [], [], 0
    near = _neighbours(problem, boxes, family)
    for k, spec in enumerate(problem.specs):
        lo, hi = max(spec.min_frequency, w[0]), min(spec.max_frequency, w[-1])
        found = []
        for b in boxes if lo <= hi else ():
            starts, skipped = _local_starts(b, near[b.model], grid, k, spec, lo, hi)
            left += skipped
            starts.append((_grid_starts(b, interior, w, s_max[k], s_arg[k], INTERIOR_STARTS), None))
            if k < len(extra) and extra[k] is not None and extra[k].model == b.model:
                z = np.append(b.coords(extra[k].parameters, 1)[0], np.log(extra[k].frequency))
                starts.append((z[None], None))
            found += _searches(problem, spec, b, responses, starts, lo, hi)
        ends += found
        maxima.append(_distinct(found))
    searches, ends = len(ends), _distinct(ends, frequency=False)
    plants = join(problem, [family_of(problem, ends), interior])
    return BoxSearch(maxima, plants, searches, time.perf_counter() - t0, left)


def box_worst(problem: Problem, design, family: PlantFamily | None = None, frequencies: np.ndarray | None = None,
              store: dense.Responses | None = None, threshold: float = 0.0) -> list[list[BoxPoint]]:
    """Per spec, the points of the parameter box where its excess exceeds ``threshold``, worst first.

    The points are the distinct local maxima that :func:`search` finds, in (parameters, frequency).

    Parameters
    ----------
    problem : the problem; its specs, plant models and parameter box.
    design : a :class:`qftopt.lti.design.Design`, or ``(G, F)``, callables of w (rad/s, array) returning the complex
        G(jw) and F(jw) of that shape, e.g. ``(lambda w: layout.controller.evaluate(x, 1j * w), ...)``.
    family : the grid plants whose local maxima start the searches (default: the check family).
    frequencies : rad/s, increasing: the grid of the starts, whose range bounds the search (default: the check grid).
    store : the responses of ``family`` at ``frequencies`` when they were kept (e.g. the exchange loop's screen).
    threshold : the excess above which a point is returned (0: the violations).

    Returns
    -------
    One list per spec, in ``problem.specs`` order, of :class:`BoxPoint` (model index into ``problem.plants``,
    the model's parameters by name, frequency in rad/s, excess).
    """
    responses = Responses.of(design, problem)
    family = family or build(problem, problem.grid.check_parameter_points)
    w = np.asarray(problem.grid.check if frequencies is None else frequencies, dtype=float)
    found = search(problem, responses, family, scan(problem, family, responses, w, store=store))
    return [[p for p in points if p.excess > threshold] for points in found.maxima]


def climb(problem: Problem, responses: Responses, k: int, model: int, parameters: Mapping[str, float],
          frequency: float) -> tuple[float, BoxPoint]:
    """From a point of the box (e.g. a counterexample of the interval proof): spec ``k``'s excess there, and the
    local maximum that one search from it reaches, over the model's box and the spec's band within the check
    grid's range widened to the point's frequency (rad/s)."""
    spec, b, w = problem.specs[k], _Box.of(problem, model), problem.grid.check
    lo = max(spec.min_frequency, min(frequency, w[0]))
    hi = min(spec.max_frequency, max(frequency, w[-1]))
    z0 = np.append(b.coords({n: np.array([v]) for n, v in parameters.items()}, 1)[0], np.log(frequency))
    with np.errstate(all="ignore"):
        start = _excess_at(problem, spec, b, responses, z0[None], lo, hi, clip=False)[0]
    (top,) = _searches(problem, spec, b, responses, [(z0[None], None)], lo, hi)
    return float(start), top


def latin_hypercube(dim: int, n: int, seed: int) -> np.ndarray:
    """(n, dim) points of the unit cube, one in each of the n equal slices of every coordinate, at a uniform place
    inside it; the slices are matched across coordinates by independent random permutations (seeded)."""
    rng = np.random.default_rng(seed)
    return np.column_stack([(rng.permutation(n) + rng.uniform(size=n)) / n for _ in range(dim)]) if dim \
        else np.zeros((n, 0))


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


def _neighbours(problem: Problem, boxes: Sequence[_Box], family: PlantFamily) -> list[tuple[np.ndarray, ...]]:
    """Per model: its rows in ``family``, their unit coordinates and their neighbour table (:mod:`.starts`)."""
    out = []
    for b in boxes:
        rows = np.nonzero(family.model == b.model)[0]
        u = b.coords({name: v[rows] for name, v in family.values.items()}, rows.size)
        out.append((rows, u, st.neighbours(u, st.NEIGHBOUR * st.spacing(u))))
    return out


def _local_starts(b: _Box, near: tuple[np.ndarray, ...], grid: Scan, k: int, spec: Spec, lo: float,
                  hi: float) -> tuple[list[tuple[np.ndarray, int | None]], int]:
    """The starts of spec ``k`` on model ``b`` from the grid (:func:`qftopt.verify.starts.grid_starts`)."""
    rows, u, nb = near
    edges = list(zip(st.band_columns(spec, grid.w), (lo, hi)))
    return st.grid_starts(u, nb, grid.max[k, rows], grid.arg[k, rows], grid.w, grid.regions, edges,
                          MAX_STARTS, FACE_STARTS)


def _searches(problem: Problem, spec: Spec, b: _Box, responses: Responses,
              starts: list[tuple[np.ndarray, int | None]], lo: float, hi: float) -> list[BoxPoint]:
    """The local searches of ``spec``'s excess over (u, ln w) from ``starts`` ((z (m, dim + 1), the coordinate held
    on its face or None)), all at once (:func:`qftopt.verify.ascent.ascend`); each end is never worse than its start."""
    todo = [(z, fixed) for zs, fixed in starts for z in zs]
    if not todo:
        return []
    z0 = np.array([z for z, _ in todo])
    lb = np.tile(np.append(np.zeros(b.dim), np.log(lo)), (z0.shape[0], 1))
    ub = np.tile(np.append(np.ones(b.dim), np.log(hi)), (z0.shape[0], 1))
    z0 = np.clip(z0, lb, ub)
    for i, (_, fixed) in enumerate(todo):
        if fixed is not None:
            lb[i, fixed] = ub[i, fixed] = z0[i, fixed]
    with np.errstate(all="ignore"):
        z, value = ascend(lambda x: _excess_at(problem, spec, b, responses, x, lo, hi), z0, lb, ub)
    values = b.values(z[:, :-1])
    w = np.clip(np.exp(z[:, -1]), lo, hi)
    return [BoxPoint(b.model, {k: float(a[i]) for k, a in values.items()}, float(w[i]), float(value[i]))
            for i in range(z.shape[0])]


def _excess_at(problem: Problem, spec: Spec, b: _Box, responses: Responses, z: np.ndarray, lo: float, hi: float,
               clip: bool = True) -> np.ndarray:
    """The excess at points z (m, dim + 1) of (u, ln w), with w held in [lo, hi]; clipped to +-HUGE (``clip``) so
    that a search's arithmetic stays finite."""
    wz = np.clip(np.exp(z[:, -1]), lo, hi)  # exp(ln lo) may round below lo, out of the band
    loop = pair_loop(b.family(problem, z[:, :-1]), responses, wz, spec.kind == "disturbance")
    v = excess(spec, loop, wz, problem.constants)
    return np.clip(v, -HUGE, HUGE) if clip else v


def _distinct(points: Sequence[BoxPoint], frequency: bool = True) -> list[BoxPoint]:
    """Worst first, one of each plant (and frequency) to 6 significant digits."""
    seen, out = set(), []
    for p in sorted(points, key=lambda q: -q.excess):
        key = (p.model, *(f"{v:.6g}" for v in p.parameters.values()), f"{p.frequency:.6g}" if frequency else "")
        if key not in seen:
            seen.add(key)
            out.append(p)
    return out
