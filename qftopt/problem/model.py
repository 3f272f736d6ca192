"""The problem model: frozen dataclasses that :mod:`qftopt.problem.loader` validates TOML files into."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from types import MappingProxyType

import numpy as np

from . import expr as ex

SPEC_KINDS = {
    "stability": "|L/(1+L)|",
    "sensitivity": "|1/(1+L)|",
    "tracking": "|F G P/(1+L)|",
    "input_disturbance": "|P/(1+L)|",
    "control_effort": "|G/(1+L)|",
    "noise_effort": "|G H/(1+L)|",
    "disturbance": "|Pd/(1+L)|",
}
TRACKING_MODES = ("joint", "spread")
OBJECTIVES = ("hf_gain", "gain_at", "noise_effort", "nearest_reference")


@dataclass(frozen=True)
class Parameter:
    name: str
    min: float
    max: float
    nominal: float
    spacing: str = "linear"

    def grid(self, points: int) -> np.ndarray:
        """``points`` values from min to max (just the nominal if the range is a point)."""
        if self.min == self.max or points == 1:
            return np.array([self.nominal if points == 1 else self.min])
        if self.spacing == "log":
            return np.geomspace(self.min, self.max, points)
        return np.linspace(self.min, self.max, points)


@dataclass(frozen=True)
class PlantModel:
    name: str
    tf: ex.Expr
    disturbance: ex.Expr | None
    text: str

    @property
    def parameters(self) -> frozenset[str]:
        """Names of the uncertain parameters the model's transfer function uses."""
        return self.tf.names() | (self.disturbance.names() if self.disturbance else frozenset())


