"""``[[specs]]`` validated into :class:`qftopt.problem.model.Spec`: magnitude bounds, tracking models, step numbers.

A ``kind = "step"`` spec becomes a tracking spec (joint mode) between the T_U and T_L that
:func:`qftopt.problem.stepmodels.fit` makes of its numbers; the numbers stay on the spec (``Spec.step``) for the
certificate's time-domain check.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from ..errors import ProblemError
from . import expr as ex
from . import fields as fl
from . import stepmodels
from .model import PlantModel, Spec, StepSpec, Structure
from .tables import Table, list_of_tables

Transfer = Callable[[Any, str, frozenset, Mapping], ex.Expr]


def specs(data: Any, constants: Mapping[str, float], plants: list[PlantModel], transfer: Transfer) -> list[Spec]:
    """Every ``[[specs]]`` table; ``transfer`` parses a transfer function as the loader does."""
    names = frozenset(constants)
    out = []
    for i, item in enumerate(list_of_tables(data, "specs")):
        f = f"specs[{i}]"
        if not isinstance(item, dict):
            raise ProblemError(f, "expected a table")
        kind = item.get("kind")
        if kind not in fl.KINDS:
            raise ProblemError(f"{f}.kind", f"must be one of {', '.join(fl.KINDS)}; got {kind!r}")
        if "mode" in item and kind != "tracking":
            raise ProblemError(f"{f}.mode", "only a tracking spec has a mode")
        t = Table(item, f, "specs[]", kind)
        bound = upper = lower = step = None
        mode, top = "joint", math.inf
        if kind == "tracking":
            upper = transfer(t.get("upper"), t.field("upper"), names, constants)
            lower = transfer(t.get("lower"), t.field("lower"), names, constants)
            mode = t.value("mode")
        elif kind == fl.STEP:
            step = StepSpec(t.value("overshoot"), t.value("settling_time"), t.value("settling_band"),
                            t.value("rise_time"), t.value("steady_state_error"))
            up_text, lo_text, top = stepmodels.fit(step, f)
            upper = ex.parse(up_text, t.field("overshoot"), names)
            lower = ex.parse(lo_text, t.field("settling_time"), names)
            kind = "tracking"
        else:
            bound = _bound(t.get("bound"), t.field("bound"), constants, transfer)
        if kind == "disturbance":
            missing = [m.name for m in plants if m.disturbance is None]
            if missing:
                raise ProblemError(f"{f}.kind", f"'disturbance' needs plants[].disturbance for {', '.join(missing)}")
        lo, hi = t.value("min_frequency"), t.value("max_frequency", top)
        if lo >= hi:
            raise ProblemError(f, f"min_frequency {lo:g} >= max_frequency {hi:g}")
        out.append(Spec(kind, i, bound, upper, lower, lo, hi, t.value("name"), mode, step))
    return out


def check_spread_mode(specs: list[Spec], prefilter: Structure) -> None:
    """``mode = "spread"`` fits the prefilter after the controller: it needs one tracking spec and corners to fit."""
    spread = [s for s in specs if s.kind == "tracking" and s.mode == "spread"]
    if not spread:
        return
    f = f"specs[{spread[0].index}].mode"
    if sum(s.kind == "tracking" for s in specs) > 1:
        raise ProblemError(f, "'spread' needs the problem's only tracking spec (the prefilter is fitted to one)")
    if prefilter.real_zeros + prefilter.real_poles + prefilter.complex_zeros + prefilter.complex_poles == 0:
        raise ProblemError(f, "'spread' needs a [prefilter] with poles or zeros to fit after the controller")


def _bound(v: Any, f: str, constants: Mapping[str, float], transfer: Transfer) -> ex.Expr:
    """A positive number, a constant expression (folded to its value) or a weight in s."""
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        if not math.isfinite(v):
            raise ProblemError(f, "must be finite")
        if v <= 0:
            raise ProblemError(f, "must be positive")
        return ex.Num(float(v))
    e = ex.parse(v, f, frozenset(constants))
    if "s" not in e.names():
        value = ex.check_finite_constant(e, f, constants)
        if value <= 0:
            raise ProblemError(f, "must be positive")
        return ex.Num(value)
    return transfer(v, f, frozenset(constants), constants)
