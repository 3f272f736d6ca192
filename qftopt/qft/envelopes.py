"""Linear step envelopes: the step response of T = F G P/(1 + G P H) for every plant, and of T_U, T_L.

The plant coefficients of the founding problem range from about 1e-22 to 1, so
a state space is never built from raw coefficients. For every plant the
closed-loop polynomials are formed exactly (products and sums of the
coefficients, as :func:`qftopt.qft.family.characteristic` does), the Laplace
variable is scaled, ``s = sigma z`` with ``sigma = |a_0/a_n|^(1/n)``, and the
monic, O(1)-coefficient polynomials in ``z`` become a companion state space in
the scaled time ``tau = sigma t``. Because the input is a step, the
zero-order-hold discretisation ``x[k+1] = Ad x[k] + Bd`` is exact at the
sample times, whatever the step. All plants of a model share a degree and are
propagated together (batched ``expm`` and one matrix product per time step).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..lti.design import Design
from ..lti.tf import TF
from ..problem.model import Problem, Spec
from ..problem.poly import pmul
from . import family as fam


@dataclass(frozen=True)
class StateSpace:
    """A batch of continuous systems x' = A x + B u, y = C x + D u, in seconds, from well-scaled coordinates.

    a (rows, n, n), b (rows, n), c (rows, n), d (rows,).
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray

    @property
    def order(self) -> int:
        return self.a.shape[-1]

    def zoh(self, dt: float) -> np.ndarray:
        """The exact map of one step of ``dt`` s under a held input: ``[[Ad, Bd], [0, 1]]``, (rows, n+1, n+1)."""
        rows, n = self.b.shape
        aug = np.zeros((rows, n + 1, n + 1))
        aug[:, :n, :n], aug[:, :n, n] = self.a, self.b
        return batched_expm(aug * dt)


def state_space(num: np.ndarray, den: np.ndarray) -> StateSpace:
    """Realisations of a batch of proper ``num/den`` (descending coefficients, (n_rows, m+1) and (n_rows, n+1),
    every row of ``den`` of degree n), scaled and balanced (see the module docstring)."""
    num = np.atleast_2d(np.asarray(num, dtype=float))
    den = np.atleast_2d(np.asarray(den, dtype=float))
    rows, n1 = den.shape
    n = n1 - 1
    if num.shape[1] > n1:
        raise ValueError("improper transfer function")
    num = np.concatenate([np.zeros((rows, n1 - num.shape[1])), num], axis=1)
    if n == 0:
        return StateSpace(np.zeros((rows, 0, 0)), np.zeros((rows, 0)), np.zeros((rows, 0)), num[:, 0] / den[:, 0])
    with np.errstate(divide="ignore"):
        sigma = np.abs(den[:, -1] / den[:, 0]) ** (1.0 / n)  # (rows,)
    sigma = np.where(np.isfinite(sigma) & (sigma > 0), sigma, 1.0)  # a pole at 0: no scaling
    powers = np.arange(n, -1, -1, dtype=float)  # exponent of s in each descending column
    scale = sigma[:, None] ** powers[None, :]
    lead = (den[:, :1] * sigma[:, None] ** n)
    dz = den * scale / lead  # monic in z
    nz = num * scale / lead
    d_feed = nz[:, 0]  # direct feedthrough
    c = nz[:, 1:] - d_feed[:, None] * dz[:, 1:]  # strictly proper part, descending z^(n-1) .. z^0
    # Controllable canonical form in tau = sigma t: states z^(n-1) ... 1 of the input, B = e_1.
    a = np.zeros((rows, n + 1, n + 1))
    a[:, 0, :n] = -dz[:, 1:]
    a[:, 1:n, : n - 1] += np.eye(n - 1)[None]
    a[:, 0, n] = 1.0
    a, d = _balance(a)  # the companion form is far from normal; balance it (with B) before expm
    return StateSpace(a[:, :n, :n] * sigma[:, None, None], a[:, :n, n] * sigma[:, None], c * d[:, :n], d_feed)