@dataclass(frozen=True)
class StepSpec:
    """The numbers of a ``kind = "step"`` spec: percent of the unit step, and seconds.

    They define the envelope of the unit step response (:meth:`envelope`); the loader fits T_U and T_L to them
    (:mod:`qftopt.problem.stepmodels`), and the spec is a tracking spec between those.
    """

    overshoot: float  # %: y <= 1 + overshoot/100 at all times
    settling_time: float  # s: from then on |y - 1| <= settling_band/100
    settling_band: float = 2.0  # %
    rise_time: float | None = None  # s: from then on y >= 0.9 (None: no rise-time number)
    steady_state_error: float = 0.0  # %: T(0) >= 1 - steady_state_error/100

    def envelope(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) bounds of the unit step response at times ``t`` (s), each of the shape of ``t``.

        Before ``rise_time`` the response has no lower bound (-inf); before ``settling_time`` the upper bound is
        the overshoot, from then on the band (or the overshoot, if that is tighter).
        """
        t = np.asarray(t, dtype=float)
        settled = t >= self.settling_time
        b, mp = self.settling_band / 100, self.overshoot / 100
        upper = np.where(settled, 1 + min(mp, b), 1 + mp)
        rise = self.settling_time if self.rise_time is None else self.rise_time
        lower = np.where(settled, 1 - b, np.where(t >= rise, RISE_LEVEL, -np.inf))
        return lower, upper


RISE_LEVEL = 0.9  # the rise time is when the step response has reached this fraction of the step


@dataclass(frozen=True)
class Spec:
    kind: str
    index: int
    bound: ex.Expr | None  # magnitude bound (number or weight in s); None for tracking
    upper: ex.Expr | None = None
    lower: ex.Expr | None = None
    min_frequency: float = 0.0
    max_frequency: float = math.inf
    name: str = ""
    mode: str = "joint"  # tracking only: "joint" (F and G in one NLP) or "spread" (G by the spread, then F)
    step: StepSpec | None = None  # a step spec: the numbers that T_U and T_L (kind "tracking") were fitted to

    @property
    def label(self) -> str:
        return self.name or f"{'step' if self.step else self.kind}[{self.index}]"

    def bound_value(self) -> float | None:
        """The bound as a number when it is constant, else None."""
        return self.bound.value if isinstance(self.bound, ex.Num) else None


@dataclass(frozen=True)
class Grid:
    """Frequency grids (rad/s), parameter points per parameter, and the stability margin.

    ``min_decay`` (rad/s): a closed loop counts as stable only if every pole has real part <= -min_decay.
    A problem file's default is 1e-3 times the lowest design frequency (:func:`qftopt.problem.loader.from_dict`).
    """

    design: tuple[float, ...]
    check: tuple[float, ...]
    parameter_points: int
    check_parameter_points: int
    min_decay: float = 0.0


@dataclass(frozen=True)
class Sampling:
    """How a block runs on the computer: every ``ts`` seconds, Tustin's map prewarped at ``prewarp`` rad/s (None:
    c = 2/ts). ``hold``: the zero-order hold and one sample of computation delay follow the block (the
    controller; not the prefilter, whose output the controller reads in the same sample)."""

    ts: float
    prewarp: float | None = None
    hold: bool = True

    @property
    def nyquist(self) -> float:
        """pi/ts, rad/s."""
        return math.pi / self.ts


@dataclass(frozen=True)
class Structure:
    integrators: int = 0
    real_zeros: int = 0
    real_poles: int = 0
    complex_zeros: int = 0
    complex_poles: int = 0
    box: tuple[float, float] = (0.01, 10000.0)
    damping: tuple[float, float] = (0.2, 1.0)  # lightly damped pairs make peaks narrower than any grid
    dc_gain: float | None = None  # fixed DC gain (prefilter), None = free gain
    max_hf_gain: float | None = None  # upper bound on lim s^r G(s), r the relative degree
    sampling: Sampling | None = None  # a sampled block ([controller] sample_time); None: continuous

    @property
    def relative_degree(self) -> int:
        return (self.integrators + self.real_poles + 2 * self.complex_poles) - (
            self.real_zeros + 2 * self.complex_zeros
        )


@dataclass(frozen=True)
class Objective:
    minimize: str = "hf_gain"
    frequency: float | None = None
    high_frequency: float | None = None


@dataclass(frozen=True)
class Reference:
    """A published or hand-made design: ``[reference]`` (named "reference") or one of ``[[references]]``."""

    controller: ex.Expr
    prefilter: ex.Expr
    controller_text: str
    prefilter_text: str
    name: str = "reference"
    source: str = ""


@dataclass(frozen=True)
class Problem:
    """A validated problem file: the plant family, the sensor, the grids, the specs, the structures of G and F, the
    objective and the reference designs. Frozen; :meth:`replace` gives a variant validated as a file would be.
    Read one with :func:`qftopt.load_problem`."""

    name: str
    description: str
    constants: Mapping[str, float]
    parameters: tuple[Parameter, ...]
    plants: tuple[PlantModel, ...]
    sensor: ex.Expr
    grid: Grid
    specs: tuple[Spec, ...]
    controller: Structure
    prefilter: Structure
    objective: Objective
    reference: Reference | None
    nominal_plant: str
    path: str = field(default="", compare=False)
    references: tuple[Reference, ...] = ()  # every named design: [reference] first, then [[references]]
    source: Mapping | None = field(default=None, compare=False, repr=False)  # the validated TOML document
    # the validator that made the problem from ``source`` (:func:`qftopt.problem.loader.from_dict`), so that a
    # replaced field is validated as the file would be, without this module importing the loader
    parse: Callable[[Mapping], Problem] | None = field(default=None, compare=False, repr=False)

    def __reduce__(self):
        # a MappingProxyType does not pickle: a spawned worker process gets the constants as a dict, proxied again
        state = {f.name: getattr(self, f.name) for f in fields(self)}
        state["constants"] = dict(self.constants)
        return (_unpickle_problem, (state,))

    def replace(self, path: str, value) -> Problem:
        """The problem with one field of its TOML document set, validated again as a file would be.

        Parameters
        ----------
        path : field path, e.g. ``"specs[2].bound"``, ``"parameters.Ka.max"``, ``"sensor.tf"``,
            ``"controller.real_poles"``, ``"prefilter.max_hf_gain"`` (see :mod:`qftopt.problem.paths`).
        value : a TOML value (number, string, bool, list, table); ``None`` removes the field.

        Returns
        -------
        Problem
            A new problem; ``self`` is unchanged. Raises ProblemError naming the field on bad input.
            The document is the one the problem was parsed from: a change made with ``dataclasses.replace``
            is not in it (replace fields instead).
        """
        return self.replace_fields({path: value})

    def replace_fields(self, fields: Mapping) -> Problem:
        """The problem with several fields set at once (``{path: value}``), validated once at the end, so that
        e.g. ``parameters.Ka.min`` and ``parameters.Ka.max`` can move together."""
        from ..errors import ProblemError
        from . import paths

        if self.source is None or self.parse is None:
            raise ProblemError(", ".join(fields), "this problem has no TOML document to change (use load or from_dict)")
        doc = self.source
        for path, value in fields.items():
            doc = paths.set_path(doc, path, value)
        out = self.parse(doc)
        return Problem(**{**out.__dict__, "path": self.path})

    @property
    def sampling(self) -> Sampling | None:
        """The controller's sampling (``[controller] sample_time``), or None for a continuous loop."""
        return self.controller.sampling

    def parameter(self, name: str) -> Parameter:
        return next(p for p in self.parameters if p.name == name)

    @property
    def nominal_env(self) -> dict[str, float]:
        return {**self.constants, **{p.name: p.nominal for p in self.parameters}}

    def sensor_response(self, w) -> np.ndarray:
        """H(jw) for frequencies ``w`` (rad/s), same shape."""
        return ex.freqresp(self.sensor, w, self.constants)

    @property
    def high_frequency(self) -> float:
        """The frequency at which |G(jw)| is reported (rad/s)."""
        return self.objective.high_frequency or max(self.grid.design)


def _unpickle_problem(state: dict) -> Problem:
    return Problem(**{**state, "constants": MappingProxyType(state["constants"])})
