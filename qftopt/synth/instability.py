"""Closed-loop instability of whole boxes of controllers, by zero exclusion, for the lower bound's relaxation.

A box here is a box of shapes (:mod:`.shapebox`) times an interval of the objective's log gain c. For a plant
P of the family, the characteristic polynomial d_G d_P d_H + c n_G1 n_P n_H has coefficients continuous in the
box, which is connected; if 1 + L(jw) = 1 + c G1(jw) P(jw) H(jw) is nowhere 0 for 0 <= w <= infinity and for
no controller of the box (the degree is then constant too: the limit at w = infinity is excluded as well), no
root crosses the imaginary axis inside the box, and every controller of the box has as many right-half-plane
closed-loop roots as its centre. So when the centre's closed loop with P has a root right of the axis (its
poles, computed in floating point as the certificate computes them), no controller of the box is stable with
P, and none of them can be certified: the box leaves the relaxation.

1 + L is excluded from 0 on a frequency cell when the enclosure of L there misses -1: its log-magnitude
interval misses 0, or its phase interval holds no odd multiple of pi. The shape's enclosure over the box and
the cell is :func:`.shapebox.enclose`; the plant's over the cell comes from the interval backend of the
expression trees (:mod:`qftopt.verify.interval`, the mean-value form in t = w, and t = 1/w for the cell that
reaches infinity). Cells where the test fails are halved, up to DEPTH times; a cell that still fails leaves
the box undecided (kept). Plants whose expressions the interval backend cannot enclose (a delay), or whose
poles cannot be computed, are not used.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from ..problem import expr as ex
from ..problem.model import Problem
from ..qft import family as fam
from ..verify import forms
from ..verify import interval as iv
from ..verify import laurent as lr
from . import shapebox as sb
from .frequencies import subset

PER_DECADE = 10  # cells per decade of the check band, before halving
DEPTH = 10  # halvings of a cell that fails the test
MAX_CELLS = 512  # failing cells per (box, plant) test at one depth; more leaves the box undecided
SHRINK = 0.7  # a halving must shrink the failing cells' width (decades) by this factor, or the test gives up
PREFETCH = 3  # levels of halvings of a new cell enclosed with it (8 times the cells, at about the same cost)
SPLIT_AT_ZERO = 1.0 / 16  # [0, b] halves at b/16, [a, inf] at 16 a
UNSTABLE = 1e-9  # a root counts as right of the axis when Re p > UNSTABLE (1 + |p|), left below -UNSTABLE (1 + |p|)


def _arg_range(re, im) -> tuple[np.ndarray, np.ndarray]:
    """Range of arg z over complex rectangles (re, im intervals; im None for real); (-inf, inf) where one holds 0."""
    im = (np.zeros_like(re[0]), np.zeros_like(re[0])) if im is None else im
    has0 = (re[0] <= 0) & (re[1] >= 0) & (im[0] <= 0) & (im[1] >= 0)
    with np.errstate(invalid="ignore"):
        centre = np.angle(0.5 * (re[0] + re[1]) + 0.5j * (im[0] + im[1]))
        rot = np.exp(-1j * centre)
        rel = np.stack([np.angle((a + 1j * b) * rot) for a in re for b in im])
        lo, hi = centre + np.min(rel, axis=0) - 1e-12, centre + np.max(rel, axis=0) + 1e-12
    bad = has0 | ~np.isfinite(lo) | ~np.isfinite(hi)
    return np.where(bad, -np.inf, lo), np.where(bad, np.inf, hi)


def _real_range(box: iv.Dual, centre: iv.Dual, radius: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bound of a real function: the natural enclosure intersected with the mean-value form."""
    upper = forms.mean_value_upper(box, centre, radius)
    lower = box.v.re[0]
    if box.g is not None:
        slope = np.maximum(np.abs(box.g.re[0]), np.abs(box.g.re[1]))
        with np.errstate(invalid="ignore", over="ignore"):
            mv = iv._dn(centre.v.re[0] - iv._up(np.sum(iv._up(slope * radius), axis=0)) * (1 + 1e-12))
        lower = np.maximum(lower, np.where(np.isnan(mv), -np.inf, mv))
    return lower, upper


