"""A lower bound on the objective over every certified design of the problem's controller structure.

What is bounded
    ``hf_gain``: log k_hf, k_hf = lim s^r G(s); ``gain_at``: log |G(j w_o)| (natural logs, as the NLP's
    objective; :attr:`LowerBound.value_db` in dB). The bound holds for every controller of the problem's
    ``[controller]`` structure whose corner frequencies lie in its ``box`` and whose dampings lie in its
    ``damping`` range, whatever its gain, and which passes the sampled certificate
    (:func:`qftopt.verify.sampled.certify`; a proved design passes it too) with a prefilter of the problem's
    ``[prefilter]`` structure (with a fixed ``dc_gain``: its corners in its box, its dampings in its range; the
    tracking rows use that range of |F|). It says nothing of other
    structures: a design with a corner removed (as :mod:`.degenerate` returns) has another structure, with
    a bound of its own. Other objectives, and a sampled controller (whose loop runs at G(j c tan(wT/2)) with a
    hold, which neither the rows nor zero exclusion enclose), get no bound ("unsupported").

The relaxation (each part is a condition that every certified design meets)
    * every spec at the design frequencies (their nearest check-grid points) for the template outline of
      the check family (:mod:`.relaxation`; tracking: the spread, and each plant's band through the
      prefilter's range of |F|), and the rows added where a candidate failed: a candidate of
      the relaxation (a box's centre at its lowest gain) is checked on the whole check grid for a few
      dozen check plants, and the (plant, frequency) pairs where it fails join the relaxation (cuts);
    * closed-loop stability with a few plants of the check family (each model's nominal plant and the
      template's corners), by zero exclusion (:mod:`.instability`).

How
    Best-first branch and bound over boxes of (shape, gain) (:mod:`.bnb`). The search closes (status "closed")
    when the lowest box bound is within TOLERANCE of the best point of the relaxation or of ``incumbent`` (a
    certified design's objective), or within GAP_SHARE of the gap to ``incumbent`` when that is larger (the
    gap is then known to 1 % of itself); it ends "unfinished" at the time or box budget, or when it stalls
    (the last half of its boxes raised the bound by less than STALL_SHARE of what was left): the value is then
    the lowest bound over the boxes still open, which is a valid bound all the same.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..problem.model import Problem, Structure
from ..qft import family as fam
from ..verify.verdict import BOUND_TIME
from . import bnb
from . import relaxation as rx
from . import shapebox as sb
from .cuts import Cuts
from .instability import Instability
from .structure import Layout

BUDGET = BOUND_TIME  # seconds of a lower bound by default (solve's default too)
TOLERANCE = bnb.TOLERANCE
BATCH = 16  # boxes split per pass (their children are evaluated together), at most
WORK = 400_000  # (boxes x rows) per pass: fewer boxes per pass on a large relaxation, so passes stay short
CUT_TESTS = 4  # the lowest boxes of a pass whose tested points are checked on the check grid
DENSE_PLANTS = 64  # plants of that check
MAX_ROWS = 200_000  # rows of the relaxation, at most, before cuts stop
SUPPORTED = ("hf_gain", "gain_at")
GAP_SHARE = 0.01  # the search closes when the bound is within this share of the gap to a certified design's objective
STALL_BOXES = 200  # boxes before the stall test applies
STALL_SHARE = 0.05  # stalled: the last half of the boxes closed less than this share of what was left
STALL_GAIN = 0.1 / rx.DB  # natural log (0.1 dB): the same, when nothing finite was left to close
STOPPED = {"closed": "closed", "time": "time budget", "boxes": "box budget", "stalled": "stalled"}


@dataclass
class LowerBound:
    """A lower bound on the objective of every certified design of ``structure``.

    ``value`` is in natural log units of the objective (-inf: no finite bound, e.g. when no spec asks for
    gain; +inf: no controller of the structure meets the relaxation, so none can be certified).
    ``relaxation`` is the lowest value found at a point of the relaxation: the relaxation's optimum lies in
    [value, relaxation]. ``status``: "closed", "unfinished" (time budget: the lowest open box bound) or
    "unsupported" (an objective without a bound).
    """

    objective: str
    value: float
    status: str
    relaxation: float = np.inf
    point: np.ndarray | None = None  # the shape (shape coordinates of :mod:`.shapebox`) at ``relaxation``
    boxes: int = 0
    open: int = 0
    seconds: float = 0.0
    frequencies: np.ndarray = field(default_factory=lambda: np.zeros(0))
    plants: int = 0
    rows: int = 0
    structure: Structure | None = None
    stability_plants: int = 0  # plants whose closed-loop stability the relaxation asks (0: none could be tested)
    unstable_boxes: int = 0  # boxes left out because no controller in them is stable with one of those plants
    stopped: str = "closed"  # why the search ended: "closed", "time", "boxes" (max_boxes) or "stalled"
    note: str = ""  # what has no bound, when unsupported for another reason than the objective

    @property
    def value_db(self) -> float:
        return float(rx.DB * self.value)

    def gap_db(self, objective: float) -> float:
        """The gap (dB) between an objective value (natural log) and this bound."""
        return float(rx.DB * (objective - self.value))

    @property
    def quantity(self) -> str:
        """What is bounded: "k_hf" (hf_gain) or "|G(jw)|" (gain_at)."""
        return "k_hf" if self.objective == "hf_gain" else "|G(jw)|"

    def gap_line(self, objective: float) -> str:
        """``objective X dB, lower bound Y dB (gap Z dB)`` for a design's objective (natural log); an unfinished
        bound is labelled as the best node bound."""
        if self.status == "unsupported":
            return f"objective {objective:.6g}, {self.describe()}"
        label = "" if self.status == "closed" else " (unfinished: the best node bound)"
        return (f"objective {self.quantity} = {rx.DB * objective:.3f} dB, lower bound {self.value_db:.3f} dB{label} "
                f"(gap {self.gap_db(objective):.3f} dB)")

    def to_dict(self, objective: float | None = None) -> dict:
        """The bound for DESIGN.json: natural log ``value`` and ``value_db``, ``status``, the gap (dB) to
        ``objective`` (natural log) when given, and the search's account. An infinite value is written as None
        (JSON has no infinity): -inf no finite bound, +inf (a closed bound) no design of the structure."""
        out = {"objective": self.objective, "status": self.status}
        if self.status == "unsupported":
            return out | ({"note": self.note} if self.note else {})
        out.update({"quantity": self.quantity, "value": _finite(self.value), "value_db": _finite(self.value_db),
                    "best_node_bound": self.status == "unfinished", "relaxation_db": _finite(rx.DB * self.relaxation),
                    "boxes": self.boxes, "open": self.open, "seconds": self.seconds, "frequencies": self.frequencies.size,
                    "plants": self.plants, "rows": self.rows, "stability_plants": self.stability_plants,
                    "unstable_boxes": self.unstable_boxes, "stopped": self.stopped})
        if objective is not None:
            out["gap_db"] = _finite(self.gap_db(objective))
        return out

    def describe(self) -> str:
        if self.status == "unsupported":
            return f"no lower bound for {self.note or f'minimize = {self.objective}'}"
        what = self.quantity
        label = "" if self.status == "closed" else f" (unfinished: the best node bound; {STOPPED[self.stopped]})"
        return (f"lower bound on {what}: {self.value_db:.2f} dB{label}; {self.boxes} boxes, {self.rows} (plant, "
                f"frequency) rows at {self.frequencies.size} frequencies, {self.seconds:.1f} s")


def _finite(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def stability_rows(family: fam.PlantFamily, w: np.ndarray) -> np.ndarray:
    """Plants whose closed loops the relaxation keeps stable: each model's nominal plant and the template's
    corners (largest and smallest |P| and phase) at the lowest, middle and highest of ``w``."""
    picks = [family.nominal_rows]
    with np.errstate(all="ignore"):
        P = family.response(w[[0, w.size // 2, -1]])
    ok = np.isfinite(P)
    phase = np.unwrap(np.angle(np.where(ok, P, 1.0)), axis=1)
    mag = np.abs(P)
    for j in range(P.shape[1]):
        good = np.nonzero(ok[:, j])[0]
        if good.size:
            picks.append(good[[np.argmax(mag[good, j]), np.argmin(mag[good, j]), np.argmax(phase[good, j]),
                               np.argmin(phase[good, j])]])
    return np.unique(np.concatenate(picks))


def dense_rows(family: fam.PlantFamily, used: np.ndarray, stab: np.ndarray) -> np.ndarray:
    """The plants of the dense check of candidates: the stability plants and up to DENSE_PLANTS of the
    relaxation's (evenly over their rows)."""
    pick = used if used.size <= DENSE_PLANTS else used[np.linspace(0, used.size - 1, DENSE_PLANTS).round().astype(int)]
    return np.union1d(pick, stab)


