"""The field table (qftopt/problem/fields.py): every key the loader takes is in it, every default is the loader's."""

from __future__ import annotations

import copy
import math
import tomllib

import numpy as np
import pytest

from qftopt.errors import ProblemError
from qftopt.problem import fields as fl
from qftopt.problem import loader as pb
from qftopt.problem import paths
from tests.conftest import ROOT

# one document with every table present, so that every field path exists
BASE = {
    "name": "all_tables",
    "constants": {"k0": 2.0},
    "parameters": {"a": {"min": 1.0, "max": 4.0}},
    "plants": [{"tf": "a/(s*(s + a))", "disturbance": "1/(s + a)"}],
    "sensor": {},
    "grid": {"design": {"min": 0.1, "max": 10.0, "points": 5}},
    "specs": [{"kind": "stability", "bound": 2.0}, {"kind": "sensitivity", "bound": 2.0},
              {"kind": "tracking", "upper": "2", "lower": "0.001/(s + 1)**2"},
              {"kind": "step", "overshoot": 10.0, "settling_time": 2.0}],
    "controller": {"real_zeros": 1, "real_poles": 1},
    "prefilter": {"real_poles": 1},
    "objective": {},
    "reference": {"controller": "1/s"},
    "references": [{"name": "other", "controller": "2/s"}],
}
# a concrete path for each table pattern, and the spec of each kind in BASE
CONCRETE = {"": "", "parameters.<name>": "parameters.a", "plants[]": "plants[0]", "grid": "grid",
            "sensor": "sensor", "controller": "controller", "prefilter": "prefilter", "objective": "objective",
            "reference": "reference", "references[]": "references[0]"}
SPEC_OF_KIND = {"stability": 0, "sensitivity": 1, "tracking": 2, "step": 3}
# valid values for the fields that have no literal default (optional ones), to show the loader takes them
EXAMPLES = {"controller.max_hf_gain": 50.0, "controller.sample_time": 0.01, "prefilter.max_hf_gain": 2.0,
            "objective.frequency": 3.0, "objective.high_frequency": 5.0, "specs[].rise_time": 1.0,
            "grid.min_decay": 1e-3, "grid.check_parameter_points": 4, "grid.nominal_plant": "P1",
            "parameters.<name>.nominal": 2.0, "plants[].name": "Q"}


def _paths(f: fl.Field) -> list[str]:
    """Concrete paths of ``f`` in BASE (a specs[] field: in each spec of a kind that takes it)."""
    if f.table == "specs[]":
        return [f"specs[{i}].{f.key}" for kind, i in SPEC_OF_KIND.items() if f.takes(kind)]
    if f.table not in CONCRETE or f.key == "<name>":
        return []
    table = CONCRETE[f.table]
    return [f"{table}.{f.key}" if table else f.key]


def _walk_keys(doc: dict, table: str, kind: str | None = None):
    """(pattern, key) of every key of a parsed problem file, by the field table's patterns."""
    for key, value in doc.items():
        yield table, key, kind
        sub = {"": key, "parameters": "parameters.<name>"}.get(table, f"{table}.{key}" if table else key)
        if table == "" and key in ("plants", "specs", "references"):
            for item in value:
                yield from _walk_keys(item, f"{key}[]", item.get("kind") if key == "specs" else None)
        elif table == "" and isinstance(value, dict) and key not in ("constants", "parameters"):
            yield from _walk_keys(value, sub)
        elif table == "" and key == "parameters":
            for spec in value.values():
                yield from _walk_keys(spec, "parameters.<name>")
        elif table == "grid" and isinstance(value, dict):
            yield from _walk_keys(value, "<frequencies>")


@pytest.mark.parametrize("path", sorted((ROOT / "problems").glob("*.toml")), ids=lambda p: p.stem)
def test_every_key_of_the_bundled_problems_is_in_the_table(path):
    doc = tomllib.loads(path.read_text(encoding="utf-8"))
    for table, key, kind in _walk_keys(doc, ""):
        assert key in fl.table(table), f"{path.name}: {table}.{key} is not in the field table"
        assert fl.table(table)[key].takes(kind), f"{path.name}: {table}.{key} does not take kind {kind}"


def test_the_base_document_loads():
    prob = pb.from_dict(BASE)
    assert [s.kind for s in prob.specs] == ["stability", "sensitivity", "tracking", "tracking"]
    assert prob.specs[3].step is not None and prob.specs[3].label == "step[3]"


