"""Dense screening inside the exchange loop, and the data of working pairs.

The screen caches the plant responses of the check family on the check grid
once, then evaluates every spec for a candidate design with
:func:`qftopt.qft.specs.closed_loop` and :func:`qftopt.qft.specs.violation`. It is the
exchange loop's guide, not its proof: the final design is certified by
:func:`qftopt.verify.sampled.certify`, which recomputes everything.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..lti.tf import TF
from ..problem import expr as ex
from ..problem.model import Problem, Spec
from ..qft import dense
from ..qft import specs as sp
from ..qft.family import NotRational, PlantFamily, closed_loop_poles
from ..verify.boxsearch import join
from . import nyquist
from .frequencies import subset
from .nlp import DATA_ROWS, Row
from .structure import Layout

CHUNK = dense.CHUNK
FOCUS_ROWS = 32  # rows per spec that a focused screen keeps from the last full screen
FOCUS_DECADES = 0.1  # the frequencies either side of each kept row's worst one that a focused screen keeps


@dataclasses.dataclass(frozen=True)
class Region:
    """A part of the screen: rows of the family and indices into the screen's frequencies, both sorted."""

    rows: np.ndarray
    columns: np.ndarray


class RowWorst:
    """The worst excess of each row and its frequency index: all the exchange loop needs of a dense screen."""

    def __init__(self, max_: np.ndarray, arg: np.ndarray):
        self.max, self.arg = max_, arg

    @property
    def worst(self) -> float:
        return float(self.max.max())

    @property
    def where(self) -> tuple[int, int]:
        i = int(np.argmax(self.max))
        return i, int(self.arg[i])


def pair_response(family: PlantFamily, rows: np.ndarray, w: np.ndarray, which: str = "tf") -> np.ndarray:
    """Responses at pairs: element i is plant ``rows[i]`` at frequency ``w[i]``; shape (n_pairs,)."""
    out = np.empty(rows.size, dtype=complex)
    for k, model in enumerate(family.problem.plants):
        sel = np.nonzero(family.model[rows] == k)[0]
        if sel.size:
            e = model.tf if which == "tf" else model.disturbance
            out[sel] = ex.freqresp(e, w[sel], family.env(rows[sel], column=False))
    return out