class PlantCells:
    """Enclosures of one plant's loop P(jw) H(jw) (without the controller) over frequency cells, cached."""

    def __init__(self, problem: Problem, model: int, values: dict[str, float]):
        self.problem, self.model, self.values = problem, model, values
        self.cache: dict[tuple[float, float], tuple[float, float, float, float]] = {}

    def _lau(self, form: str, lo: np.ndarray, hi: np.ndarray, grad: bool):
        xs = iv.variables(lo[None], hi[None], grad)
        ctx = lr.Context(xs[0], cancel=False)
        s = lr.frequency(form, ctx)
        const = lambda v: lr.Lau.of(iv.Dual.lift(v), ctx)
        env = {k: const(v) for k, v in self.problem.constants.items()}
        env.update({k: const(v) for k, v in self.values.items()})
        ev = lambda e: ex.evaluate(e, s, env, exp=iv.no_exp, num=const)
        return ev(self.problem.plants[self.model].tf) * ev(self.problem.sensor)

    def _enclose(self, form: str, lo: np.ndarray, hi: np.ndarray):
        c = 0.5 * (lo + hi)
        r = np.maximum(iv._up(hi - c), iv._up(c - lo))[None]
        with np.errstate(all="ignore"):
            box, mid = self._lau(form, lo, hi, True), self._lau(form, c, c, False)
            m_lo, m_hi = _real_range(box.magnitude2(), mid.magnitude2(), r)
            phase = []
            for part in ("n", "d"):
                fb, fm = getattr(box, part), getattr(mid, part)
                if not fb:
                    phase.append((np.zeros_like(lo), np.zeros_like(lo)))
                    continue
                rect = forms.mean_value_complex(lr._prod(fb), lr._prod(fm), r)
                phase.append(_arg_range(rect.re, rect.im))
            lm_lo, lm_hi = 0.5 * np.log(np.maximum(m_lo, 0.0)), 0.5 * np.log(m_hi)
        (n_lo, n_hi), (d_lo, d_hi) = phase
        return n_lo - d_hi, n_hi - d_lo, lm_lo, lm_hi

    def cells(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(4, n_cells): phase lo, hi (rad) and log|P H| lo, hi over the cells [a, b] (b may be inf)."""
        keys = list(zip(a.tolist(), b.tolist()))
        new = [k for k in dict.fromkeys(keys) if k not in self.cache]
        if new:
            # a call costs the same for 10 cells as for 1000 (the tree walk): the halvings that zero exclusion may
            # ask next are enclosed in the same call
            na, nb = np.array([k[0] for k in new]), np.array([k[1] for k in new])
            ca, cb = na, nb
            for _ in range(PREFETCH):
                ca, cb = _split(ca, cb)
                na, nb = np.concatenate([na, ca]), np.concatenate([nb, cb])
            new = [k for k in dict.fromkeys(zip(na.tolist(), nb.tolist())) if k not in self.cache]
            na, nb = np.array([k[0] for k in new]), np.array([k[1] for k in new])
            top = np.isinf(nb)
            out = np.empty((4, len(new)))
            if np.any(~top):
                out[:, ~top] = self._enclose("low", na[~top], nb[~top])
            if np.any(top):  # t = 1/w on [0, 1/a]
                out[:, top] = self._enclose("high", np.zeros(int(top.sum())), 1.0 / na[top])
            out = np.where(np.isnan(out), np.array([[-np.inf], [np.inf], [-np.inf], [np.inf]]), out)
            self.cache.update({k: tuple(out[:, i]) for i, k in enumerate(new)})
        return np.array([self.cache[k] for k in keys]).T


def _split(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each cell [a, b] halved: geometrically, at b/16 from 0 and at 16 a towards infinity."""
    with np.errstate(invalid="ignore", over="ignore"):
        mid = np.where(a == 0, b * SPLIT_AT_ZERO, np.where(np.isinf(b), 16 * a, np.sqrt(a * b)))
    return np.concatenate([a, mid]), np.concatenate([mid, b])


def _misses_minus_one(ph_lo, ph_hi, lm_lo, lm_hi) -> np.ndarray:
    """Whether L's enclosure (phase interval, log-magnitude interval) misses -1."""
    with np.errstate(invalid="ignore"):
        k_lo = np.ceil((ph_lo - np.pi) / (2 * np.pi))
        k_hi = np.floor((ph_hi - np.pi) / (2 * np.pi))
        return (lm_hi < 0) | (lm_lo > 0) | (np.isfinite(ph_lo) & np.isfinite(ph_hi) & (k_lo > k_hi))


class _Cached(fam.PlantFamily):
    """A plant family whose polynomials are formed once (the closed-loop poles of many controllers need them)."""

    @classmethod
    def of(cls, family: fam.PlantFamily) -> _Cached:
        return cls(family.problem, family.model, family.values, family.nominal)

    @cached_property
    def _all(self) -> tuple[np.ndarray, np.ndarray]:
        return super().polynomials()

    def polynomials(self, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        num, den = self._all
        return (num, den) if rows is None else (num[rows], den[rows])


class Instability:
    """Zero exclusion for boxes of (shape, log gain) against a few plants of the check family.

    Parameters
    ----------
    problem, family : the problem and its check family.
    rows : the family's rows to test against.
    block : the controller block of the NLP layout (:class:`.structure.Block`), for the centre's poles.
    w_ref : the shape's normalisation (:func:`.shapebox.enclose`).
    """

    def __init__(self, problem: Problem, family: fam.PlantFamily, rows: np.ndarray, block, w_ref: float):
        self.problem, self.block, self.w_ref = problem, block, w_ref
        self.plants, self.rows = [], []
        for r in np.unique(rows):
            cells = PlantCells(problem, int(family.model[r]), {k: float(v[r]) for k, v in family.values.items()})
            try:
                cells.cells(np.array([1.0]), np.array([2.0]))
                subset(family, np.array([r])).polynomials()
            except (iv.Unsupported, fam.NotRational):
                continue
            self.plants.append(cells)
            self.rows.append(int(r))
        self.family = _Cached.of(subset(family, np.array(self.rows, dtype=int))) if self.rows else None
        wc = np.asarray(problem.grid.check, dtype=float)
        edges = np.geomspace(wc[0], wc[-1], int(np.ceil(PER_DECADE * np.log10(wc[-1] / wc[0]))) + 1)
        self.a = np.concatenate([[0.0], edges])
        self.b = np.concatenate([edges, [np.inf]])

    @property
    def active(self) -> bool:
        return bool(self.plants)

    def margins(self, shapes: np.ndarray, c: np.ndarray) -> np.ndarray:
        """(n, n_plants): for the controllers (shape, c) and each tested plant, the largest Re p / (1 + |p|) over
        the closed-loop poles p; -inf where c is not finite. Above UNSTABLE: a root right of the axis; every
        one below -UNSTABLE: stable (a root on the axis is neither)."""
        out = np.full((shapes.shape[0], len(self.plants)), -np.inf)
        if not self.active:  # no plant could be tested (e.g. a delay loop): (n, 0), every box counts as stable
            return out
        for i, (x, cl) in enumerate(zip(shapes, c)):
            if not np.isfinite(cl):
                continue
            tf = self.block.to_tf(sb.controller_vector(self.block, x, cl, self.w_ref))
            poles = fam.closed_loop_poles(self.family, tf)
            with np.errstate(invalid="ignore"):
                scaled = np.where(np.isnan(poles.real), -np.inf, poles.real / (1 + np.abs(poles)))
            out[i] = np.max(scaled, axis=1, initial=-np.inf)
        return out

    def excluded(self, lo: np.ndarray, hi: np.ndarray, c_lo: np.ndarray, c_hi: np.ndarray,
                 right: np.ndarray) -> np.ndarray:
        """(n,) whether no controller of each box (shapes lo..hi, log gain c_lo..c_hi) is stable with some
        tested plant: ``right`` (n, n_plants), a member of the box has a closed-loop root right of the axis with
        that plant (:meth:`margins` > UNSTABLE), and 1 + L misses 0 over the whole box and band."""
        out = np.zeros(lo.shape[0], bool)
        if not self.active:
            return out
        box, plant = np.nonzero(right)
        if box.size:
            done = self._misses(lo[box], hi[box], c_lo[box], c_hi[box], plant)
            out[box[done]] = True
        return out

    def _misses(self, lo, hi, c_lo, c_hi, plant) -> np.ndarray:
        """Zero exclusion for tasks (box, plant) (rows of lo, hi, c_lo, c_hi, plant), all at once, halving the
        cells that fail; a task is given up when its failing cells stop shrinking (in decades: a box whose
        loops pass through -1 fails on a band of its own width) or grow past MAX_CELLS."""
        n = lo.shape[0]
        task = np.repeat(np.arange(n), self.a.size)
        a, b = np.tile(self.a, n), np.tile(self.b, n)
        done = np.zeros(n, bool)
        alive = np.ones(n, bool)
        before = np.full(n, np.inf)
        for depth in range(DEPTH + 1):
            ph_lo, ph_hi, lm_lo, lm_hi = sb.enclose(self.block.structure, lo[task], hi[task], a, b, self.w_ref,
                                                    paired=True)
            p = np.empty((4, task.size))
            for k in np.unique(plant[task]):
                sel = plant[task] == k
                p[:, sel] = self.plants[k].cells(a[sel], b[sel])
            with np.errstate(invalid="ignore"):
                ok = _misses_minus_one(ph_lo + p[0], ph_hi + p[1], c_lo[task] + lm_lo + p[2],
                                       c_hi[task] + lm_hi + p[3])
            failing = np.bincount(task[~ok], minlength=n)
            done |= alive & (failing == 0)
            with np.errstate(divide="ignore", invalid="ignore"):
                width = np.bincount(task[~ok], np.where((a > 0) & np.isfinite(b), np.log10(b / a), 1.0)[~ok],
                                    minlength=n)
            alive &= ~done & (failing <= MAX_CELLS) & ((depth < 2) | (width <= SHRINK * before))
            before = width
            keep = ~ok & alive[task]
            if not np.any(keep):
                break
            a, b = _split(a[keep], b[keep])
            task = np.tile(task[keep], 2)
        return done
