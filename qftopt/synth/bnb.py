"""The branch and bound of the lower bound: boxes of (controller shape, log gain), best first.

A box is the shape box of :mod:`.shapebox` (log corners, dampings) times an interval of the objective's log
gain c. Its bound is the lowest gain of its interval that the relaxation (:func:`.relaxation.lowest_gain`)
leaves to some shape of the box; the interval's lower end is raised to it (no lower gain is possible), and
the box leaves the search when its bound is +inf or when no controller in it is stable with one of the
relaxation's stability plants (:class:`.instability.Instability`). Each box's centre shape is tested at its
own lowest gain: a stable point that passes the dense check is a point of the relaxation, and the lowest such
point is the best known value. The box of lowest bound is halved along the shape variable that widens the
enclosure of log G1 most at the frequency that sets its bound (a halving there raises the bound most), or
along the gain interval when that is the widest side relative to the root box (weighing C_SCALE per unit; an
open one is cut SPAN inside its finite end), which zero exclusion needs.
"""

from __future__ import annotations

import heapq
import itertools

import numpy as np

from ..problem.model import Structure
from . import relaxation as rx
from . import shapebox as sb
from .instability import UNSTABLE, Instability

TOLERANCE = 1e-3  # natural log units (0.009 dB): a box this close to the best known value is closed
C_SCALE = 73.6  # natural log units (640 dB) of gain that weigh as a whole range of a shape variable when splitting:
# a finite gain interval is hardly ever split (splitting the shape raised the bound faster on every problem tried)
SPAN = 2.3  # natural log units (20 dB): where a gain interval that is open at one end is first split
CANDIDATES = 2  # the lowest stable centres of an evaluation that are checked densely (each may add cuts)
CENTRES = 4  # boxes of an evaluation, the lowest, whose centre shape's lowest gain is found (the others are tested
# inside their gain interval)
BLOCK = 200_000  # (boxes x rows) per evaluation block: bounds the temporaries
SENSITIVE = 1e-3  # nepers plus radians: a shape variable that widens log G1 less than this is not worth halving


def _contract(lo: np.ndarray, hi: np.ndarray, groups: list[list[int]]) -> np.ndarray:
    """Sort the interchangeable corners of each box (in place) and return which boxes are non-empty."""
    for g in groups:
        for a, b in itertools.pairwise(g):
            lo[:, b] = np.maximum(lo[:, b], lo[:, a])
        for a, b in reversed(list(itertools.pairwise(g))):
            hi[:, a] = np.minimum(hi[:, a], hi[:, b])
    return np.all(lo <= hi, axis=1)


def _test_gain(val: np.ndarray, c_lo: np.ndarray, c_hi: np.ndarray) -> np.ndarray:
    """A finite gain of each box where its centre is tested: the centre shape's lowest gain, else a point
    SPAN inside the box's finite end, else 0."""
    inside = np.where(np.isfinite(c_hi), c_hi - SPAN, np.where(np.isfinite(c_lo), c_lo + SPAN, 0.0))
    with np.errstate(invalid="ignore"):  # -inf + inf where the interval is open at both ends
        inside = np.where(np.isfinite(c_lo) & np.isfinite(c_hi), 0.5 * (c_lo + c_hi), inside)
    return np.where(np.isfinite(val), val, inside)


