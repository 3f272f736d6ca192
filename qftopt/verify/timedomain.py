"""The certificate's time-domain check of ``kind = "step"`` specs: every plant's step response inside the envelope.

A step spec is certified in the frequency domain as a tracking spec between the T_U and T_L fitted to its
numbers (:mod:`qftopt.problem.stepmodels`). That does not imply the numbers: a T between |T_L| and |T_U| can
overshoot more, or settle later, than both. So the unit step response of T = F G P/(1 + G P H) of every plant of
the check family and of every plant the box search returned is checked against the envelope of
:meth:`qftopt.problem.model.StepSpec.envelope` as well, and the report shows both.

The responses are exact at their sample times: the continuous loop's by the zero-order-hold map of a scaled,
balanced realisation (:mod:`qftopt.qft.envelopes`; a step input is held exactly), a sampled loop's by its discrete
closed loop at the sample instants (:mod:`qftopt.qft.sampling`). Two segments: up to twice the settling time
FINE samples (finer where a closed-loop pole of damping below 0.5 rings: a quarter radian of its frequency per
step), then TAIL samples up to TAIL_DECAYS time constants of the slowest closed-loop pole (at most MAX_SPAN
settling times), so that a slow tail that leaves the band late is seen. Between samples the response is not
checked.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..lti.tf import TF
from ..problem.model import Problem, Spec
from ..problem.poly import NotRational
from ..qft import envelopes as env
from ..qft import family as fam
from ..qft import sampling

TOLERANCE = 1e-6  # of the step: an excursion up to this counts as inside
FINE = 4000  # samples up to twice the settling time
MAX_FINE = 40_000
TAIL = 2000  # samples of the tail
TAIL_DECAYS = 12.0  # the tail ends where the slowest mode has decayed by exp(-12)
MAX_SPAN = 200.0  # settling times: the tail never goes beyond
RINGING = 0.5  # a closed-loop pole of lower damping sets the fine step


@dataclass
class StepCheck:
    """One step spec's time-domain check. Excursions are fractions of the step (> 0: outside the envelope)."""

    name: str
    ok: bool
    upper: str  # T_U, as fitted
    lower: str  # T_L
    n_plants: int
    plants_within: int
    worst_excursion: float
    worst_time: float  # s
    worst_plant: str
    worst_parameters: dict
    overshoot: float  # % the largest overshoot over the plants
    settling_time: float  # s the latest settling into the band over the plants (inf: not settled in the span)
    span: float  # s, the time covered
    samples: int
    note: str = ""

    def to_dict(self) -> dict:
        return asdict(self)


def step_specs(problem: Problem) -> list[Spec]:
    return [s for s in problem.specs if s.step is not None]


def check(problem: Problem, design, family: fam.PlantFamily) -> list[StepCheck]:
    """The envelope of every step spec over the plants of ``family`` (the check family and the box search's)."""
    specs = step_specs(problem)
    if not specs:
        return []
    out = []
    for spec in specs:
        try:
            t, y, note = _responses(problem, design, family, spec.step.settling_time)
        except NotRational:
            out.append(_unchecked(problem, spec, family))
            continue
        out.append(_judge(problem, spec, family, t, y, note))
    return out


def _unchecked(problem: Problem, spec: Spec, family: fam.PlantFamily) -> StepCheck:
    """A loop with a pure delay has no rational closed loop to step: the envelope is not checked, so not passed."""
    env_ = dict(problem.constants)
    nan = float("nan")
    return StepCheck(spec.label, False, TF.from_expr(spec.upper, env_).describe(),
                     TF.from_expr(spec.lower, env_).describe(), family.size, 0, nan, nan, "", {}, nan, nan, 0.0, 0,
                     note="not checked: a plant has a pure delay, and the step response of a delay loop is not "
                          "computed (only rational loops are)")


