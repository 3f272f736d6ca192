"""The margin continuation's last level and IPOPT's relaxation of the constraint bounds (:mod:`qftopt.synth.margins`).

On the ridge problem of test_incumbent: at IPOPT's default relaxation (1e-8, above the certificate tolerance
level's 2e-9 margin in the NLP's units) that level is not tried, and the design is the 0.002 dB level's; with the
relaxation off, the level is tried and kept, its design lower and certified (the sampled certificate run here).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_incumbent import RIDGE

from qftopt.problem import loader as pb
from qftopt.synth import margins, nlp, solve
from qftopt.verify.sampled import certify


def _ridge(tmp_path):
    path = tmp_path / "ridge.toml"
    path.write_text(RIDGE)
    return dataclasses.replace(pb.load(path), reference=None)


def test_a_level_below_the_bound_relaxation_is_not_tried(tmp_path):
    problem = _ridge(tmp_path)
    sol = solve(problem, starts=1, jobs=1, prove_time=None)
    assert [m["status"] for m in sol.margins] == ["kept", "kept", margins.NOT_TRIED]
    assert sol.margins[-1]["db"] == margins.CERTIFICATE_DB and sol.margins[-1]["seconds"] == 0.0
    assert sol.margin.db == margins.LEVELS[0].db and certify(problem, sol.design).ok


def test_without_the_relaxation_the_last_level_is_kept(tmp_path, monkeypatch):
    problem = _ridge(tmp_path)
    monkeypatch.setattr(nlp, "BOUND_RELAX", 0.0)
    monkeypatch.setitem(nlp.IPOPT_OPTIONS, "ipopt.bound_relax_factor", 0.0)
    sol = solve(problem, starts=1, jobs=1, prove_time=None)
    assert [m["status"] for m in sol.margins] == ["kept", "kept", "kept"]
    assert sol.margins[2]["objective"] < sol.margins[1]["objective"]
    assert sol.margin.db == margins.CERTIFICATE_DB and certify(problem, sol.design).ok
    assert np.log(sol.design.controller.gain) == pytest.approx(sol.margins[2]["objective"], abs=1e-12)
