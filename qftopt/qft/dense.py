"""One dense evaluator: every spec over a plant family on a frequency grid, in blocks of rows.

The synthesis screen, the certificate (:mod:`qftopt.verify.sampled`), the box search's interior plants and
the design metrics all ask the same question of a design: for each spec and each plant, its largest
excess (:func:`qftopt.qft.specs.violation`) over the grid and where. :func:`spec_rows` answers it in one
pass per block of CHUNK plants, with G, F and H evaluated once per call: the closed-loop functions of
every spec share one :class:`qftopt.qft.specs.Loop` (L and S computed once per block).

The plant responses come either from a :class:`Responses` store (computed once per family and grid
and kept: the screen evaluates many designs on one family, and the certificate of the solve's winner
reads the screen's store on the check grid) or, for a family too large to keep (10^5 plants x 4000
frequencies is 6 GB of complex numbers), block by block from the expression trees.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from . import specs as sp
from .family import PlantFamily

CHUNK = 128  # plants per block: a block's complex temporaries (CHUNK x 4000 x 16 B = 8 MB) stay near the cache
# rows kept free below a store's responses for the plants the exchange loop appends (the box search's, the proof's
# counterexamples: tens per solve). Without them each append copied the whole array while the certificate's view
# kept the old one alive: the pump's margin continuation held 2 x 190 MB of responses and phases
SPARE_ROWS = 256


def extend(a: np.ndarray, new: np.ndarray) -> np.ndarray:
    """``a`` with the rows ``new`` appended: written in place into the spare rows of the array whose leading rows
    ``a`` is, when they fit and ``a`` is writeable, else copied with SPARE_ROWS rows to spare. A view of that array's leading rows that
    is longer than ``a`` (taken before ``a`` was cut shorter) sees the new rows: a store is cut back only to a size
    no view outlives (:meth:`Responses.truncate`)."""
    n, m = a.shape[0], new.shape[0]
    base = a.base
    if (a.flags.writeable and isinstance(base, np.ndarray) and base.flags.c_contiguous and base.dtype == a.dtype
            and base.shape[1:] == a.shape[1:] and base.shape[0] >= n + m
            and base.__array_interface__["data"][0] == a.__array_interface__["data"][0]):
        base[n : n + m] = new
        return base[: n + m]
    out = np.empty((n + m + SPARE_ROWS, *a.shape[1:]), dtype=a.dtype)
    out[:n], out[n : n + m] = a, new
    return out[: n + m]


@dataclasses.dataclass
class Responses:
    """P (and Pd) of every plant of ``family`` at the frequencies ``w``, and H there; computed once, kept."""

    family: PlantFamily
    w: np.ndarray
    P: np.ndarray  # (n_plants, n_freq) complex
    H: np.ndarray  # (n_freq,)
    Pd: np.ndarray | None = None  # the disturbance paths, when a spec needs them
    cols: np.ndarray | None = None  # P's columns at ``w`` when P holds a finer grid (a view of another store)

    @classmethod
    def of(cls, family: PlantFamily, w: np.ndarray, disturbance: bool | None = None) -> Responses:
        """Evaluate the family at ``w`` (rad/s); ``disturbance`` defaults to whether a spec needs Pd."""
        w = np.asarray(w, dtype=float)
        problem = family.problem
        if disturbance is None:
            disturbance = needs_disturbance(problem)
        return cls(family, w, family.response(w, spare=SPARE_ROWS), problem.sensor_response(w),
                   family.response(w, "disturbance", spare=SPARE_ROWS) if disturbance else None)

    def block(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """P and Pd of plants ``rows`` at ``w``: (n_rows, n_freq) each."""
        if self.cols is None:
            return self.P[rows], None if self.Pd is None else self.Pd[rows]
        return self.P[rows][:, self.cols], None if self.Pd is None else self.Pd[rows][:, self.cols]

    def columns(self, w: np.ndarray, size: int | None = None) -> Responses:
        """The store on a sub-grid ``w`` of ``self.w`` (every frequency must be one of ``self.w``), for the first
        ``size`` plants: a view that picks the columns block by block, no copy and no evaluation."""
        w = np.asarray(w, dtype=float)
        j = np.searchsorted(self.w, w)
        if np.any(j >= self.w.size) or not np.array_equal(self.w[np.minimum(j, self.w.size - 1)], w):
            raise ValueError("columns: w is not a sub-grid of the stored frequencies")
        n = self.P.shape[0] if size is None else size
        family = self.family if n == self.family.size else _first(self.family, n)
        cols = j if self.cols is None else self.cols[j]
        P, Pd = self.P[:n], None if self.Pd is None else self.Pd[:n]
        for a in (P, Pd) if Pd is not None else (P,):
            a.flags.writeable = False  # a view: appending to it must not write into this store's rows (:func:`extend`)
        return Responses(family, w, P, self.H[j], Pd, cols)

    def append(self, new: PlantFamily, family: PlantFamily) -> None:
        """Add the responses of the plants ``new``; ``family`` is the joined family (old rows first).

        The rows go into the spare rows below P (:func:`extend`): views made by :meth:`columns` before keep
        their own rows."""
        self.P = extend(self.P, new.response(self.w))
        if self.Pd is not None:
            self.Pd = extend(self.Pd, new.response(self.w, "disturbance"))
        self.family = family

    def truncate(self, size: int, family: PlantFamily) -> None:
        """Keep the first ``size`` plants (``family``); their rows stay in place, the rows after them are spare
        again, so ``size`` is never below that of a view still in use that was made by :meth:`columns`."""
        self.P = self.P[:size]
        self.Pd = None if self.Pd is None else self.Pd[:size]
        self.family = family


def _first(family: PlantFamily, n: int) -> PlantFamily:
    return dataclasses.replace(family, model=family.model[:n], values={k: v[:n] for k, v in family.values.items()})


def needs_disturbance(problem) -> bool:
    return any(s.kind == "disturbance" for s in problem.specs)


def excess(spec, loop: sp.Loop, w: np.ndarray, constants) -> np.ndarray:
    """:func:`qftopt.qft.specs.violation` of ``spec`` on ``loop``, where a nan (a pole on the axis) becomes +inf."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        v = sp.violation(spec, sp.closed_loop(spec.kind, loop), w, constants)
    return np.where(np.isnan(v), np.inf, v)


