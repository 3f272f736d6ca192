"""The one table of the problem file's fields: key, type, default, unit, constraint, description.

:mod:`qftopt.problem.loader` validates every table of a file through it: the keys a table accepts, the type and
range of each number, each default. :func:`reference_markdown` renders the same table as the problem-file
reference, so that a default is written once. A default that depends on other fields (the check grid, the
stability margin) is a :class:`Derived`: its text is in the table, and the constants it is made of live here
(``CHECK_POINTS``, ``CHECK_WIDEN``, ``MIN_DECAY``), read by the loader.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..errors import ProblemError
from .model import OBJECTIVES, SPEC_KINDS, TRACKING_MODES

CHECK_POINTS = 4000  # frequencies of the default check grid
CHECK_WIDEN = 10.0  # the default check grid spans the design grid widened by this factor at both ends
MIN_DECAY = 1e-3  # default grid.min_decay, relative to the lowest design frequency
STEP = "step"  # the spec kind given by step-response numbers (a tracking spec once its models are fitted)
KINDS = (*SPEC_KINDS, STEP)
MAGNITUDE_KINDS = tuple(k for k in SPEC_KINDS if k != "tracking")


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED = _Required()


@dataclass(frozen=True)
class Derived:
    """A default computed from other fields; ``text`` says how."""

    text: str


@dataclass(frozen=True)
class Field:
    """One key of one table.

    ``table`` is the table's path pattern (``""`` top level, ``"grid"``, ``"specs[]"``, ``"parameters.<name>"``);
    ``default`` is :data:`REQUIRED`, ``None`` (optional, no value), a value, or a :class:`Derived`.
    ``low``/``high`` bound a number (``open_low``/``open_high``: strictly); ``kinds`` lists the spec kinds that
    take a ``specs[]`` field (empty: every kind), ``needed`` those for which it is required.
    """

    table: str
    key: str
    type: str
    default: Any = None
    unit: str = ""
    description: str = ""
    low: float | None = None
    high: float | None = None
    open_low: bool = False
    open_high: bool = False
    choices: tuple[str, ...] = ()
    kinds: tuple[str, ...] = ()
    needed: tuple[str, ...] = ()
    note: str = ""  # a constraint in words that the bounds do not express

    @property
    def path(self) -> str:
        return f"{self.table}.{self.key}" if self.table else self.key

    @property
    def constraint(self) -> str:
        """The constraint in words, e.g. ``> 0``, ``in [0, 100)``, ``one of linear, log``."""
        parts = []
        if self.low is not None and self.high is not None:
            parts.append(f"in {'(' if self.open_low else '['}{self.low:g}, {self.high:g}{')' if self.open_high else ']'}")
        elif self.low is not None:
            parts.append(f"{'>' if self.open_low else '>='} {self.low:g}")
        elif self.high is not None:
            parts.append(f"{'<' if self.open_high else '<='} {self.high:g}")
        if self.choices:
            parts.append("one of " + ", ".join(self.choices))
        if self.note:
            parts.append(self.note)
        return "; ".join(parts)

    def check_range(self, v: float, f: str) -> None:
        """ProblemError naming ``f`` when ``v`` is outside [low, high] (the messages the loader always gave)."""
        if self.low is not None and (v <= self.low if self.open_low else v < self.low):
            if self.low == 0:
                raise ProblemError(f, "must be positive" if self.open_low else "must be non-negative")
            raise ProblemError(f, f"must be {'above' if self.open_low else 'at least'} {self.low:g}")
        if self.high is not None and (v >= self.high if self.open_high else v > self.high):
            raise ProblemError(f, f"must be {'below' if self.open_high else 'at most'} {self.high:g}")

    def takes(self, kind: str | None) -> bool:
        return not self.kinds or kind in self.kinds


POSITIVE = {"low": 0.0, "open_low": True}
NONNEG = {"low": 0.0}
PERCENT = {"low": 0.0, "high": 100.0, "open_high": True}
_TF = "transfer function"
_COUNT = {"type": "integer", "default": 0, **NONNEG}



def _corners(block: str) -> tuple[Field, ...]:
    """The corner counts and search boxes of ``[controller]`` and ``[prefilter]``."""
    counts = [Field(block, key, **_COUNT, description=text) for key, text in (
        ("real_zeros", "real zeros"), ("real_poles", "real poles"), ("complex_zeros", "complex zero pairs"),
        ("complex_poles", "complex pole pairs"))]
    return (*counts,
            Field(block, "box", "[min, max]", [0.01, 10000.0], "rad/s", "search box of every corner frequency",
                  **POSITIVE),
            Field(block, "damping", "[min, max]", [0.2, 1.0], description="search box of every pair's damping",
                  **POSITIVE, high=1.0))


FIELDS: tuple[Field, ...] = (
    Field("", "name", "string", REQUIRED, description="the problem's name"),
    Field("", "description", "string", "", description="one line on what the problem is"),
    Field("", "constants", "table", {}, description="name = number or expression of earlier constants"),
    Field("", "parameters", "table", {}, description="the uncertain parameters, name = { min, max, ... }"),
    Field("", "plants", "array of tables", REQUIRED, description="the plant models ([[plants]])"),
    Field("", "sensor", "table", {}, description="the feedback sensor H"),
    Field("", "grid", "table", REQUIRED, description="frequency and parameter grids"),
    Field("", "specs", "array of tables", REQUIRED, description="the closed-loop specifications ([[specs]])"),
    Field("", "controller", "table", {}, description="the controller structure G"),
    Field("", "prefilter", "table", {}, description="the prefilter structure F"),
    Field("", "objective", "table", {}, description="what the synthesis minimises"),
    Field("", "reference", "table", None, description="a published or hand-made design"),
    Field("", "references", "array of tables", None, description="more named designs ([[references]])"),

    Field("constants", "<name>", "expression", REQUIRED, description="a number, or an expression of earlier "
          "constants (no s)"),

    Field("parameters.<name>", "min", "number", REQUIRED, description="lower end of the range"),
    Field("parameters.<name>", "max", "number", REQUIRED, description="upper end of the range", note=">= min"),
    Field("parameters.<name>", "nominal", "number", Derived("the mid-point of [min, max] (geometric for log spacing)"),
          description="the nominal value", note="in [min, max]"),
    Field("parameters.<name>", "spacing", "choice", "linear", choices=("linear", "log"),
          description="how the grid spaces the range (log needs min > 0)"),

    Field("plants[]", "name", "string", Derived("P1, P2, ... by position"), description="the model's name"),
    Field("plants[]", "tf", _TF, REQUIRED, description="P(s) in s, constants and parameters; exp(-T*s) is a delay"),
    Field("plants[]", "disturbance", _TF, None, description="the disturbance path Pd(s) (for 'disturbance' specs)"),

    Field("sensor", "tf", _TF, "1", description="H(s) in s and constants"),

    Field("grid", "design", "frequencies", REQUIRED, "rad/s", "the design frequencies"),
    Field("grid", "check", "frequencies", Derived(f"{CHECK_POINTS} log-spaced frequencies from the lowest design "
          f"frequency / {CHECK_WIDEN:g} to the highest x {CHECK_WIDEN:g} (with a sample time: up to pi/sample_time)"),
          "rad/s", "the certificate's dense grid"),
    Field("grid", "parameter_points", "integer", 3, description="grid points per parameter of the synthesis",
          low=1.0),
    Field("grid", "check_parameter_points", "integer", Derived("parameter_points"),
          description="grid points per parameter of the certificate", note=">= parameter_points"),
    Field("grid", "nominal_plant", "string", Derived("the first plant"), description="the model of the nominal plant"),
    Field("grid", "min_decay", "number", Derived(f"{MIN_DECAY:g} x the lowest design frequency"), "rad/s",
          "a closed loop counts as stable if every pole has real part <= -min_decay", **NONNEG),

    Field("<frequencies>", "min", "number", REQUIRED, "rad/s", "a range's lowest frequency", **POSITIVE),
    Field("<frequencies>", "max", "number", REQUIRED, "rad/s", "a range's highest frequency", **POSITIVE,
          note="> min"),
    Field("<frequencies>", "points", "integer", REQUIRED, description="log-spaced frequencies from min to max",
          low=1.0, high=200_000.0),

    Field("specs[]", "kind", "choice", REQUIRED, choices=KINDS, description="the closed-loop function bounded"),
    Field("specs[]", "name", "string", "", description="a label for reports (default kind[index])"),
    Field("specs[]", "min_frequency", "number", 0.0, "rad/s", "lowest frequency where the spec applies", **NONNEG),
    Field("specs[]", "max_frequency", "number", Derived("no upper limit; a step spec's: the fastest pole of its T_L"),
          "rad/s", "highest frequency where the spec applies",
          **POSITIVE, note="> min_frequency"),
    Field("specs[]", "bound", "weight", REQUIRED, description="a positive number, or a weight W(s): |f| <= |W|",
          kinds=MAGNITUDE_KINDS, needed=MAGNITUDE_KINDS),
    Field("specs[]", "upper", _TF, REQUIRED, description="T_U(s): |T| <= |T_U|", kinds=("tracking",),
          needed=("tracking",)),
    Field("specs[]", "lower", _TF, REQUIRED, description="T_L(s): |T| >= |T_L|", kinds=("tracking",),
          needed=("tracking",)),
    Field("specs[]", "mode", "choice", "joint", choices=TRACKING_MODES, kinds=("tracking",),
          description="joint: G and F in one program; spread: G by the QFT spread, then F"),
    Field("specs[]", "overshoot", "number", REQUIRED, "%", "largest overshoot of the unit step response", **PERCENT,
          kinds=(STEP,), needed=(STEP,)),
    Field("specs[]", "settling_time", "number", REQUIRED, "s", "time after which the step response stays in the "
          "settling band", **POSITIVE, kinds=(STEP,), needed=(STEP,)),
    Field("specs[]", "settling_band", "number", 2.0, "%", "half-width of the settling band around 1",
          **POSITIVE, high=100.0, open_high=True, kinds=(STEP,)),
    Field("specs[]", "rise_time", "number", None, "s", "time by which the step response has reached 90 %",
          **POSITIVE, kinds=(STEP,), note="< settling_time"),
    Field("specs[]", "steady_state_error", "number", 0.0, "%", "largest |1 - y(inf)| of the step response",
          **NONNEG, kinds=(STEP,), note="< settling_band"),

    Field("controller", "integrators", **_COUNT, description="poles at s = 0"),
    *_corners("controller"),
    Field("controller", "max_hf_gain", "number", None, description="upper bound on lim s^r G(s), r the relative "
          "degree", **POSITIVE),
    Field("controller", "sample_time", "number", None, "s", "the controller runs every sample_time seconds (Tustin, "
          "zero-order hold, one sample of computation delay): the loop is certified as sampled", **POSITIVE),
    Field("controller", "prewarp", "number", None, "rad/s", "Tustin prewarp frequency of G and F (needs sample_time)",
          **POSITIVE, note="< pi/sample_time"),

    Field("prefilter", "integrators", **_COUNT, description="a prefilter has no integrators", note="must be 0"),
    *_corners("prefilter"),
    Field("prefilter", "dc_gain", "number", 1.0, description="the prefilter's fixed DC gain", **POSITIVE),
    Field("prefilter", "max_hf_gain", "number", None, description="upper bound on lim s^r F(s)", **POSITIVE),

    Field("objective", "minimize", "choice", "hf_gain", choices=OBJECTIVES, description="the objective"),
    Field("objective", "frequency", "number", None, "rad/s", "where gain_at takes |G(jw)| (required for gain_at)",
          **POSITIVE),
    Field("objective", "high_frequency", "number", Derived("the highest design frequency"), "rad/s",
          "where reports show |G(jw)|", **POSITIVE),

    Field("reference", "controller", _TF, REQUIRED, description="G(s), rational in s and constants"),
    Field("reference", "prefilter", _TF, "1", description="F(s), rational in s and constants"),

    Field("references[]", "name", "string", REQUIRED, description="the design's name (not 'reference')"),
    Field("references[]", "source", "string", "", description="where the design was published"),
    Field("references[]", "controller", _TF, REQUIRED, description="G(s), rational in s and constants"),
    Field("references[]", "prefilter", _TF, "1", description="F(s), rational in s and constants"),
)

TABLES: dict[str, tuple[Field, ...]] = {}
for _f in FIELDS:
    TABLES.setdefault(_f.table, ())
    TABLES[_f.table] += (_f,)


def table(name: str) -> dict[str, Field]:
    """The fields of table ``name`` (a pattern of :data:`TABLES`) by key."""
    return {f.key: f for f in TABLES[name]}


def lookup(path: str) -> Field:
    """The field of a pattern path such as ``"grid.parameter_points"`` or ``"specs[].bound"``."""
    name, _, key = path.rpartition(".")
    return table(name)[key]


def default(path: str) -> Any:
    """The literal default of a field (KeyError for a required, optional or derived one)."""
    d = lookup(path).default
    if d is REQUIRED or d is None or isinstance(d, Derived):
        raise KeyError(f"{path} has no literal default")
    return d


def _show_default(f: Field) -> str:
    if f.default is REQUIRED:
        return "required" if not f.needed or set(f.needed) == set(f.kinds) else \
            "required for " + ", ".join(f.needed)
    if f.default is None:
        return "not set"
    if isinstance(f.default, Derived):
        return f.default.text
    if isinstance(f.default, str):
        return f'"{f.default}"' if f.default else '""'
    if isinstance(f.default, list):
        return "[" + ", ".join(f"{v:g}" for v in f.default) + "]"
    if isinstance(f.default, dict):
        return "{}"
    return f"{f.default:g}" if isinstance(f.default, float) else str(f.default)


TITLES = {
    "": "Top level", "constants": "[constants]", "parameters.<name>": "[parameters] name = { ... }",
    "plants[]": "[[plants]]", "sensor": "[sensor]", "grid": "[grid]",
    "<frequencies>": "A frequency range: grid.design or grid.check as { min, max, points } (or a list of rad/s)",
    "specs[]": "[[specs]]", "controller": "[controller]", "prefilter": "[prefilter]", "objective": "[objective]",
    "reference": "[reference]", "references[]": "[[references]]",
}


def reference_markdown() -> str:
    """The problem-file reference as Markdown: one table per TOML table, from :data:`FIELDS`."""
    out = ["# Problem file reference", "",
           "Generated from `qftopt.problem.fields.FIELDS`, the table the parser validates with.", ""]
    for name, rows in TABLES.items():
        out += [f"## {TITLES[name]}", "", "| key | type | default | unit | constraint | description |",
                "| --- | --- | --- | --- | --- | --- |"]
        for f in rows:
            what = f.description + (f" (spec kinds: {', '.join(f.kinds)})" if f.kinds else "")
            cells = [f"`{f.key}`", f.type, _show_default(f), f.unit, f.constraint, what]
            out.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
        out.append("")
    return "\n".join(out)