@pytest.mark.parametrize("pattern", sorted(CONCRETE))
def test_every_table_rejects_a_key_not_in_the_table(pattern):
    bad = f"{CONCRETE[pattern]}.zz_not_a_field" if CONCRETE[pattern] else "zz_not_a_field"
    with pytest.raises(ProblemError) as err:
        pb.from_dict(BASE).replace(bad, 1)
    assert str(err.value) == f"{bad}: unknown key"


def test_a_spec_rejects_the_fields_of_other_kinds():
    doc = copy.deepcopy(BASE)
    doc["specs"][0]["overshoot"] = 5.0
    with pytest.raises(ProblemError, match=r"^specs\[0\]\.overshoot: unknown key for kind 'stability'"):
        pb.from_dict(doc)


LITERAL = [(f, p) for f in fl.FIELDS for p in _paths(f) if p != "parameters"  # BASE's plant needs its parameter
           and f.default is not fl.REQUIRED and f.default is not None and not isinstance(f.default, fl.Derived)]


@pytest.mark.parametrize("field, path", LITERAL, ids=[p for _, p in LITERAL])
def test_every_literal_default_is_what_the_loader_produces(field, path):
    """The problem without the field equals the problem with the field set to the table's default."""
    absent = pb.from_dict(paths.set_path(BASE, path, None))
    explicit = absent.replace(path, copy.deepcopy(field.default))
    assert absent == explicit


@pytest.mark.parametrize("path", sorted(EXAMPLES))
def test_the_optional_fields_are_taken(path):
    f = fl.lookup(path)
    assert f.default is None or isinstance(f.default, fl.Derived)
    for concrete in _paths(f):
        assert pb.from_dict(BASE).replace(concrete, EXAMPLES[path]) is not None


def test_the_derived_defaults():
    prob = pb.from_dict(BASE)
    design = np.geomspace(0.1, 10.0, 5)
    assert np.allclose(prob.grid.check, np.geomspace(0.01, 100.0, 4000), rtol=1e-14)  # a decade each side
    assert prob.grid.min_decay == pytest.approx(1e-3 * design[0])
    assert prob.grid.check_parameter_points == prob.grid.parameter_points == 3
    assert prob.parameters[0].nominal == 2.5 and prob.plants[0].name == "P1" and prob.nominal_plant == "P1"
    assert prob.high_frequency == pytest.approx(10.0) and prob.specs[0].max_frequency == math.inf
    log = prob.replace("parameters.a.spacing", "log")
    assert log.parameters[0].nominal == pytest.approx(2.0)  # sqrt(1 * 4)
    sampled = prob.replace("controller.sample_time", 0.25)  # pi/0.25 = 12.6 rad/s < 100: the check stops there
    assert sampled.grid.check[-1] == pytest.approx(4 * math.pi) and max(sampled.grid.check) <= 4 * math.pi


@pytest.mark.parametrize("path, value, message", [
    ("grid.parameter_points", 0, "must be at least 1"),
    ("grid.min_decay", -1.0, "must be non-negative"),
    ("controller.box", [0.0, 1.0], "must be positive"),
    ("controller.damping", [0.2, 1.5], "must lie in (0, 1]"),
    ("specs[3].overshoot", 100.0, "must be below 100"),
    ("specs[3].settling_band", 0.0, "must be positive"),
    ("parameters.a.spacing", "cubic", "must be one of linear, log"),
    ("controller.prewarp", 1.0, "needs sample_time"),
])
def test_ranges_of_the_table_are_enforced(path, value, message):
    with pytest.raises(ProblemError) as err:
        pb.from_dict(BASE).replace(path, value)
    assert str(err.value).startswith(f"{path}: {message}"), str(err.value)


def test_the_markdown_reference_lists_every_field_with_its_default():
    md = fl.reference_markdown()
    for f in fl.FIELDS:
        rows = [line for line in md.splitlines() if line.startswith(f"| `{f.key}` |")]
        assert rows, f.path
        assert any(line.count(" | ") == 5 for line in rows)  # six cells
    assert "| `parameter_points` | integer | 3 |  | >= 1 |" in md
    assert "| `box` | [min, max] | [0.01, 10000] | rad/s | > 0 |" in md
    assert "| `settling_band` | number | 2 | % | in (0, 100) |" in md