def spec_bounds_log2(problem: Problem, spec: Spec, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(c_upper, c_lower) of the NLP data: log|bound|^2 (or log|T_U|^2, log|T_L|^2) at ``w``."""
    if spec.kind == "tracking":
        up, lo = sp.tracking_bounds(spec, w, problem.constants)
        return 2 * np.log(up), 2 * np.log(lo)
    b = sp.bound_magnitude(spec, w, problem.constants)
    return 2 * np.log(b), np.zeros_like(w)


def block_data(problem: Problem, family: PlantFamily, spec: Spec | None, kind: str,
               rows: np.ndarray, w: np.ndarray, phase: np.ndarray | None = None) -> np.ndarray:
    """The (DATA_ROWS, n_pairs) matrix of :mod:`qftopt.synth.nlp` for pairs (rows[i], w[i]).

    ``phase`` is the unwrapped phase of P H at the pairs (only the Nyquist condition needs it).
    """
    d = np.zeros((DATA_ROWS, rows.size))
    P = pair_response(family, rows, w)
    bad = ~np.isfinite(P)
    if np.any(bad):  # a pole on the imaginary axis at a working frequency: evaluate just beside it
        w = np.where(bad, w * (1 + 1e-6), w)
        P = pair_response(family, rows, w)
    H = problem.sensor_response(w)
    d[Row.W], d[Row.P_RE], d[Row.P_IM], d[Row.H_RE], d[Row.H_IM] = w, P.real, P.imag, H.real, H.imag
    if phase is not None:
        d[Row.PHASE] = phase
    if kind == "disturbance":
        Pd = pair_response(family, rows, w, "disturbance")
        d[Row.PD_RE], d[Row.PD_IM] = Pd.real, Pd.imag
    if spec is not None:
        d[Row.UPPER], d[Row.LOWER] = spec_bounds_log2(problem, spec, w)
    return d


class Screen:
    """Every spec over the whole check family and check grid, for designs given as NLP vectors."""

    def __init__(self, problem: Problem, family: PlantFamily, w: np.ndarray):
        self.problem, self.family, self.w = problem, family, np.asarray(w, dtype=float)
        self.store = dense.Responses.of(family, self.w)  # P, Pd and H on the screen grid, kept for every design
        self.phase_ph = self._phase(self.P)  # continuous along frequency
        self.log_ph2 = self._log_ph2(self.P)  # log |P H|^2: the Nyquist condition's design-independent part

    def _phase(self, P: np.ndarray) -> np.ndarray:
        """The unwrapped phase of P H along frequency, in blocks of rows (the temporaries of unwrap on the whole
        family would take several times the store's memory): :func:`numpy.unwrap`'s rule, each step between
        neighbouring frequencies brought within pi, with a third of its temporaries (half its time)."""
        out = np.empty((P.shape[0] + dense.SPARE_ROWS, P.shape[1]))[: P.shape[0]]  # room to extend
        for start in range(0, P.shape[0], CHUNK):
            ph = np.angle(P[start : start + CHUNK] * self.H)
            step = np.diff(ph, axis=1)
            step -= (2 * np.pi) * np.rint(step / (2 * np.pi))
            block = out[start : start + CHUNK]
            block[:, 0] = ph[:, 0]
            np.cumsum(step, axis=1, out=block[:, 1:])
            block[:, 1:] += ph[:, :1]
        return out

    def _log_ph2(self, P: np.ndarray) -> np.ndarray:
        """log |P H|^2 (the leading rows of an array with room to extend)."""
        out = np.empty((P.shape[0] + dense.SPARE_ROWS, P.shape[1]))[: P.shape[0]]
        for start in range(0, P.shape[0], CHUNK):
            ph = P[start : start + CHUNK] * self.H
            with np.errstate(divide="ignore"):
                np.log(ph.real**2 + ph.imag**2, out=out[start : start + CHUNK])
        return out

    P = property(lambda self: self.store.P)
    Pd = property(lambda self: self.store.Pd)
    H = property(lambda self: self.store.H)

    def add_plants(self, new: PlantFamily) -> np.ndarray:
        """Append plants (points of the parameter box between grid points) to the screened family; their rows.

        Later screens and working sets treat them like grid plants.
        """
        rows = np.arange(self.family.size, self.family.size + new.size)
        self.family = dataclasses.replace(join(self.problem, [self.family, new]), nominal=self.family.nominal)
        self.store.append(new, self.family)
        self.phase_ph = dense.extend(self.phase_ph, self._phase(self.P[rows]))
        self.log_ph2 = dense.extend(self.log_ph2, self._log_ph2(self.P[rows]))
        return rows

    def truncate(self, size: int) -> None:
        """Drop the plants added after the first ``size`` rows (so that every start sees the same screen)."""
        self.family = dataclasses.replace(subset(self.family, np.arange(size)), nominal=self.family.nominal)
        self.store.truncate(size, self.family)
        self.phase_ph = self.phase_ph[:size]
        self.log_ph2 = self.log_ph2[:size]

    def check_grid(self, w: np.ndarray, size: int) -> dense.Responses:
        """The stored responses of the first ``size`` plants on the check grid ``w`` (a sub-grid of the screen's),
        for the certificate: no plant is evaluated twice."""
        return self.store.columns(w, size)

    def pair_phase(self, rows: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Unwrapped phase of P H at pairs: the nearest grid phase plus the principal-value step to w."""
        j = np.clip(np.searchsorted(self.w, w), 0, self.w.size - 1)
        P = pair_response(self.family, rows, w)
        H = self.problem.sensor_response(w)
        return self.phase_ph[rows, j] + np.angle(P * H / (self.P[rows, j] * self.H[j]))

    def nyquist_excess(self, layout: Layout, x: np.ndarray, region: Region | None = None) -> RowWorst:
        """The Nyquist condition of :mod:`.nyquist` on every row and grid frequency (or on ``region`` only: the
        rows outside it get -inf).

        Only points with log|L|^2 above the lowest limit can fail; the others get -inf.
        """
        rows, cols = self._region(region)
        w = self.w[cols]
        with np.errstate(divide="ignore"):
            log_g2 = np.broadcast_to(np.log(np.abs(layout.controller.evaluate(x, 1j * w)) ** 2), w.shape)
        g_phase = np.broadcast_to(layout.controller.phase(x, w) + np.pi, w.shape)  # per frequency (a constant G: 0)
        mx, arg = np.empty(rows.size), np.empty(rows.size, dtype=int)
        for start in range(0, rows.size, CHUNK):  # blocks of rows stay in cache
            sl = slice(start, start + CHUNK)
            sel = rows[sl] if region is not None else sl
            l2, ph = (self.log_ph2[sel], self.phase_ph[sel]) if region is None else (self.log_ph2[sel][:, cols],
                                                                                     self.phase_ph[sel][:, cols])
            with np.errstate(invalid="ignore"):
                log_l2 = l2 + log_g2  # log |L|^2 without a complex product or a logarithm per point
            out = np.full(log_l2.shape, -np.inf)
            near = log_l2 > -nyquist.G0
            out[near] = nyquist.excess(log_l2[near], np.broadcast_to(g_phase, ph.shape)[near] + ph[near])
            mx[sl], arg[sl] = out.max(axis=1), np.argmax(out, axis=1)
        return self._worst(region, [mx], [arg])[0]

    def loop(self, layout: Layout, x: np.ndarray, rows=slice(None)) -> sp.Loop:
        s = 1j * self.w
        return sp.Loop(P=self.P[rows], G=layout.controller.evaluate(x, s), F=layout.prefilter.evaluate(x, s),
                       H=self.H, Pd=None if self.Pd is None else self.Pd[rows])

    def excess(self, layout: Layout, x: np.ndarray, region: Region | None = None) -> list[RowWorst]:
        """Per spec, the worst violation (:func:`qftopt.qft.specs.violation`) of each row and where it is; with a
        ``region`` (:meth:`focus`) only over its rows and frequencies, the other rows getting -inf."""
        rows, cols = self._region(region)
        w = self.w[cols]
        s = 1j * w
        store = self.store if region is None else self.store.columns(w)
        mx, arg = dense.spec_rows(self.problem, self.family, w, layout.controller.evaluate(x, s),
                                  layout.prefilter.evaluate(x, s), store=store, rows=None if region is None else rows)
        return self._worst(region, mx, arg)

    def focus(self, worst: list[RowWorst], rows: int = FOCUS_ROWS, decades: float = FOCUS_DECADES) -> Region:
        """Where a screen of a design near the last one should look: for each of ``worst`` (a full screen's
        :meth:`excess` and :meth:`nyquist_excess`), its ``rows`` rows of largest excess, violating or closest
        to it, and the nominal plants; at the grid frequencies within ``decades`` of each kept row's worst one,
        and every spec's band edges. A screen of the region is a guide: only a full one shows that a design
        passes (the worst point can move anywhere in a round)."""
        keep = [self.family.nominal_rows]
        cols = np.zeros(self.w.size, dtype=bool)
        lw = np.log10(self.w)
        for e in worst:
            top = np.argsort(e.max, kind="stable")[::-1][:rows]
            top = top[np.isfinite(e.max[top])]
            keep.append(top)
            for c in np.unique(lw[e.arg[top]]):
                cols[np.searchsorted(lw, c - decades) : np.searchsorted(lw, c + decades, side="right")] = True
        edges = np.searchsorted(self.w, [f for spec in self.problem.specs
                                         for f in (spec.min_frequency, spec.max_frequency)])
        cols[np.clip(np.concatenate([edges - 1, edges]), 0, self.w.size - 1)] = True
        return Region(np.unique(np.concatenate(keep)).astype(int), np.nonzero(cols)[0])

    def _region(self, region: Region | None) -> tuple[np.ndarray, np.ndarray]:
        if region is None:
            return np.arange(self.family.size), np.arange(self.w.size)
        return region.rows, region.columns

    def _worst(self, region: Region | None, mx, arg) -> list[RowWorst]:
        """RowWorst of every row of the family from a region's rows (-inf elsewhere), frequencies as grid indices."""
        if region is None:
            return [RowWorst(m, a) for m, a in zip(mx, arg)]
        out = []
        for m, a in zip(mx, arg):
            full_m, full_a = np.full(self.family.size, -np.inf), np.zeros(self.family.size, dtype=int)
            full_m[region.rows], full_a[region.rows] = m, region.columns[a]
            out.append(RowWorst(full_m, full_a))
        return out

    def noise_peak(self, layout: Layout, x: np.ndarray) -> tuple[float, int, int]:
        """max |G H/(1+L)| over the family and grid, with its (row, frequency index)."""
        s = 1j * self.w

        def peak(loop):
            v = np.abs(sp.closed_loop("noise_effort", loop))
            return v.max(axis=1), np.argmax(v, axis=1)

        mx, arg = dense.reduce_rows(self.family, self.w, layout.controller.evaluate(x, s),
                                    layout.prefilter.evaluate(x, s), peak, store=self.store)
        i = int(np.argmax(mx))
        return float(mx[i]), i, int(arg[i])

    def max_real_part(self, controller: TF, rows: np.ndarray | None = None) -> np.ndarray:
        """Largest closed-loop real part for each row. With a pure delay there are no poles to list: the
        certificate's argument-principle count (:mod:`qftopt.verify.delay`) gives -inf for a stable row
        and +inf for a row with a root at Re s > -min_decay or whose count is not proven."""
        try:
            poles = closed_loop_poles(self.family, controller, rows)
        except NotRational:
            from ..verify.delay import delay_max_real_part

            return delay_max_real_part(self.family, controller, self.problem.grid.min_decay, rows)
        return np.nanmax(poles.real, axis=1)
