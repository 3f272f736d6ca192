"""The branch and bound of the interval proof: a FIFO of boxes, each proved, reduced to a face, refuted or split.

A box is a column of ``lo``, ``hi`` (n_vars, B): the free parameters of one plant model, then the frequency
coordinate t. Per batch of up to ``BATCH`` boxes:

1. the NumPy backend at the boxes' centres: a centre over the tolerance is a violation, and ends the search;
2. the enclosures (:class:`Task`'s ``enclose``: one or more *forms* of the same function, each an enclosure of
   its own) over the boxes, with derivatives, and at the centres;
3. a box is *proved* when a form's bound (natural or mean-value, :mod:`qftopt.verify.forms`) is below the
   threshold, or (``test = "zero"``) when the value set excludes 0;
4. otherwise, where the derivative with respect to a coordinate has one sign over the whole box (any form's
   derivative encloses the true one, so their intersection does), the maximum lies on the face where the
   coordinate is largest or smallest: the box is *reduced* to that face (one dimension less) and queued again;
5. otherwise it is halved in the coordinate of largest smear |df/dx_i (X)| r_i (the widest relative
   coordinate when the enclosure is unbounded), at its midpoint (geometric for log-spaced parameters and for
   frequency; a box [0, h] in t at h * SPLIT_AT_ZERO, towards w = 0 or infinity geometrically).

Each box carries the volume it stands for (its share of the (unit parameter box) x (log frequency over the
check band) measure): a face stands for the box it was reduced from, so the fraction of the domain left is
the sum over the boxes left whatever their dimension. The search ends when the queue is empty, at a
violation, at the time budget or at the box budget (a count, for results that do not depend on the machine).
"""

from __future__ import annotations

import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from . import forms, jet
from . import interval as iv
from .interval import INF

TOLERANCE = 1e-9  # = verify.TOLERANCE (not imported: verify pulls in scipy.optimize)
BATCH = 4096  # boxes per vectorised enclosure (fewer calls of NumPy: 8.3 s -> 5.3 s on ex2's margins, same boxes)
SPLIT_AT_ZERO = 1.0 / 16
# decades of frequency that weigh as a whole parameter range when the widest coordinate is split (an unbounded
# enclosure): |1 + L| holds 0 over a wide frequency interval long before over a wide parameter one. On the pump's
# P1 sensitivity, 20 s left 43 % of the volume at 8 decades, 1.5 % at 0.25 and none at 0.05.
FREQUENCY_UNIT = 0.05
MAX_LEVELS = 3  # a box splits into at most 2^3 parts at once
# few boxes open: each splits into up to 2^MAX_LEVELS parts at once, so that the next batch holds about FILL boxes.
# A batch costs a fixed part (the Python walk of the trees: on the pump's tracking a batch of 8 boxes costs 55 ms, of
# 4096 420 ms) and a part per box; FILL is about the boxes whose part equals the fixed one. Filling batches up to BATCH
# split many boxes whose halves would have been proved: the pump's proof takes 377 660 boxes with 4096, 200 096 with
# 1024 (processor time 93 -> 66 s at load 9 with the four-product interval multiplication, about 60 s both with today's)
FILL = 1024
TAYLOR_NEAR = 1e-3  # the Taylor form at t = 0 is tried on boxes whose centre is this near the bound (dB or relative)


@dataclass
class Task:
    """One branch and bound: a model, a frequency form, the function to bound, and the boxes.

    ``spacing``: per coordinate, "lin" or "log" (the last one, t, is "log"); ``unit``: (n_vars, 2) the ranges that
    the volume measure maps to [0, 1] (parameters in their spacing; t: the check band, in log w).
    ``enclose``: (lo, hi, grad) -> a tuple of real Duals (test "bound": each an enclosure of the same function
    |h|^2, to be <= ``threshold``) or one complex Dual (test "zero": 0 must be outside the value set).
    ``violated``: (centres (n_vars, B)) -> (excess (B,), frequency (B,)) by the NumPy backend; > TOLERANCE violates.
    """

    model: int
    form: str  # "low" (t = w), "high" (t = 1/w) or "plain"
    spacing: tuple[str, ...]
    unit: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    vol: np.ndarray
    enclose: Callable
    test: str
    threshold: float = 0.0
    violated: Callable | None = None
    reduce: bool = True  # reduce boxes to faces where monotone
    taylor: Callable | None = None  # (lo, hi, tight, part) -> Jets of the forms: the Taylor form at t = 0 (see jet)
    parts: int = 1  # variants of the loop that ``enclose(lo, hi, True, k)`` evaluates one at a time (see _by_variant)