def spec_rows(problem, family: PlantFamily, w: np.ndarray, G: np.ndarray, F: np.ndarray,
              store: Responses | None = None, rows: np.ndarray | None = None,
              progress: Callable[[str], None] | None = None,
              regions: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Every spec over plants ``rows`` of ``family`` at every frequency ``w``, in blocks of CHUNK plants.

    Parameters
    ----------
    G, F : the controller's and the prefilter's responses at ``w``, shape (n_freq,).
    store : the family's responses at ``w`` (:class:`Responses`); without it each block is evaluated from the
        expression trees and dropped.
    rows : the plants to evaluate (default: all).
    regions : the first index into ``w`` of each of n_regions groups of consecutive frequencies (increasing
        from 0); the outputs then hold each plant's largest excess per group, shape (n_specs, n_rows, n_regions).

    Returns
    -------
    row_max : (n_specs, n_rows), each plant's largest excess (-inf where the spec's band misses ``w``).
    row_arg : (n_specs, n_rows) int, the index into ``w`` where it occurs.
    """
    w = np.asarray(w, dtype=float)
    rows = np.arange(family.size) if rows is None else np.asarray(rows, dtype=int)
    n_specs = len(problem.specs)
    shape = (n_specs, rows.size) if regions is None else (n_specs, rows.size, len(regions))
    row_max = np.full(shape, -np.inf)
    row_arg = np.zeros(shape, dtype=int)
    if store is not None and not (store.w is w or np.array_equal(store.w, w)):
        raise ValueError("spec_rows: the store holds another frequency grid")
    H = problem.sensor_response(w) if store is None else store.H
    pd = needs_disturbance(problem)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        bounds = [sp.spec_bounds(spec, w, problem.constants) for spec in problem.specs]  # once, not per block
    for start in range(0, rows.size, CHUNK):
        sel = rows[start : start + CHUNK]
        if store is not None:
            P, Pd = store.block(sel)
        else:
            P, Pd = family.response(w, "tf", sel), family.response(w, "disturbance", sel) if pd else None
        loop = sp.Loop(P=P, G=G, F=F, H=H, Pd=Pd)
        for k, spec in enumerate(problem.specs):
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                value = sp.closed_loop(spec.kind, loop)
            row_max[k, start : start + sel.size], row_arg[k, start : start + sel.size] = sp.worst_violation(
                spec, value, w, problem.constants, regions, bounds[k])
        if progress:
            progress(f"checked {start + sel.size}/{rows.size} plants")
    return row_max, row_arg


def reduce_rows(family: PlantFamily, w: np.ndarray, G: np.ndarray, F: np.ndarray, fn,
                store: Responses | None = None) -> list[np.ndarray]:
    """``fn(loop) -> tuple of (n_block, ...) arrays`` over blocks of CHUNK plants, concatenated per output.

    For per-plant figures that are not specs (the crossover, the noise peak): never more than one block of
    (CHUNK, n_freq) temporaries at a time.
    """
    problem = family.problem
    H = problem.sensor_response(w) if store is None else store.H
    parts = []
    for start in range(0, family.size, CHUNK):
        sel = np.arange(start, min(family.size, start + CHUNK))
        P = family.response(w, "tf", sel) if store is None else store.block(sel)[0]
        with np.errstate(all="ignore"):
            parts.append(fn(sp.Loop(P=P, G=G, F=F, H=H)))
    return [np.concatenate(p) for p in zip(*parts)]
