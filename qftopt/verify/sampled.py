"""Independent certification of a design over the whole parameter box.

The certifier shares the formulas (expression trees, :mod:`qftopt.qft.specs`) with the NLP but nothing of
its working set. It evaluates every plant of the check family at every check frequency, refines the
worst points between grid frequencies, and then searches the parameter box between the grid's plants
(:mod:`qftopt.verify.boxsearch`): a design passes only if the worst point of the box holds. It takes the
closed-loop poles of every grid plant and of every plant that the box search returns, and a closed
loop counts as stable only if every pole has real part <= -``problem.grid.min_decay``.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np

from ..lti.design import Design
from ..lti.tf import TF
from ..problem.model import Problem
from ..problem.poly import NotRational
from ..qft import dense
from ..qft import family as fam
from . import boxsearch as bx
from . import sampledloop, timedomain
from .ascent import ascend

CHUNK = 256  # plants per block of the pole computation
TOLERANCE = 1e-9  # relative (magnitude specs) or dB (tracking); absorbs round-off where |T| = bounds = 1 at DC
HF_TOLERANCE = 1e-6  # relative, on max_hf_gain: the NLP holds that linear constraint to IPOPT's constraint
# tolerance (1e-7 in log units) with no margin, and a design at the bound is at it to that tolerance
RESOLVE = 5.0  # a closed-loop pole with |Re p| < RESOLVE * (grid spacing at Im p) is a resonance to search
MAX_WINDOWS = 400  # at most this many resonance windows (the least damped first)
WINDOW_SAMPLES = 41  # frequencies per resonance window before its search


@dataclass
class SpecResult:
    """One spec's certificate. ``worst``/``at`` are the overall worst, the larger of the grid's and the box's.

    Values are max |f| (constant bound), max |f|/|W| (frequency-weighted bound) or the max dB excess
    (tracking); a location is ``{"plant": model name, "parameters": {name: value}, "frequency": rad/s}``.
    """

    kind: str
    name: str
    worst: float
    bound: float
    ok: bool
    margin_db: float  # positive: inside the bound by that much
    at: dict
    grid_worst: float  # over the check family, refined between grid frequencies
    grid_at: dict
    box_worst: float | None = None  # over the parameter box; None when the box search is off
    box_at: dict | None = None
    proof: str | None = None  # the interval proof's outcome ("proved", "unresolved", "violated"); None: not run
    left: float | None = None  # the fraction of box x band the proof left unresolved

    @property
    def status(self) -> str:
        """"violated", "proved" (by the interval proof) or "verified" (sampled only, or the proof not closed)."""
        return "violated" if not self.ok else "proved" if self.proof == "proved" else "verified"


@dataclass
class Report:
    """The certificate of a design: the sampled check, and the interval proof when it ran (:mod:`.verdict`).

    ``ok``: nothing violated (every spec, the closed loops, the prefilter's poles, max_hf_gain), by the sampled check
    and by the proof; ``status`` says how far that is established.
    """

    ok: bool
    stable: bool  # every closed-loop pole (grid plants and box-search plants) has real part <= -min_decay
    max_closed_loop_real_part: float
    unstable_plants: int  # plants (grid and box search) with a pole of real part > -min_decay; -1: not computed
    specs: list[SpecResult]
    n_plants: int
    n_frequencies: int
    seconds: float
    prefilter_stable: bool = True
    hf_gain_ok: bool = True  # every max_hf_gain of the problem file holds (lim s^r G, lim s^r F)
    notes: list[str] = field(default_factory=list)
    min_decay: float = 0.0  # rad/s
    slowest_pole: dict | None = None  # {"real", "imag", "plant", "parameters"}: the pole of largest real part
    box: dict | None = None  # {"searches", "plants", "seconds", "skipped"} of the box search; None when it is off
    sampled_loop: dict | None = None  # a sampled loop: its margins beside the continuous loop's (verify.sampledloop)
    time_domain: list[dict] = field(default_factory=list)  # per step spec, the envelope check (verify.timedomain)
    proof: dict | None = None  # :meth:`qftopt.verify.rigorous.RigorousReport.to_dict` when the proof ran

    @property
    def status(self) -> str:
        """"proved": the interval proof closed every spec and closed-loop stability over the whole box and band,
        and the exact checks (the prefilter's poles, max_hf_gain) hold, and there is no step envelope (checked on
        samples of time only); "verified": the sampled check (dense grid and box search) passed, the proof did not
        close or did not run; "violated": a point fails."""
        if not self.ok:
            return "violated"
        return "proved" if self.proof is not None and self.proof["ok"] and not self.time_domain else "verified"

    def to_dict(self) -> dict:
        out = asdict(self)
        out["status"] = self.status
        for d, r in zip(out["specs"], self.specs):
            d["status"] = r.status
        return out

    def binding(self) -> list[SpecResult]:
        return [r for r in self.specs if not r.ok]


def spec_values(spec, family: fam.PlantFamily, design, w: np.ndarray, rows: np.ndarray,
                H: np.ndarray | None = None) -> np.ndarray:
    """Excess (:func:`qftopt.verify.boxsearch.excess`) for ``rows`` x ``w``, shape (n_rows, n_freq).

    ``design`` is a :class:`Design` or a pair of callables ``(G, F)`` (see :class:`qftopt.verify.boxsearch.Responses`).
    """
    w = np.atleast_1d(w)
    loop = bx.grid_loop(family, bx.Responses.of(design, family.problem), w, rows, H, spec.kind == "disturbance")
    return bx.excess(spec, loop, w, family.problem.constants)


def reported(spec, excess: float) -> tuple[float, float, float]:
    """(worst, bound, margin_db) from a relative or dB excess."""
    if spec.kind == "tracking":
        return excess, 0.0, -excess
    b = spec.bound_value()
    ratio = excess + 1.0
    margin = -20 * np.log10(ratio) if ratio > 0 else np.inf
    if b is None:  # frequency-weighted bound: report the normalised |f|/|W| against 1
        return ratio, 1.0, margin
    return ratio * b, b, margin


def certify(problem: Problem, design: Design, family: fam.PlantFamily | None = None,
            frequencies: np.ndarray | None = None, progress=None, box: bool = True,
            store: dense.Responses | None = None) -> Report:
    """Check every spec over the check family at every check frequency, then over the parameter box.

    Parameters
    ----------
    family : the plant set (default: the problem's check family, ``check_parameter_points``).
    frequencies : rad/s, increasing (default: the problem's check grid); their range bounds the box search.
    progress : optional callable(str) for long runs.
    box : also search the parameter box between the grid's plants (:func:`qftopt.verify.boxsearch.search`) and take
        the closed-loop poles of the plants it returns; the design passes only if the box's worst holds.
    store : the family's plant responses at the check frequencies, when they were kept (the synthesis screen's,
        :class:`qftopt.qft.dense.Responses`); evaluated block by block otherwise. The same expression trees give
        both: the store saves the evaluation, not a step of the check.
    """
    t0 = time.perf_counter()
    family = family or fam.build(problem, problem.grid.check_parameter_points)
    w = np.asarray(problem.grid.check if frequencies is None else frequencies, dtype=float)
    responses = bx.Responses.of(design, problem)
    min_decay = problem.grid.min_decay
    if store is not None and (store.family.size != family.size or not np.array_equal(store.w, w)):
        raise ValueError("certify: the stored responses are of another family or grid")
    scanned = bx.scan(problem, family, responses, w, progress, store=store)
    row_max, row_arg = scanned.row_max, scanned.row_arg
    sampled_loop = None if problem.sampling is None else sampledloop.cost(problem, design, family, w, store,
                                                                          row_max, row_arg)
    poles = _poles(family, design.controller, min_decay, w)
    grid = [_grid_worst(spec, family, design, w, row_max[k], row_arg[k], poles.windows)
            for k, spec in enumerate(problem.specs)]
    found = bx.search(problem, responses, family, scanned, extra=grid) if box else None
    notes = list(poles.notes)
    if found is not None and poles.rational:
        extra = _poles(found.plants, design.controller, min_decay)
        if extra.unstable:
            where = extra.slowest or {"plant": "?", "parameters": {}}
            params = ", ".join(f"{k}={v:.4g}" for k, v in where["parameters"].items())
            notes.append(f"{extra.unstable} of {found.plants.size} plants of the box search between grid points "
                         f"have a pole with real part > -{min_decay:.3g}, e.g. {where['plant']} ({params})")
        poles = poles.join(extra)
    steps = timedomain.check(problem, design, family if found is None else bx.join(problem, [family, found.plants]))
    results = []
    for k, spec in enumerate(problem.specs):
        g = grid[k]
        b = None if found is None else max([g, *found.maxima[k][:1]], key=lambda p: p.excess)  # g is a box point
        top = g if b is None else b
        worst, bound, margin = reported(spec, top.excess)
        results.append(SpecResult(
            kind=spec.kind, name=spec.label, worst=float(worst), bound=float(bound),
            ok=bool(top.excess <= TOLERANCE), margin_db=float(margin), at=_at(problem, top),
            grid_worst=float(reported(spec, g.excess)[0]), grid_at=_at(problem, g),
            box_worst=None if b is None else float(reported(spec, b.excess)[0]),
            box_at=None if b is None else _at(problem, b),
        ))
    f_stable = bool(np.all(design.prefilter.poles.real < 0))
    if not f_stable:
        notes.append("the prefilter has a pole in the closed right half-plane")
    hf_ok = True
    for label, st, tf in (("controller", problem.controller, design.controller),
                          ("prefilter", problem.prefilter, design.prefilter)):
        if st.max_hf_gain is not None:
            k = hf_limit(tf, st.relative_degree)
            if not k <= st.max_hf_gain * (1 + HF_TOLERANCE):
                hf_ok = False
                notes.append(f"[{label}] max_hf_gain: lim s^{st.relative_degree} {label[0].upper()}(s) = {k:.6g} "
                             f"> {st.max_hf_gain:g}")
    stable = poles.stable
    return Report(
        ok=bool(all(r.ok for r in results) and stable and f_stable and hf_ok and all(c.ok for c in steps)),
        stable=stable, max_closed_loop_real_part=poles.max_re, unstable_plants=poles.unstable, specs=results,
        n_plants=family.size, n_frequencies=int(w.size), seconds=time.perf_counter() - t0,
        prefilter_stable=f_stable, hf_gain_ok=hf_ok, notes=notes, min_decay=float(min_decay), slowest_pole=poles.slowest,
        box=None if found is None else {"searches": found.searches, "plants": found.plants.size,
                                        "seconds": found.seconds, "skipped": found.skipped},
        sampled_loop=sampled_loop, time_domain=[c.to_dict() for c in steps],
    )


def hf_limit(tf: TF, r: int) -> float:
    """|lim s^r T(s)| as s -> infinity for ``r``, the structure's relative degree: |gain| when the design has
    that relative degree, 0 when it rolls off faster, inf when slower."""
    if tf.relative_degree > r:
        return 0.0
    return float(abs(tf.gain)) if tf.relative_degree == r else float("inf")


def _at(problem: Problem, p: bx.BoxPoint) -> dict:
    return {"plant": problem.plants[p.model].name, "parameters": dict(p.parameters), "frequency": float(p.frequency)}


def _grid_worst(spec, family, design, w, row_max, row_arg, windows) -> bx.BoxPoint:
    """The worst point of the grid plants, refined in frequency.

    The worst grid pair, then local searches in frequency (:func:`qftopt.verify.ascent.ascend`, all at once) between
    the grid neighbours of the three worst plants' worst frequencies, and in the resonance windows (peaks narrower
    than the grid, in plants not worst on the grid) whose 41 samples beat the grid's worst.
    """
    row = int(np.argmax(row_max))
    excess, wk = float(row_max[row]), float(w[row_arg[row]])
    if not np.isfinite(excess):
        return bx.BoxPoint(int(family.model[row]), family.parameters_of(row), wk, excess)
    starts = []  # (row, start, lower end, upper end) in rad/s
    for r in np.argsort(row_max)[-3:]:
        v = spec_values(spec, family, design, w, np.array([r]))[0]
        j = int(np.argmax(v))
        starts.append((int(r), w[j], w[max(j - 1, 0)], w[min(j + 1, w.size - 1)]))
    if windows:
        local = np.array([np.linspace(lo, hi, WINDOW_SAMPLES) for _, lo, hi in windows])
        rows = np.array([r for r, _, _ in windows])
        v = _pair_excess(spec, family, design, np.repeat(rows, WINDOW_SAMPLES), local.ravel()).reshape(local.shape)
        j = np.argmax(v, axis=1)
        i = np.arange(rows.size)
        top, beats = v[i, j], np.isfinite(v[i, j]) & (v[i, j] > excess)
        for k in np.nonzero(beats)[0]:
            starts.append((int(rows[k]), local[k, j[k]], local[k, max(j[k] - 1, 0)],
                           local[k, min(j[k] + 1, WINDOW_SAMPLES - 1)]))
        if beats.any():
            k = int(np.argmax(np.where(beats, top, -np.inf)))
            excess, row, wk = float(top[k]), int(rows[k]), float(local[k, j[k]])
    # the plant's row rides along as a held coordinate, so that the lockstep ascent's calls know it
    rows, z0, lo, hi = (np.array(c, dtype=float) for c in zip(*starts))
    z0, lo, hi = (np.column_stack([rows, np.log(c)]) for c in (z0, lo, hi))
    with np.errstate(all="ignore"):
        z, value = ascend(lambda z: _finite(_pair_excess(spec, family, design, np.rint(z[:, 0]).astype(int),
                                                         np.exp(z[:, 1]))), z0, lo, hi)
    k = int(np.argmax(value))
    if value[k] > excess:
        excess, row, wk = float(value[k]), int(rows[k]), float(np.clip(np.exp(z[k, 1]), np.exp(lo[k, 1]),
                                                                           np.exp(hi[k, 1])))
    return bx.BoxPoint(int(family.model[row]), family.parameters_of(row), wk, excess)


def _pair_excess(spec, family: fam.PlantFamily, design, rows: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The excess of plant ``rows[i]`` of ``family`` at ``w[i]`` (rad/s), shape (n,)."""
    sub = bx.points_family(family.problem, family.model[rows], {k: v[rows] for k, v in family.values.items()})
    loop = bx.pair_loop(sub, bx.Responses.of(design, family.problem), w, spec.kind == "disturbance")
    return bx.excess(spec, loop, w, family.problem.constants)


def _finite(v: np.ndarray) -> np.ndarray:
    """Clamp -inf (outside the spec's band) and nan so that the search's arithmetic stays finite."""
    return np.clip(np.nan_to_num(v, nan=1e300), -1e300, 1e300)


def _resonances(poles: np.ndarray, rows: np.ndarray, w: np.ndarray) -> list[tuple[float, int, float, float]]:
    """(damping / grid spacing, row, lo, hi) for closed-loop poles too lightly damped for the grid to resolve."""
    p = poles.reshape(-1)
    r = np.repeat(rows, poles.shape[1])
    om, sig = p.imag, np.abs(p.real)
    ok = np.isfinite(p) & (om > 0) & (om >= w[0]) & (om <= w[-1])
    p, r, om, sig = p[ok], r[ok], om[ok], sig[ok]
    j = np.clip(np.searchsorted(w, om), 1, w.size - 1)
    delta = w[j] - w[j - 1]
    flag = sig < RESOLVE * delta
    half = 3 * sig[flag] + 2 * delta[flag]
    return list(zip((sig / delta)[flag].tolist(), r[flag].tolist(),
                    np.maximum(w[0], om[flag] - half).tolist(), np.minimum(w[-1], om[flag] + half).tolist()))


@dataclass
class _Poles:
    """The closed-loop poles of a set of plants against the rule Re p <= -min_decay."""

    max_re: float  # the largest real part (nan if poles could not be computed)
    unstable: int  # plants with a pole of real part > -min_decay (-1: not computed)
    slowest: dict | None  # the pole of largest real part and its plant
    windows: list = field(default_factory=list)  # (row, lo, hi): resonance windows to refine
    notes: list = field(default_factory=list)
    rational: bool = True

    @property
    def stable(self) -> bool:
        return self.rational and self.unstable == 0

    def join(self, other: _Poles) -> _Poles:
        slow = max((p for p in (self.slowest, other.slowest) if p), key=lambda p: p["real"], default=None)
        return _Poles(float(np.max([self.max_re, other.max_re])), self.unstable + other.unstable, slow, self.windows,
                      self.notes + other.notes, self.rational and other.rational)


def _poles(family: fam.PlantFamily, controller: TF, min_decay: float, w: np.ndarray | None = None) -> _Poles:
    """Roots of 1 + G P H for every plant of ``family``; with ``w``, also the resonance windows on that grid."""
    if family.size == 0:
        return _Poles(-np.inf, 0, None)
    maxre = np.empty(family.size)
    windows, slow = [], (-np.inf, 0, 0j)  # (real part, row, pole)
    try:
        for start in range(0, family.size, CHUNK):
            rows = np.arange(start, min(family.size, start + CHUNK))
            poles = fam.closed_loop_poles(family, controller, rows)
            re = np.where(np.isnan(poles.real), -np.inf, poles.real)
            none = np.all(np.isnan(poles.real), axis=1) & (poles.shape[1] > 0)  # the zero polynomial: ill-posed
            maxre[rows] = np.where(none, np.nan, re.max(axis=1, initial=-np.inf))
            i, j = np.unravel_index(np.argmax(re), re.shape) if re.size else (0, 0)
            if re.size and re[i, j] > slow[0]:
                slow = (float(re[i, j]), int(rows[i]), complex(poles[i, j]))
            if w is not None:
                windows += _resonances(poles, rows, w)
    except NotRational:
        return _delay_poles(family, controller, min_decay)
    windows = [(int(r), lo, hi) for _, r, lo, hi in sorted(windows)[:MAX_WINDOWS]]
    slowest = None if not np.isfinite(slow[0]) else {
        "real": slow[0], "imag": abs(slow[2].imag), "plant": family.model_name(slow[1]),
        "parameters": family.parameters_of(slow[1])}
    return _Poles(float(np.max(maxre)), int(np.sum(~(maxre <= -min_decay))), slowest, windows)


def _delay_poles(family: fam.PlantFamily, controller: TF, min_decay: float) -> _Poles:
    """Stability of delay loops by the argument principle (:mod:`qftopt.verify.delay`); no pole list."""
    from . import delay as ds

    h = fam.sensor_tf(family.problem)
    try:
        count = ds.unstable_roots(family, controller, (h.num[::-1], h.den[::-1]), min_decay)
    except NotRational as exc:
        note = f"closed-loop stability of this delay plant cannot be decided ({exc})"
        return _Poles(float("nan"), -1, None, notes=[note], rational=False)
    bad = np.nonzero(count.roots != 0)[0]
    notes = [(f"delay loops: stability by the argument principle over {family.size} plants (roots of 1 + L at "
              f"Re s > -{count.delta:.3g} counted; no pole list)")]
    unproven = [i for i in bad if count.roots[i] < 0]
    if unproven:
        i = unproven[0]
        notes.append(f"{len(unproven)} delay loops not decided, e.g. {family.model_name(i)} "
                     f"({', '.join(f'{k}={v:.4g}' for k, v in family.parameters_of(i).items())}): {count.why[i]}")
    slowest = None
    if bad.size:
        i = int(bad[0])
        slowest = {"real": float("nan"), "imag": float("nan"), "plant": family.model_name(i),
                   "parameters": family.parameters_of(i)}
    return _Poles(float("nan"), int(bad.size), slowest, notes=notes)