class Search:
    """The boxes of (shape, log gain), their bounds and the best relaxation point; one evaluation per batch."""

    def __init__(self, rows: rx.Rows, st: Structure, w_ref: float, unstable: Instability, passes=None):
        """``passes(point) -> bool``: the dense check of a candidate (shape, log gain), which adds its cuts to
        ``rows`` when it fails; a point becomes the best known value only if it passes."""
        self.rows, self.st, self.w_ref, self.unstable = rows, st, w_ref, unstable
        self.passes = passes or (lambda point: True)
        s_lo, s_hi = sb.root_box(st)
        self.d = s_lo.size
        self.root_lo = np.append(s_lo, -np.inf)
        self.root_hi = np.append(s_hi, np.inf)
        self.scale = np.append(np.where(s_hi > s_lo, s_hi - s_lo, 1.0), C_SCALE)
        self.groups = sb.groups(st)
        self.heap: list[tuple[float, int, np.ndarray, np.ndarray, float]] = []
        self.count = 0
        self.best, self.point = np.inf, None
        self.pruned = 0  # boxes left out as unstable
        self.sensitive = True  # halve the variable the bound is most sensitive to (else the widest, relative to the root)

    def _magnitude(self, lo: np.ndarray, hi: np.ndarray, c_lo: np.ndarray, c_hi: np.ndarray):
        out, at = np.empty(lo.shape[0]), np.empty(lo.shape[0])
        width = sum(b.A.size for b in self.rows.blocks)
        step = max(1, BLOCK // max(1, width))
        for s in range(0, out.size, step):
            sl = slice(s, s + step)
            out[sl], at[sl] = rx.lowest_gain(self.rows, self.st, lo[sl], hi[sl], c_lo[sl], c_hi[sl], self.w_ref,
                                             binding=True)
        return out, at

    def evaluate(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Bounds of the boxes (lo, hi) (shape columns, then the log gain; the gain's lower end is raised to the
        bound in place), the gain at which each centre was tested, and the frequency (rad/s) that sets each bound
        (nan: the box's own gain interval)."""
        d = self.d
        n = lo.shape[0]
        mid = 0.5 * (lo[:, :d] + hi[:, :d])
        bound, at = self._magnitude(lo[:, :d], hi[:, :d], lo[:, d], hi[:, d])
        # the centres of the lowest boxes only: the candidates come from them, and each costs a box's evaluation
        val = np.full(n, np.nan)
        sel = np.argsort(bound)[:CENTRES]
        sel = sel[bound[sel] < np.inf]
        val[sel] = self._magnitude(mid[sel], mid[sel], lo[sel, d], hi[sel, d])[0]
        lo[:, d] = np.maximum(lo[:, d], bound)
        test = _test_gain(val, lo[:, d], hi[:, d])
        live = bound < np.inf
        idx = np.nonzero(live)[0]
        m = self.unstable.margins(mid[idx], test[idx])
        stable = np.zeros(n, bool)
        stable[idx] = np.all(m < -UNSTABLE, axis=1)
        good = idx[stable[idx] & np.isfinite(val[idx])]
        for k in good[np.argsort(val[good])][:CANDIDATES]:
            if val[k] >= self.best:
                break
            point = np.append(mid[k], val[k])
            if self.passes(point):
                self.best, self.point = float(val[k]), point
                break
        right = m > UNSTABLE
        check = np.any(right, axis=1)
        if np.any(check):
            gone = self.unstable.excluded(lo[idx[check], :d], hi[idx[check], :d], lo[idx[check], d], hi[idx[check], d],
                                          right[check])
            bound[idx[check][gone]] = np.inf
            self.pruned += int(gone.sum())
        return bound, test, at

    def push(self, lo: np.ndarray, hi: np.ndarray, target: float) -> None:
        keep = _contract(lo[:, : self.d], hi[:, : self.d], self.groups)
        lo, hi = lo[keep], hi[keep]
        if lo.shape[0] == 0:
            return
        bounds, test, at = self.evaluate(lo, hi)
        for b, a, c, t, w in zip(bounds, lo, hi, test, at):
            if b < min(target, self.best) - TOLERANCE:
                heapq.heappush(self.heap, (float(b), self.count, a, c, float(t), float(w)))
            self.count += 1

    def split(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pop the ``n`` lowest boxes and halve each along the shape variable its bound is most sensitive to
        (:meth:`_sensitive`), or along the gain when that is the widest side relative to the root box (an open
        gain interval SPAN inside its finite end); the children, and the tested points (centre shape, gain) of the
        popped boxes."""
        picks = [heapq.heappop(self.heap) for _ in range(min(n, len(self.heap)))]
        lo = np.array([p[2] for p in picks])
        hi = np.array([p[3] for p in picks])
        test = np.array([p[4] for p in picks])
        tested = np.column_stack([0.5 * (lo[:, : self.d] + hi[:, : self.d]), test])
        with np.errstate(invalid="ignore"):
            d = np.argmax(np.nan_to_num((hi - lo) / self.scale, nan=np.inf, posinf=np.inf), axis=1)
        if self.sensitive:
            d = self._sensitive(lo, hi, np.array([p[5] for p in picks]), d)
        r = np.arange(lo.shape[0])
        a, b = lo[r, d], hi[r, d]
        with np.errstate(invalid="ignore"):
            mid = 0.5 * (a + b)
        mid = np.where(np.isfinite(mid), mid, _test_gain(np.full(a.shape, np.nan), a, b))
        lo2, hi2 = lo.copy(), hi.copy()
        hi[r, d] = mid
        lo2[r, d] = mid
        return np.vstack([lo, lo2]), np.vstack([hi, hi2]), tested

    def _sensitive(self, lo: np.ndarray, hi: np.ndarray, at: np.ndarray, widest: np.ndarray) -> np.ndarray:
        """The shape variable to halve in each box: the one whose own interval (the others at the box's centre)
        widens the enclosure of log G1 (log-magnitude plus phase, nepers plus radians) most at the frequency
        that sets the box's bound; ``widest`` where that frequency is not known or no shape variable is wide."""
        d = self.d
        ok = np.isfinite(at) & (widest < d)  # a gain interval that is widest (open, or the shape is small) is halved
        if d == 0 or not np.any(ok):
            return widest
        i = np.nonzero(ok)[0]
        mid = 0.5 * (lo[i, :d] + hi[i, :d])
        a, b = np.repeat(mid, d, axis=0), np.repeat(mid, d, axis=0)
        k = np.tile(np.arange(d), i.size)
        a[np.arange(k.size), k] = lo[i, :d].ravel()
        b[np.arange(k.size), k] = hi[i, :d].ravel()
        w = np.repeat(at[i], d)
        ph_lo, ph_hi, lm_lo, lm_hi = sb.enclose(self.st, a, b, w, w_ref=self.w_ref, paired=True)
        with np.errstate(invalid="ignore"):
            width = np.nan_to_num((ph_hi - ph_lo) + (lm_hi - lm_lo), nan=np.inf).reshape(i.size, d)
        out = widest.copy()
        wide = np.max(width, axis=1) > SENSITIVE
        out[i[wide]] = np.argmax(width[wide], axis=1)
        return out

    def lowest(self) -> float:
        return self.heap[0][0] if self.heap else np.inf