def propagate(phi: np.ndarray, out: np.ndarray, x: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """``steps`` steps of X <- phi X from ``x``, and the outputs ``out . X`` before each step.

    Parameters
    ----------
    phi : (rows, m, m) one step's map of the augmented state (its last component is the held input, 1).
    out : (rows, m) the output row.
    x : (rows, m) the augmented state at the first sample.

    Returns
    -------
    y : (rows, steps), x : (rows, m) the state after the last step.
    """
    y = np.empty((x.shape[0], steps))
    for k in range(steps):
        y[:, k] = np.einsum("ij,ij->i", out, x)
        x = np.einsum("ijk,ik->ij", phi, x)
    return y, x


def matrix_power(phi: np.ndarray, m: int) -> np.ndarray:
    """``phi**m`` of a stack (rows, n, n) by repeated squaring."""
    out = np.broadcast_to(np.eye(phi.shape[-1]), phi.shape).copy()
    base = phi
    while m:
        if m & 1:
            out = out @ base
        base = base @ base
        m >>= 1
    return out


def step_response(num: np.ndarray, den: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Unit-step responses of ``num/den`` for a batch of proper, stable-or-not rational functions.

    Parameters
    ----------
    num, den : (n_rows, m+1) and (n_rows, n+1) coefficients, descending powers of s; every row
        of ``den`` has the same degree n (a nonzero first column), ``m <= n``.
    t : (n_t,) uniformly spaced times from 0, s.

    Returns
    -------
    (n_rows, n_t) responses.
    """
    t = np.asarray(t, dtype=float)
    ss = state_space(num, den)
    rows, n = ss.b.shape
    if n == 0:
        return np.broadcast_to(ss.d[:, None], (rows, t.size)).copy()
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    if t.size > 1 and not np.allclose(np.diff(t), dt, rtol=1e-9, atol=1e-12 * max(1.0, abs(t[-1]))):
        raise ValueError("t must be uniformly spaced")
    if t[0] != 0:
        raise ValueError("t must start at 0")
    x0 = np.zeros((rows, n + 1))
    x0[:, n] = 1.0
    return propagate(ss.zoh(dt), np.column_stack([ss.c, ss.d]), x0, t.size)[0]


def batched_expm(a: np.ndarray, terms: int = 16) -> np.ndarray:
    """``expm`` of a stack (rows, n, n): scaling and squaring around a Taylor series, all rows at once.

    (``scipy.linalg.expm`` loops over the stack and is ~1 ms per small matrix.)
    """
    norm = float(np.max(np.abs(a).sum(axis=-1))) if a.size else 0.0
    squarings = max(0, int(np.ceil(np.log2(norm / 0.25)))) if norm > 0.25 else 0
    a = a / 2.0**squarings
    out = np.broadcast_to(np.eye(a.shape[-1]), a.shape).copy()
    term = out.copy()
    for k in range(1, terms + 1):  # remainder < 0.25^17/17! ~ 1e-25 relative
        term = term @ a / k
        out = out + term
    for _ in range(squarings):
        out = out @ out
    return out


def _balance(a: np.ndarray, sweeps: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Batched Osborne balancing: ``(D^-1 a D, d)`` with ``d`` (rows, n) positive, equal row and column norms."""
    a = a.copy()
    rows, n, _ = a.shape
    d = np.ones((rows, n))
    off = 1.0 - np.eye(n)
    for _ in range(sweeps):
        for i in range(n):
            c = np.abs(a[:, :, i] * off[:, i]).sum(axis=1)
            r = np.abs(a[:, i, :] * off[i]).sum(axis=1)
            ok = (c > 0) & (r > 0)
            f = np.where(ok, np.sqrt(np.where(ok, r, 1.0) / np.where(ok, c, 1.0)), 1.0)
            a[:, :, i] *= f[:, None]
            a[:, i, :] /= f[:, None]
            d[:, i] *= f
    return a, d


def tracking_spec(problem: Problem) -> Spec:
    """The problem's first tracking spec (the one with T_U and T_L)."""
    for spec in problem.specs:
        if spec.kind == "tracking":
            return spec
    raise ValueError(f"problem {problem.name!r} has no tracking spec")


def bound_steps(problem: Problem, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit-step responses of T_U and T_L, each shape (n_t,)."""
    spec = tracking_spec(problem)
    env = dict(problem.constants)
    out = []
    for e in (spec.upper, spec.lower):
        tf = TF.from_expr(e, env)
        out.append(step_response(tf.num[None], tf.den[None], t)[0])
    return out[0], out[1]


def closed_loop_polynomials(family: fam.PlantFamily, design: Design,
                            rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Numerator nF nG nP dH and denominator dF (dG dP dH + nG nP nH) of F G P/(1 + G P H), descending."""
    num_p, _ = family.polynomials(rows)
    h = fam.sensor_tf(family.problem)
    asc = lambda a: np.asarray(a, dtype=float)[..., ::-1]
    g, f = design.controller, design.prefilter
    num = pmul(pmul(pmul(asc(f.num)[None], asc(g.num)[None]), asc(num_p)), h.den.reshape(1, -1))
    char = asc(fam.characteristic(family, g, rows))
    den = pmul(asc(f.den)[None], char)
    return _trim_desc(num[..., ::-1]), _trim_desc(den[..., ::-1])


def _trim_desc(a: np.ndarray) -> np.ndarray:
    """Drop leading (highest-power) columns that are zero in every row."""
    nz = np.nonzero(np.any(a != 0, axis=0))[0]
    return a[:, nz[0]:] if nz.size else a[:, -1:]


def family_steps(family: fam.PlantFamily, design: Design, t: np.ndarray) -> np.ndarray:
    """Step responses of F G P/(1 + G P H) for every row of ``family``, shape (n_plants, n_t).

    Rows are grouped by model (one closed-loop degree each); no loop over plants.
    """
    out = np.empty((family.size, np.asarray(t).size))
    for k in range(len(family.problem.plants)):
        rows = np.nonzero(family.model == k)[0]
        if rows.size:
            num, den = closed_loop_polynomials(family, design, rows)
            out[rows] = step_response(num, den, t)
    return out


@dataclass
class EnvelopeReport:
    """Result of :func:`envelopes`. Excursions are in units of the step (1 = the step size)."""

    t: np.ndarray  # (n_t,) s
    upper: np.ndarray  # (n_t,) step response of T_U
    lower: np.ndarray  # (n_t,) step response of T_L
    responses: np.ndarray  # (n_plants, n_t)
    within: np.ndarray  # (n_plants,) bool: the whole response lies between the bounds (within tol)
    worst_excursion: float  # max over plants and t of max(y - y_U, y_L - y); <= 0 inside
    worst_time: float  # s
    worst_plant: str
    worst_parameters: dict
    tolerance: float

    @property
    def ok(self) -> bool:
        return bool(np.all(self.within))

    def to_dict(self) -> dict:
        return {
            "ok": self.ok, "n_plants": int(self.within.size), "plants_within": int(self.within.sum()),
            "worst_excursion": self.worst_excursion, "worst_time": self.worst_time,
            "worst_plant": self.worst_plant, "worst_parameters": self.worst_parameters,
            "tolerance": self.tolerance, "duration": float(self.t[-1]),
            "overshoot_max": float(self.responses.max() - 1.0),
        }


def envelopes(problem: Problem, design: Design, family: fam.PlantFamily | None = None,
              duration: float = 5.0, dt: float = 2e-3, tolerance: float = 1e-3) -> EnvelopeReport:
    """Step responses of every plant against the T_U / T_L step envelopes (the paper's "within bounds").

    Parameters
    ----------
    family : plants (default: the check family, ``check_parameter_points`` per parameter).
    duration, dt : time grid, s.
    tolerance : an excursion up to this (fraction of the step) still counts as within.
    """
    family = family or fam.build(problem, problem.grid.check_parameter_points)
    t = np.arange(0.0, duration + dt / 2, dt)
    up, lo = bound_steps(problem, t)
    y = family_steps(family, design, t)
    exc = np.maximum(y - up[None], lo[None] - y)
    row, k = np.unravel_index(int(np.argmax(exc)), exc.shape)
    return EnvelopeReport(
        t=t, upper=up, lower=lo, responses=y, within=exc.max(axis=1) <= tolerance,
        worst_excursion=float(exc[row, k]), worst_time=float(t[k]), worst_plant=family.model_name(int(row)),
        worst_parameters=family.parameters_of(int(row)), tolerance=tolerance,
    )


def format_envelopes(rep: EnvelopeReport, title: str) -> str:
    d = rep.to_dict()
    params = ", ".join(f"{k}={v:.4g}" for k, v in d["worst_parameters"].items())
    verdict = "all within" if rep.ok else "NOT all within"
    return "\n".join([
        f"{title}: linear step envelopes over {d['duration']:.3g} s",
        (f"  {d['plants_within']}/{d['n_plants']} plants within T_L <= y <= T_U (tolerance {rep.tolerance:g}): "
        f"{verdict}"),
        (f"  worst excursion {d['worst_excursion']:+.4g} (fraction of the step) at t = {d['worst_time']:.3f} s,"
        f" plant {d['worst_plant']} ({params})"),
        f"  largest overshoot over the family {100 * d['overshoot_max']:.2f} %",
    ])
