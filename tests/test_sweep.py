"""``qftopt sweep``: verified rows checked against plants typed here, a resumable CSV, warm starts, bad input, Dask.

The small problem is QFT Toolbox example 2 (P = k a/(s(s+a)), k, a in [1, 10], H = 1), whose
sensitivity peak is recomputed from each row's controller coefficients on a 25 x 25 log grid of the box
with numpy, not with qftopt's formulas.
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from conftest import ROOT

from qftopt import cli
from qftopt.studies import sweep as sw

EX2 = str(ROOT / "problems" / "qft_toolbox_ex2.toml")
W = np.geomspace(0.01, 1e5, 3000)


def _rows(path) -> list[dict]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _sensitivity_peak(num, den) -> float:
    s = 1j * W
    G = np.polyval(num, s) / np.polyval(den, s)
    k, a = np.meshgrid(np.geomspace(1, 10, 25), np.geomspace(1, 10, 25))
    P = (k * a).ravel()[:, None] / (s * (s + a.ravel()[:, None]))
    return float(np.abs(1 / (1 + G * P)).max())


@pytest.fixture(scope="module")
def first_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "s.csv"
    # a short proof budget: ex2's tracking spec is not proved in it, so each row is verified with the fraction left
    code = cli.main(["sweep", EX2, "--vary", "specs[1].bound=1.8,2.2", "--starts", "1", "--jobs", "2", "--quiet",
                     "--prove-time", "3", "-o", str(out)])
    return code, out


def test_rows_are_verified_and_hold_on_independent_plants(first_run):
    code, out = first_run
    assert code == 0
    rows = _rows(out)
    assert [float(r["specs[1].bound"]) for r in rows] == [1.8, 2.2]
    for r in rows:
        assert r["status"] == "verified"
        # the proof's fractions, empty for a spec it did not reach: the budget may go to a larger margin's design
        # before a smaller margin's design replaces it (:mod:`qftopt.synth.margins`)
        left = [r[c] for c in r if c.startswith("left:")]
        assert len(left) == 3 and all(f == "" or 0 <= float(f) <= 1 for f in left)
        assert r["left:tracking (W7)"] == "" or float(r["left:tracking (W7)"]) > 0  # not proved in 3 s
        num, den = json.loads(r["controller_num"]), json.loads(r["controller_den"])
        g = np.polyval(num, 1000j) / np.polyval(den, 1000j)  # the problem's high frequency
        assert 20 * np.log10(abs(g)) == pytest.approx(float(r["gain_hf_db"]), abs=1e-6)
        assert _sensitivity_peak(num, den) <= float(r["specs[1].bound"]) * (1 + 1e-6)
        assert all(float(r[c]) >= 0 for c in r if c.startswith("margin_db:"))


def test_rerun_skips_done_points_and_warm_starts_a_new_one(first_run, monkeypatch):
    _, out = first_run
    before = _rows(out)
    monkeypatch.setattr(sw, "solve_point", lambda *a: pytest.fail("a point already in the CSV was solved again"))
    assert cli.main(["sweep", EX2, "--vary", "specs[1].bound=1.8,2.2", "--quiet", "--starts", "1", "--no-prove",
                     "-o", str(out)]) == 0
    assert _rows(out) == before
    monkeypatch.undo()
    calls, real = [], sw.solve_point

    def spy(*args):
        calls.append(args)
        return real(*args)

    monkeypatch.setattr(sw, "solve_point", spy)
    assert cli.main(["sweep", EX2, "--vary", "specs[1].bound=1.8:2.2:3", "--quiet", "--starts", "1", "--no-prove",
                     "-o", str(out)]) == 0
    rows = _rows(out)
    assert len(calls) == 1 and calls[0][2] == (("specs[1].bound", 2.0),)
    assert [float(r["specs[1].bound"]) for r in rows] == [1.8, 2.0, 2.2]
    assert rows[1]["warm_start_from"] == "0"  # the nearest solved point (a tie with 2.2 goes to the lower index)
    assert rows[1]["status"] == "verified" and rows[1]["left:tracking (W7)"] == ""  # no proof ran
    # a looser sensitivity bound only enlarges the feasible set; with warm starts from the neighbours the
    # local search must not come out worse (the check of monotonicity)
    objective = [float(r["objective"]) for r in rows]
    assert objective[0] >= objective[1] - 1e-9 and objective[1] >= objective[2] - 1e-9, objective
    # a rerun over a sub-grid solves nothing and keeps the rows outside it
    assert cli.main(["sweep", EX2, "--vary", "specs[1].bound=2.0", "--quiet", "--starts", "1", "--no-prove",
                     "-o", str(out)]) == 0
    assert len(calls) == 1
    assert sorted(float(r["specs[1].bound"]) for r in _rows(out)) == [1.8, 2.0, 2.2]


@pytest.mark.parametrize("vary, field", [
    ("specs[7].bound=1:2:3", "specs[7]"),
    ("specs[1].bond=1:2:3", "specs[1].bond"),
    ("specs[1].bound=2:1:0", "--vary specs[1].bound"),
    ("specs[1].bound=-1:2:3", "specs[1].bound"),
    ("specs[1].bound=0:2:3", "--vary specs[1].bound"),  # with --log below
    ("specs[1].bound", "--vary"),
])
def test_bad_vary_is_one_line_exit_2(vary, field, tmp_path, capsys):
    argv = ["sweep", EX2, "--vary", vary, "-o", str(tmp_path / "x.csv")] + (["--log"] if vary.startswith(
        "specs[1].bound=0") else [])
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and field in err, err
    assert not (tmp_path / "x.csv").exists()


def test_dask_local_cluster(tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as c:
        out = tmp_path / "d.csv"
        assert cli.main(["sweep", EX2, "--vary", "specs[1].bound=2.0", "--starts", "1", "--quiet", "--no-prove",
                         "--executor", f"dask://{c.scheduler_address}", "-o", str(out)]) == 0
    (row,) = _rows(out)
    assert row["status"] == "verified"
    assert _sensitivity_peak(json.loads(row["controller_num"]), json.loads(row["controller_den"])) <= 2.0 * (1 + 1e-6)


def test_a_failed_point_has_its_status_and_binding_spec_and_no_objective(write_problem, tmp_path, capsys):
    text = (ROOT / "problems" / "qft_toolbox_ex2.toml").read_text(encoding="utf-8")
    no_reference = write_problem(text[: text.index("[reference]")])  # the start then comes from the global stage
    out = tmp_path / "f.csv"
    assert cli.main(["sweep", str(no_reference), "--vary", "specs[1].bound=1.01", "--starts", "1", "--quiet",
                     "--no-prove", "-o", str(out), "--plot", str(tmp_path / "f.png")]) == 0
    (row,) = _rows(out)
    assert row["status"] == "not converged"
    assert "clears the QFT bounds" in row["binding"]  # |S| <= 1.01 leaves no room on the Nichols chart
    empty = ["objective", "k_hf_db", "gain_hf_db", "controller_num"]
    empty += [c for c in row if c.startswith(("margin", "worst", "left"))]
    assert all(row[c] == "" for c in empty)
    assert "not converged" in capsys.readouterr().out