def _responses(problem: Problem, design, family: fam.PlantFamily, ts: float) -> tuple[np.ndarray, np.ndarray, str]:
    """Sample times (n_t,) and unit step responses (n_plants, n_t) over [0, span], and a note."""
    if problem.sampling is not None:
        return _sampled(problem, design, family, ts)
    systems, eig = [], []
    for k in range(len(problem.plants)):
        rows = np.nonzero(family.model == k)[0]
        if rows.size:
            ss = env.state_space(*env.closed_loop_polynomials(family, design, rows))
            systems.append((rows, ss))
            eig.append(np.linalg.eigvals(ss.a).ravel() if ss.order else np.zeros(0))
    lam = np.concatenate(eig)
    ringing = lam[(np.abs(lam.imag) > 0) & (-lam.real < RINGING * np.abs(lam))]
    dt = 2 * ts / FINE
    if ringing.size:
        dt = max(min(dt, 0.25 / float(np.max(np.abs(ringing.imag)))), 2 * ts / MAX_FINE)
    n_fine = math.ceil(2 * ts / dt)
    tail_dt, note = _tail(lam.real, 2 * ts, ts)
    t = np.concatenate([np.arange(n_fine) * dt, n_fine * dt + np.arange(TAIL) * tail_dt])
    y = np.empty((family.size, t.size))
    for rows, ss in systems:
        x = np.zeros((rows.size, ss.order + 1))
        x[:, -1] = 1.0
        out_row = np.column_stack([ss.c, ss.d])
        y[rows, :n_fine], x = env.propagate(ss.zoh(dt), out_row, x, n_fine)
        y[rows, n_fine:], _ = env.propagate(ss.zoh(tail_dt), out_row, x, TAIL)
    return t, y, note


def _tail(real_parts: np.ndarray, start: float, ts: float) -> tuple[float, str]:
    """The tail's step (s), from ``start`` to TAIL_DECAYS time constants of the slowest decay rate (at most
    MAX_SPAN settling times), and a note when that cuts it short."""
    slow = -float(np.max(real_parts[np.isfinite(real_parts)], initial=-np.inf))
    want = start + TAIL_DECAYS / slow if slow > 0 else math.inf
    span = min(MAX_SPAN * ts, want)
    note = "" if span == want else f"the slowest closed-loop mode (decay rate {slow:.3g} 1/s) is checked to {span:.4g} s"
    return max(span - start, ts) / TAIL, note


def _sampled(problem: Problem, design, family: fam.PlantFamily, ts: float) -> tuple[np.ndarray, np.ndarray, str]:
    """As :func:`_responses`, at the sample instants of the sampled loop."""
    T = problem.sampling.ts
    stride = max(1, math.ceil(2 * ts / T / MAX_FINE))
    n_fine = math.ceil(2 * ts / (T * stride))
    poles = fam.closed_loop_poles(family, design.controller)
    span_dt, note = _tail(poles.real.ravel(), n_fine * stride * T, ts)
    tail_stride = max(1, round(span_dt / T))
    t = np.concatenate([np.arange(n_fine) * stride * T, (n_fine * stride + np.arange(TAIL) * tail_stride) * T])
    y = sampling.family_steps(family, design, [(n_fine, stride), (TAIL, tail_stride)])
    note = "; ".join(n for n in (note, f"a sampled loop: checked at its sample instants (T = {T:g} s)") if n)
    return t, y, note


def _judge(problem: Problem, spec: Spec, family: fam.PlantFamily, t: np.ndarray, y: np.ndarray,
           note: str) -> StepCheck:
    lo, hi = spec.step.envelope(t)
    with np.errstate(invalid="ignore"):
        exc = np.maximum(y - hi[None], lo[None] - y)
    exc = np.where(np.isnan(exc), np.inf, exc)
    row, k = np.unravel_index(int(np.argmax(exc)), exc.shape)
    band = spec.step.settling_band / 100
    outside = np.abs(y - 1.0) > band
    last = np.where(outside.any(axis=1), t.size - 1 - np.argmax(outside[:, ::-1], axis=1), -1)
    settle = float("inf") if np.any(last == t.size - 1) else float(t[min(int(last.max()) + 1, t.size - 1)])
    env_ = dict(problem.constants)
    return StepCheck(
        name=spec.label, ok=bool(exc.max() <= TOLERANCE),
        upper=TF.from_expr(spec.upper, env_).describe(), lower=TF.from_expr(spec.lower, env_).describe(),
        n_plants=family.size, plants_within=int(np.sum(exc.max(axis=1) <= TOLERANCE)),
        worst_excursion=float(exc[row, k]), worst_time=float(t[k]), worst_plant=family.model_name(int(row)),
        worst_parameters=family.parameters_of(int(row)), overshoot=float(100 * max(0.0, np.nanmax(y) - 1.0)),
        settling_time=settle, span=float(t[-1]), samples=int(t.size), note=note)
