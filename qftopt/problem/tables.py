"""A TOML table read through the field table (:mod:`qftopt.problem.fields`): keys, types, ranges and defaults.

Every error is a :class:`ProblemError` whose message starts with the field path.
"""

from __future__ import annotations

import math
from typing import Any

from ..errors import ProblemError
from . import fields as fl


class Table:
    """The TOML table ``data`` at ``path``, whose fields are those of the pattern ``name`` in the field table.

    Unknown keys and missing required ones are rejected on construction; ``kind`` selects the fields of one spec
    kind (``specs[]``).
    """

    def __init__(self, data: Any, path: str, name: str, kind: str | None = None):
        if not isinstance(data, dict):
            raise ProblemError(path, f"expected a table, got {type(data).__name__}")
        self.fields = {k: f for k, f in fl.table(name).items() if f.takes(kind)}
        self.kind = kind
        for key in data:
            if key not in self.fields:
                raise ProblemError(join(path, key), _unknown(name, key, kind))
        for key, f in self.fields.items():
            if key not in data and f.default is fl.REQUIRED and (not f.needed or kind in f.needed):
                raise ProblemError(join(path, key), "missing required field")
        self.data, self.path = data, path

    def field(self, key: str) -> str:
        return join(self.path, key)

    def has(self, key: str) -> bool:
        return key in self.data

    def get(self, key: str, default: Any = None) -> Any:
        """The raw value of ``key``, else the field table's literal default, else ``default``."""
        if key in self.data:
            return self.data[key]
        d = self.fields[key].default
        return default if d is fl.REQUIRED or d is None or isinstance(d, fl.Derived) else d

    def value(self, key: str, derived: Any = None) -> Any:
        """``key`` validated by its field's type and range; ``derived`` stands for a :class:`~fields.Derived` default."""
        f = self.fields[key]
        v, path = self.get(key, derived), self.field(key)
        if v is None or (key not in self.data and isinstance(f.default, fl.Derived)):
            return v  # the loader derived it from fields validated already
        if f.type in ("number", "integer"):
            return _number(v, path, f)
        if f.type in ("string", "choice"):
            if not isinstance(v, str):
                raise ProblemError(path, f"expected a string, got {type(v).__name__}")
            if f.choices and v not in f.choices:
                raise ProblemError(path, f"must be one of {', '.join(f.choices)}; got {v!r}")
            return v
        if f.type == "[min, max]":
            return _interval(v, path, f)
        return v


def _unknown(name: str, key: str, kind: str | None) -> str:
    if kind is not None and key in fl.table(name):
        takes = fl.table(name)[key].kinds
        return f"unknown key for kind {kind!r} (only {', '.join(takes)} take it)"
    return "unknown key"


def _number(v: Any, path: str, f: fl.Field) -> float | int:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ProblemError(path, f"expected a number, got {type(v).__name__}")
    if f.type == "integer" and not float(v).is_integer():
        raise ProblemError(path, "expected an integer")
    if not math.isfinite(v):
        raise ProblemError(path, "must be finite")
    f.check_range(v, path)
    return int(v) if f.type == "integer" else float(v)


def _interval(v: Any, path: str, f: fl.Field) -> tuple[float, float]:
    if (not isinstance(v, list) or len(v) != 2
            or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in v)):
        raise ProblemError(path, "expected [min, max]")
    lo, hi = float(v[0]), float(v[1])
    if f.low is not None and f.open_low and lo <= f.low:
        raise ProblemError(path, "must be positive")
    if f.high is not None and hi > f.high:
        raise ProblemError(path, f"must lie in (0, {f.high:g}]")
    if lo > hi:
        raise ProblemError(path, f"reversed range: {lo:g} > {hi:g}")
    return lo, hi


def join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def list_of_tables(data: Any, path: str) -> list:
    if not isinstance(data, list) or not data:
        raise ProblemError(path, "expected a non-empty array of tables ([[...]])")
    return data