def _tolerance(target: float, lowest: float) -> float:
    """How close (natural log) the lowest box bound must come to the best known value to close the search:
    TOLERANCE, or GAP_SHARE of the gap to a certified design's objective when that is larger."""
    gap = target - lowest
    return max(TOLERANCE, GAP_SHARE * gap) if np.isfinite(gap) else TOLERANCE


def _stalled(history: list[tuple[int, float]], cap: float) -> bool:
    """Whether the search's last half of boxes (at least STALL_BOXES in all) raised the lowest bound by less than
    STALL_SHARE of what was left to ``cap`` at the half (by less than STALL_GAIN when that was not finite)."""
    count, now = history[-1]
    if count < STALL_BOXES:
        return False
    then = next(v for c, v in reversed(history) if c <= count // 2)
    if now == then:  # both -inf too: doubling the boxes gave nothing
        return True
    left = cap - then
    return bool(now - then < (STALL_SHARE * left if np.isfinite(left) else STALL_GAIN))


def lower_bound(problem: Problem, seconds: float = BUDGET, incumbent: float | None = None,
                frequencies: np.ndarray | None = None, progress=None, max_boxes: int | None = None,
                family: fam.PlantFamily | None = None, stall: bool = True) -> LowerBound:
    """A lower bound on the objective of every certified design of the problem's controller structure.

    Parameters
    ----------
    seconds : the time budget; past it the lowest open box bound is returned (status "unfinished").
    incumbent : the objective (natural log) of a certified design, if known: boxes that cannot beat it by
        TOLERANCE are closed.
    frequencies : rad/s, the relaxation's frequencies (each moved to its nearest check-grid point); default
        the design grid.
    progress : callable(str) for progress lines.
    max_boxes : stop after about this many boxes too (a budget that does not depend on the machine's load).
    family : the check family (:func:`qftopt.qft.family.build` at the check parameter points), when already built.
    stall : stop early ("unfinished", ``stopped = "stalled"``) when doubling the boxes searched raised the bound by
        less than STALL_SHARE of what is left (:func:`_stalled`), so a problem that will not close in the budget
        does not take all of it.

    Returns
    -------
    LowerBound
    """
    t0 = time.perf_counter()
    obj = problem.objective.minimize
    st = problem.controller
    if obj not in SUPPORTED:
        return LowerBound(obj, -np.inf, "unsupported", structure=st)
    if st.sampling is not None:  # the rows and zero exclusion are of a continuous loop, not of G(j c tan(wT/2))
        return LowerBound(obj, -np.inf, "unsupported", structure=st, note="a sampled controller")
    w_ref = np.inf if obj == "hf_gain" else float(problem.objective.frequency)
    w = rx.check_points(problem, np.asarray(problem.grid.design if frequencies is None else frequencies, float))
    if family is None:
        family = fam.build(problem, problem.grid.check_parameter_points)
    rows = rx.build_rows(problem, family, w)
    block = Layout.of(st, problem.prefilter).controller
    stab = stability_rows(family, w)
    unstable = Instability(problem, family, stab, block, w_ref)
    cuts = Cuts(problem, family, dense_rows(family, rows.used, stab))
    wc = cuts.w

    def passes(x: np.ndarray) -> bool:
        """The dense check of a candidate (shape, log gain): True when it adds no cut."""
        if rows.size >= MAX_ROWS:
            return True
        return cuts.add(rows, block.evaluate(sb.controller_vector(block, x[:-1], x[-1], w_ref), 1j * wc)) == 0

    target = np.inf if incumbent is None else float(incumbent)
    search = bnb.Search(rows, st, w_ref, unstable, passes)
    search.push(search.root_lo[None].copy(), search.root_hi[None].copy(), target)
    last, history, stopped = t0, [(0, -np.inf)], "closed"
    while search.heap:
        cap = min(target, search.best)
        if search.lowest() >= cap - _tolerance(target, search.lowest()):
            break
        if time.perf_counter() - t0 >= seconds:
            stopped = "time"
        elif max_boxes is not None and search.count >= max_boxes:
            stopped = "boxes"
        elif stall and _stalled(history, cap):
            stopped = "stalled"
        if stopped != "closed":
            break
        lo, hi, tested = search.split(int(np.clip(WORK // max(rows.size, 1), 1, BATCH)))
        for x in tested[np.isfinite(tested[:, -1])][:CUT_TESTS]:  # a failing point adds the rows that exclude it
            passes(x)
        search.push(lo, hi, target)
        history.append((search.count, search.lowest()))
        if progress and time.perf_counter() - last > 2.0:
            last = time.perf_counter()
            progress(f"lower bound: {search.count} boxes, {len(search.heap)} open, {search.pruned} unstable, "
                     f"lowest {rx.DB * search.lowest():.3f} dB, relaxation {rx.DB * search.best:.3f} dB")
    cap = min(target, search.best) - TOLERANCE
    value = min(search.lowest(), cap) if np.isfinite(cap) else search.lowest()
    if not search.heap and not np.isfinite(cap):
        value = search.best  # every box is empty or unbounded: +inf (no design) or -inf (no finite bound)
    out = LowerBound(obj, float(value), "closed" if stopped == "closed" else "unfinished", search.best, search.point,
                     search.count, len(search.heap), time.perf_counter() - t0, rows.w, rows.used.size, rows.size, st,
                     len(unstable.rows), search.pruned, stopped)
    if progress:
        progress(out.describe())
    return out