@dataclass
class Result:
    boxes: int  # boxes evaluated
    point: np.ndarray | None  # the violating centre (n_vars,), or None
    excess: float
    frequency: float
    lo: np.ndarray  # the boxes left
    hi: np.ndarray
    vol: np.ndarray
    reduced: int = 0  # boxes reduced to a face
    seconds: float = 0.0
    cpu: float = 0.0  # processor seconds


def omega(form: str, t: np.ndarray) -> np.ndarray:
    """Frequency (rad/s) of the coordinate t."""
    if form == "high":
        with np.errstate(divide="ignore"):
            return 1.0 / t
    return t


def extents(task: Task, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Unit extent of each coordinate of each box, (n_vars, B): the factors of the volume measure."""
    out = np.empty(lo.shape)
    for j, s in enumerate(task.spacing[:-1]):
        a, b = task.unit[j]
        out[j] = (np.log(hi[j] / lo[j]) / np.log(b / a)) if s == "log" else (hi[j] - lo[j]) / (b - a)
    wa, wb = np.sort([omega(task.form, lo[-1]), omega(task.form, hi[-1])], axis=0)
    w_lo, w_hi = task.unit[-1]
    with np.errstate(divide="ignore"):
        u = lambda w: np.clip(np.log(np.maximum(w, 1e-300) / w_lo) / np.log(w_hi / w_lo), 0.0, 1.0)
        out[-1] = u(wb) - u(wa)
    return out


def volume(task: Task, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.prod(extents(task, lo, hi), axis=0)


def run(task: Task, budget: float, max_boxes: float = np.inf, progress: Callable | None = None) -> Result:
    """Branch and bound over ``task``'s boxes within ``budget`` seconds and ``max_boxes`` evaluations.

    ``progress``: called now and then with (boxes evaluated, boxes open, seconds).
    """
    t0 = time.perf_counter()
    queue = deque([(task.lo.copy(), task.hi.copy(), task.vol.copy())])
    n_open = task.lo.shape[1]
    boxes = reduced = 0
    shown = 0.0
    stuck = []  # boxes that no split makes smaller (widths at the float resolution), left unproved
    while queue and time.perf_counter() - t0 <= budget and boxes < max_boxes:
        lo, hi, vol = _pop(queue, int(min(BATCH, max(1, max_boxes - boxes))))
        n_open -= lo.shape[1]
        boxes += lo.shape[1]
        c = 0.5 * (lo + hi)
        e = np.zeros(lo.shape[1])
        if task.violated is not None:
            with np.errstate(all="ignore"):
                e, w = task.violated(c)
            j = int(np.argmax(e))
            if e[j] > TOLERANCE:
                left = _concat(queue, lo, hi, vol)
                return Result(boxes, c[:, j], float(e[j]), float(w[j]), *left, reduced=reduced)
        r = np.maximum(iv._up(hi - c), iv._up(c - lo))
        if task.test == "bound":
            box, mid, left = _by_variant(task, lo, hi, r)
            if not np.all(left):  # proved: only the boxes left go on
                lo, hi, vol, e, r = lo[:, left], hi[:, left], vol[left], e[left], r[:, left]
                if not lo.shape[1]:
                    continue
            hints = [b for b in box if isinstance(b, forms.Hint) and b.g is not None]
            box, mid = [b for b in box if not isinstance(b, forms.Hint)], [m for m in mid if not isinstance(m, forms.Hint)]
            upper = np.stack([forms.mean_value_upper(b, m, r) for b, m in zip(box, mid)])
            done = np.min(upper, axis=0) <= task.threshold
            smear = _smear(box, upper, r, hints)
            if task.taylor is not None and not np.all(done):
                near = ~done & (e > -TAYLOR_NEAR)  # a vanishing margin: the others cannot show its sign
                if np.any(near):
                    done[near] = _taylor(task, lo[:, near], hi[:, near]) <= task.threshold
        else:
            with np.errstate(all="ignore"):
                box, mid = task.enclose(lo, hi, True)
            rect = forms.mean_value_complex(box, mid, r)
            im = (np.zeros_like(c[0]), np.zeros_like(c[0])) if rect.im is None else rect.im
            done = (rect.re[0] > 0) | (rect.re[1] < 0) | (im[0] > 0) | (im[1] < 0)
            smear = forms.smear(box, r)
        keep = ~done
        if not np.any(keep):
            continue
        lo, hi, vol, smear = lo[:, keep], hi[:, keep], vol[keep], smear[:, keep]
        if task.test == "bound" and task.reduce:
            lo, hi, face = forms.reduce_to_faces([b for b in box], keep, lo, hi)
            if np.any(face):
                queue.append((lo[:, face], hi[:, face], vol[face]))
                n_open += int(face.sum())
                reduced += int(face.sum())
                lo, hi, vol, smear = lo[:, ~face], hi[:, ~face], vol[~face], smear[:, ~face]
        if lo.shape[1]:
            levels = int(np.clip(np.log2(FILL / max(n_open + lo.shape[1], 1)), 1, MAX_LEVELS))
            (p_lo, p_hi, p_vol), flat = _split(task, lo, hi, vol, smear, levels)
            if flat[2].size:
                stuck.append(flat)
            queue.append((p_lo, p_hi, p_vol))
            n_open += p_vol.size
        now = time.perf_counter()
        if progress is not None and now - shown > 0.25:
            shown = now
            progress(boxes, n_open, now - t0)
    left = _concat(queue, *(np.concatenate(x, axis=-1) for x in zip(*stuck)) if stuck else ())
    return Result(boxes, None, -np.inf, np.nan, *left, reduced=reduced)


def _by_variant(task: Task, lo: np.ndarray, hi: np.ndarray, r: np.ndarray) -> tuple[list, list, np.ndarray]:
    """The forms (over the boxes and at their centres) of the boxes that no form proves, and the mask of those (B,).

    The variants of the loop (``task.parts``) are evaluated one at a time, the last first, each on the boxes that the
    ones before did not prove: the boxes proved and the forms of the others are those of one evaluation of every
    variant, at the cost of fewer boxes (a box proved needs no second variant; about half of a batch is proved).
    """
    n = lo.shape[1]
    left = np.ones(n, dtype=bool)
    got = []
    for k in reversed(range(task.parts)):
        cols = np.flatnonzero(left)
        with np.errstate(all="ignore"):
            box, mid = task.enclose(lo[:, cols], hi[:, cols], True, k if task.parts > 1 else None)
        bounds = [forms.mean_value_upper(b, m, r[:, cols]) for b, m in zip(box, mid) if not isinstance(b, forms.Hint)]
        if bounds:
            left[cols[np.min(bounds, axis=0) <= task.threshold]] = False
        got.append((cols, box, mid))
        if not np.any(left):
            return [], [], left
    final = np.flatnonzero(left)
    box, mid = [], []
    for cols, b, m in reversed(got):  # the variants in their order
        pos = np.searchsorted(cols, final)
        box += [_take(x, pos, cols.size) for x in b]
        mid += [_take(x, pos, cols.size) for x in m]
    return box, mid, left


def _take(d, pos: np.ndarray, m: int):
    """The columns ``pos`` of a form (a Dual or one of its subclasses) over ``m`` boxes."""
    return type(d)(_ci_columns(d.v, pos, m), _ci_columns(d.g, pos, m))


def _ci_columns(z: iv.CI | None, cols, m: int) -> iv.CI | None:
    """The columns ``cols`` (an index array or a slice) of a CI over ``m`` boxes; broadcast parts stay."""
    if z is None:
        return None

    def arr(x):
        return x[..., cols] if isinstance(x, np.ndarray) and x.ndim and x.shape[-1] == m else x

    return iv.CI((arr(z.re[0]), arr(z.re[1])), None if z.im is None else (arr(z.im[0]), arr(z.im[1])))


def _taylor(task: Task, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The Taylor form's upper bound over each box, (B,): f(0, P), f'(0, P) and f''([0, t_hi] x P) (see jet), each
    in its mean-value form over the parameters (the sign of f'' over P is what proves a vanishing margin: its natural
    enclosure widens linearly with P's width, the mean-value form with its square).

    One evaluation per variant of the loop covers t = 0 and [0, t_hi] (the columns side by side: a call costs about
    the same for few boxes as for twice as few), the last variant first, the others on the boxes it did not prove.
    """
    n = lo.shape[1]
    at0, from0 = lo.copy(), lo.copy()
    at0[-1] = from0[-1] = 0.0
    top0 = hi.copy()
    top0[-1] = 0.0
    bound = np.full(n, INF)
    left = np.ones(n, dtype=bool)
    for k in reversed(range(task.parts)):
        cols = np.flatnonzero(left)
        m = cols.size
        both = np.concatenate([at0[:, cols], from0[:, cols]], axis=1), np.concatenate([top0[:, cols], hi[:, cols]], axis=1)
        with np.errstate(all="ignore"):
            jets = task.taylor(*both, True, k if task.parts > 1 else None)
        b = np.min([jet.taylor_upper(_columns(j, slice(0, m), 2 * m), _columns(j, slice(m, None), 2 * m), lo[-1, cols],
                                     hi[-1, cols]) for j in jets], axis=0)
        bound[cols] = np.minimum(bound[cols], b)
        left[cols[b <= task.threshold]] = False
        if not np.any(left):
            break
    return bound


def _columns(j: jet.Jet, cols: slice, m: int) -> jet.Jet:
    """The columns ``cols`` of a Jet over ``m`` boxes."""
    return jet.Jet(_ci_columns(j.v, cols, m), _ci_columns(j.d1, cols, m), _ci_columns(j.d2, cols, m))


def _smear(box: list, upper: np.ndarray, r: np.ndarray, hints: list) -> np.ndarray:
    """The smear (n_vars, B) of the form with derivatives whose bound is lowest; where every bound is infinite, that
    of the hints (the factors whose enclosure holds 0), if any; zeros if no form has derivatives."""
    graded = [i for i, b in enumerate(box) if b.g is not None]
    if not graded:
        return np.zeros_like(r)
    best = np.argmin(upper[graded], axis=0)
    out = np.stack([forms.smear(box[i], r) for i in graded])[best, :, np.arange(best.size)].T
    if hints:
        lost = ~np.any(np.isfinite(upper), axis=0)
        if np.any(lost):
            hint = np.max([forms.smear(h, r) for h in hints], axis=0)
            out[:, lost] = hint[:, lost]
    return out


def _pop(queue: deque, take: int):
    """Up to ``take`` boxes from the front of the queue, joining its blocks (a batch of few boxes costs as much)."""
    parts, n = [], 0
    while queue and n < take:
        lo, hi, vol = queue.popleft()
        if n + lo.shape[1] > take:
            k = take - n
            queue.appendleft((lo[:, k:], hi[:, k:], vol[k:]))
            lo, hi, vol = lo[:, :k], hi[:, :k], vol[:k]
        parts.append((lo, hi, vol))
        n += lo.shape[1]
    if len(parts) == 1:
        return parts[0]
    return (np.concatenate([p[0] for p in parts], axis=1), np.concatenate([p[1] for p in parts], axis=1),
            np.concatenate([p[2] for p in parts]))


def _concat(queue, *extra):
    parts = list(queue) + ([tuple(extra)] if extra else [])
    if not parts:
        return np.zeros((0, 0)), np.zeros((0, 0)), np.zeros(0)
    return (np.concatenate([q[0] for q in parts], axis=1), np.concatenate([q[1] for q in parts], axis=1),
            np.concatenate([q[2] for q in parts]))


def _split(task: Task, lo, hi, vol, smear, levels: int = 1):
    """Halve each box in its coordinate of largest smear (widest relative width if the enclosure is unbounded), and
    the halves again in the next coordinates, ``levels`` times: 2^levels parts.

    Relative width: a parameter's share of its range in its own spacing; frequency: decades / FREQUENCY_UNIT.
    Returns the parts (lo, hi, vol), and the boxes that no split makes smaller (kept out).
    """
    rel = extents(task, lo, hi)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel[-1] = np.where(lo[-1] > 0, np.log10(hi[-1] / lo[-1]) / FREQUENCY_UNIT, np.where(hi[-1] > 0, np.inf, 0.0))
    finite = np.all(np.isfinite(smear), axis=0) & (np.max(smear, axis=0) > 0)
    score = np.where(finite, np.where(np.isfinite(smear), smear, 0.0), rel)
    order = np.argsort(-score, axis=0, kind="stable")  # (n_vars, m): each box's coordinates, best first
    width = np.take_along_axis(score, order, axis=0) > 0
    flat = ~width[0]
    parts = [(lo[:, ~flat], hi[:, ~flat], vol[~flat], order[:, ~flat], width[:, ~flat])]
    for level in range(min(levels, lo.shape[0])):
        nxt = []
        for p_lo, p_hi, p_vol, p_order, p_width in parts:
            axis = p_order[level]
            go = p_width[level]  # a coordinate of zero score (no width) is not split
            a, b, fa, bad = _halve(task, p_lo, p_hi, axis)
            go = go & ~bad
            stay = ~go
            if np.any(stay):
                nxt.append((p_lo[:, stay], p_hi[:, stay], p_vol[stay], p_order[:, stay], p_width[:, stay]))
            for (q_lo, q_hi), f in ((a, fa), (b, 1.0 - fa)):
                nxt.append((q_lo[:, go], q_hi[:, go], (p_vol * f)[go], p_order[:, go], p_width[:, go]))
        parts = nxt
    cat = lambda i, ax: np.concatenate([q[i] for q in parts], axis=ax)
    return (cat(0, 1), cat(1, 1), cat(2, 0)), (lo[:, flat], hi[:, flat], vol[flat])


def _halve(task: Task, lo, hi, axis):
    """Each box halved in coordinate ``axis`` (B,): the halves, the first one's share of the volume, and the boxes
    with no float strictly inside (that cannot be halved)."""
    n, m = lo.shape
    cols = np.arange(m)
    x0, x1 = lo[axis, cols], hi[axis, cols]
    geometric = np.array([s == "log" for s in task.spacing])[axis]
    with np.errstate(invalid="ignore"):
        mid = np.where(geometric & (x0 > 0), np.sqrt(x0 * x1), 0.5 * (x0 + x1))
    mid = np.where((axis == n - 1) & (x0 == 0), x1 * SPLIT_AT_ZERO, mid)
    mid = np.clip(mid, x0, x1)
    bad = (mid <= x0) | (mid >= x1)
    a_lo, a_hi, b_lo, b_hi = lo, hi.copy(), lo.copy(), hi
    a_hi[axis, cols] = mid
    b_lo[axis, cols] = mid
    ext = extents(task, lo, hi)[axis, cols]
    ea = extents(task, a_lo, a_hi)[axis, cols]
    with np.errstate(divide="ignore", invalid="ignore"):
        fa = np.clip(np.where(ext > 0, ea / ext, 0.5), 0.0, 1.0)
    return (a_lo, a_hi), (b_lo, b_hi), fa, bad


def report_progress(name: str, model: str, form: str, budget: float) -> Callable:
    """A progress callback that writes one overwritten line to stderr."""
    def show(boxes, n_open, seconds):
        print(f"\r{name} | {model} {form}: {boxes} boxes, {n_open} open, {seconds:.1f}/{budget:.0f} s".ljust(100),
              end="", file=sys.stderr, flush=True)
    return show
