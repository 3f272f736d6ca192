"""Problem files (TOML) validated once, at the boundary, into the frozen dataclasses of :mod:`qftopt.problem.model`.

Every table is read through the field table (:mod:`qftopt.problem.fields`): its keys, the type, range and
default of each field. Every error is a :class:`ProblemError` whose message starts with the field path
(``specs[2].bound: must be positive``). Nothing past this module checks user input again. The dataclasses
are re-exported here, so ``problem.Problem``, ``problem.Spec`` etc. name them as before.
"""

from __future__ import annotations

import copy
import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from ..errors import ProblemError
from . import bundled, specparse
from . import expr as ex
from . import fields as fl
from .model import (
    OBJECTIVES,
    SPEC_KINDS,
    Grid,
    Objective,
    Parameter,
    PlantModel,
    Problem,
    Reference,
    Sampling,
    Spec,
    Structure,
)
from .tables import Table, list_of_tables

MAX_PLANTS = 2_000_000  # in the check family

__all__ = ["OBJECTIVES", "SPEC_KINDS", "Grid", "Objective", "Parameter", "PlantModel", "Problem", "ProblemError",
           "Reference", "Spec", "Structure", "from_dict", "load"]


# ---------------------------------------------------------------- loading


def load(path: str | Path) -> Problem:
    """Read and validate a problem file, or a bundled problem by name (``"pump_actuator"``, see ``qftopt examples``)."""
    p = Path(path)
    if not p.exists() and bundled.is_name(str(path)):
        p = bundled.resource(str(path))
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ProblemError(str(path), "no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ProblemError(str(path), f"cannot read: {exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProblemError(str(path), f"malformed TOML: {exc}") from None
    prob = from_dict(data)
    return Problem(**{**prob.__dict__, "path": str(p)})


def from_dict(data: Mapping[str, Any]) -> Problem:
    """Validate a parsed TOML document into a :class:`Problem`."""
    top = Table(data, "", "")
    constants = _constants(top.get("constants"))
    parameters = _parameters(top.get("parameters"), set(constants))
    names = frozenset(constants) | {p.name for p in parameters}
    env = {**constants, **{p.name: p.nominal for p in parameters}}
    plants = _plants(top.get("plants"), names, env)
    sensor_t = Table(top.get("sensor"), "sensor", "sensor")
    sensor = _transfer(sensor_t.get("tf"), sensor_t.field("tf"), frozenset(constants), constants)
    controller = _structure(top.get("controller"), "controller", prefilter=False)
    sampling = controller.sampling
    prefilter = _structure(top.get("prefilter"), "prefilter", prefilter=True, sampling=sampling)
    if sampling is not None:
        _check_sampled_plants(plants)
    grid, nominal_plant = _grid(top.get("grid"), sampling)
    _check_family_size(plants, parameters, grid)
    specs = specparse.specs(top.get("specs"), constants, plants, _transfer)
    reference = _reference(top.get("reference"), frozenset(constants), constants)
    references = _references(top.get("references"), reference, frozenset(constants), constants)
    reference = reference or (references[0] if references else None)
    objective = _objective(top.get("objective"), reference)
    specparse.check_spread_mode(specs, prefilter)
    nominal_plant = nominal_plant or plants[0].name
    if nominal_plant not in {m.name for m in plants}:
        raise ProblemError("grid.nominal_plant", f"no plant named {nominal_plant!r}")
    return Problem(
        name=top.value("name"),
        description=top.value("description"),
        constants=MappingProxyType(constants),
        parameters=tuple(parameters),
        plants=tuple(plants),
        sensor=sensor,
        grid=grid,
        specs=tuple(specs),
        controller=controller,
        prefilter=prefilter,
        objective=objective,
        reference=reference,
        nominal_plant=nominal_plant,
        references=references,
        source=copy.deepcopy(dict(data)),
        parse=from_dict,
    )


def _constants(data: Any) -> dict[str, float]:
    if not isinstance(data, dict):
        raise ProblemError("constants", "expected a table")
    out: dict[str, float] = {}
    for name, v in data.items():
        f = f"constants.{name}"
        _check_name(name, f)
        e = ex.parse(v, f, frozenset(out))
        out[name] = ex.check_finite_constant(e, f, out)
    return out


def _check_name(name: str, f: str) -> None:
    if not name.isidentifier() or name in {"s", "exp"}:
        raise ProblemError(f, f"{name!r} is not a usable name")


def _parameters(data: Any, constant_names: set[str]) -> list[Parameter]:
    if not isinstance(data, dict):
        raise ProblemError("parameters", "expected a table")
    out = []
    for name, spec in data.items():
        f = f"parameters.{name}"
        _check_name(name, f)
        if name in constant_names:
            raise ProblemError(f, "already declared as a constant")
        t = Table(spec, f, "parameters.<name>")
        lo, hi = t.value("min"), t.value("max")
        if lo > hi:
            raise ProblemError(f, f"reversed range: min {lo:g} > max {hi:g}")
        spacing = t.value("spacing")
        if spacing == "log" and lo <= 0:
            raise ProblemError(t.field("min"), "must be positive for log spacing")
        mid = math.sqrt(lo * hi) if spacing == "log" else 0.5 * (lo + hi)
        nominal = t.value("nominal", mid)
        if not lo <= nominal <= hi:
            raise ProblemError(t.field("nominal"), f"{nominal:g} is outside [{lo:g}, {hi:g}]")
        out.append(Parameter(name, lo, hi, nominal, spacing))
    return out


def _transfer(text: Any, f: str, names: frozenset[str], env: Mapping[str, float]) -> ex.Expr:
    """Parse a transfer function and reject one that is identically zero or not finite."""
    e = ex.parse(text, f, names)
    probe = np.array([0.37, 1.9, 13.0, 210.0])
    val = ex.freqresp(e, probe, {k: np.asarray(v) for k, v in env.items()})
    if not np.all(np.isfinite(val)):
        raise ProblemError(f, "is not finite on the imaginary axis (check for division by zero)")
    if ex.cancels_to_zero(e, probe, {k: np.asarray(v) for k, v in env.items()}):
        raise ProblemError(f, "is identically zero")
    return e


def _plants(data: Any, names: frozenset[str], env: Mapping[str, float]) -> list[PlantModel]:
    out = []
    for i, item in enumerate(list_of_tables(data, "plants")):
        f = f"plants[{i}]"
        t = Table(item, f, "plants[]")
        name = t.value("name", f"P{i + 1}")
        if any(m.name == name for m in out):
            raise ProblemError(t.field("name"), f"duplicate plant name {name!r}")
        tf = _transfer(t.get("tf"), t.field("tf"), names, env)
        dist = t.get("disturbance")
        dist = _transfer(dist, t.field("disturbance"), names, env) if dist is not None else None
        out.append(PlantModel(name, tf, dist, str(t.get("tf"))))
    return out


def _frequencies(data: Any, f: str) -> tuple[float, ...]:
    if isinstance(data, list):
        if not data:
            raise ProblemError(f, "empty frequency list")
        for j, v in enumerate(data):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0 or not math.isfinite(v):
                raise ProblemError(f"{f}[{j}]", "frequencies must be positive numbers")
        return tuple(sorted(float(v) for v in data))
    t = Table(data, f, "<frequencies>")
    lo, hi, n = t.value("min"), t.value("max"), t.value("points")
    if lo >= hi:
        raise ProblemError(f, f"reversed range: min {lo:g} >= max {hi:g}")
    return tuple(np.geomspace(lo, hi, n).tolist())


def _grid(data: Any, sampling: Sampling | None) -> tuple[Grid, str | None]:
    """``[grid]``, with the derived defaults of the field table; a sampled loop's check grid ends at pi/ts."""
    t = Table(data, "grid", "grid")
    design = _frequencies(t.get("design"), "grid.design")
    top = math.inf if sampling is None else sampling.nyquist
    if design[-1] > top:
        raise ProblemError("grid.design", f"{design[-1]:g} rad/s is above the Nyquist frequency pi/sample_time = "
                                          f"{top:.6g} rad/s of [controller] sample_time")
    if "check" in t.data:
        check = _frequencies(t.get("check"), "grid.check")
    else:
        check = tuple(np.geomspace(design[0] / fl.CHECK_WIDEN, min(design[-1] * fl.CHECK_WIDEN, top),
                                   fl.CHECK_POINTS).tolist())
    if check[-1] > top:  # the sampled loop's response repeats past Nyquist: the check stops there
        check = tuple(w for w in check if w < top) + (top,)
    pp = t.value("parameter_points")
    cpp = t.value("check_parameter_points", pp)
    if cpp < pp:
        raise ProblemError(t.field("check_parameter_points"), "must be at least parameter_points")
    nominal = t.value("nominal_plant")
    min_decay = t.value("min_decay", fl.MIN_DECAY * design[0])
    return Grid(design, check, pp, cpp, min_decay), nominal


def _check_family_size(plants: list[PlantModel], parameters: list[Parameter], grid: Grid) -> None:
    names = {p.name for p in parameters}
    n = sum((grid.check_parameter_points ** len(m.parameters & names)) + 1 for m in plants)
    if n > MAX_PLANTS:
        f = "grid.check_parameter_points" if grid.check_parameter_points > grid.parameter_points else \
            "grid.parameter_points"
        raise ProblemError(f, f"the plant family would have about {n:.3g} plants (at most {MAX_PLANTS})")


def _structure(data: Any, path: str, prefilter: bool, sampling: Sampling | None = None) -> Structure:
    """``[controller]`` or ``[prefilter]``; the prefilter runs with the controller's ``sampling`` (without a hold)."""
    t = Table(data, path, path)
    counts = {k: t.value(k) for k in ("complex_poles", "complex_zeros", "integrators", "real_poles", "real_zeros")}
    if prefilter and counts["integrators"]:
        raise ProblemError(t.field("integrators"), "a prefilter has no integrators")
    dc = t.value("dc_gain") if prefilter else None
    if not prefilter:
        sampling = _sampling(t)
    elif sampling is not None:
        sampling = Sampling(sampling.ts, sampling.prewarp, hold=False)
    return Structure(**counts, box=t.value("box"), damping=t.value("damping"), dc_gain=dc,
                     max_hf_gain=t.value("max_hf_gain"), sampling=sampling)


def _sampling(t: Table) -> Sampling | None:
    ts, prewarp = t.value("sample_time"), t.value("prewarp")
    if ts is None:
        if prewarp is not None:
            raise ProblemError(t.field("prewarp"), "needs sample_time")
        return None
    if prewarp is not None and not prewarp < math.pi / ts:
        raise ProblemError(t.field("prewarp"), f"must be below pi/sample_time = {math.pi / ts:.6g} rad/s")
    return Sampling(ts, prewarp)


def _check_sampled_plants(plants: list[PlantModel]) -> None:
    """A sampled loop's plants are discretised with the zero-order hold: they must be rational."""
    for i, m in enumerate(plants):
        if m.tf.has_delay():
            raise ProblemError("controller.sample_time", f"a sampled loop needs rational plants; plants[{i}].tf "
                                                         "has a delay")


def _reference(data: Any, names: frozenset[str], env: Mapping[str, float]) -> Reference | None:
    if data is None:
        return None
    t = Table(data, "reference", "reference")
    g_text = t.get("controller")
    f_text = t.get("prefilter")
    g = _transfer(g_text, t.field("controller"), names, env)
    f = _transfer(f_text, t.field("prefilter"), names, env)
    return Reference(g, f, str(g_text), str(f_text))


def _references(data: Any, first: Reference | None, names: frozenset[str],
                env: Mapping[str, float]) -> tuple[Reference, ...]:
    """``[[references]]``: named designs (``name``, ``source``, ``controller``, ``prefilter``), after ``[reference]``."""
    out = [first] if first is not None else []
    if data is None:
        return tuple(out)
    for i, item in enumerate(list_of_tables(data, "references")):
        f = f"references[{i}]"
        t = Table(item, f, "references[]")
        name = t.value("name")
        if not name.strip():
            raise ProblemError(t.field("name"), "must not be empty")
        if name == "reference":
            raise ProblemError(t.field("name"), "'reference' names the [reference] table; choose another name")
        if any(r.name == name for r in out):
            raise ProblemError(t.field("name"), f"duplicate reference name {name!r}")
        g_text, f_text = t.get("controller"), t.get("prefilter")
        g = _transfer(g_text, t.field("controller"), names, env)
        fp = _transfer(f_text, t.field("prefilter"), names, env)
        out.append(Reference(g, fp, str(g_text), str(f_text), name, t.value("source")))
    return tuple(out)


def _objective(data: Any, reference: Reference | None) -> Objective:
    t = Table(data, "objective", "objective")
    kind = t.value("minimize")
    freq = t.value("frequency")
    if kind == "gain_at" and freq is None:
        raise ProblemError(t.field("frequency"), "missing required field for minimize = 'gain_at'")
    if kind == "nearest_reference" and reference is None:
        raise ProblemError(t.field("minimize"), "'nearest_reference' needs a [reference] table")
    return Objective(kind, freq, t.value("high_frequency"))
