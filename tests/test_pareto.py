"""``qftopt pareto`` by the epsilon-constraint method on QFT Toolbox example 2 (k_hf against the noise gain).

Each point's noise-to-control peak max |G H/(1+L)| (H = 1 here) is recomputed from its controller
coefficients on a 25 x 25 log grid of the plant box (k, a in [1, 10]) with numpy, not qftopt's formulas.
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from conftest import ROOT

from qftopt import cli

EX2 = str(ROOT / "problems" / "qft_toolbox_ex2.toml")
W = np.geomspace(0.01, 1e5, 3000)


def _noise_peak(num, den) -> float:
    s = 1j * W
    G = np.polyval(num, s) / np.polyval(den, s)
    k, a = np.meshgrid(np.geomspace(1, 10, 25), np.geomspace(1, 10, 25))
    P = (k * a).ravel()[:, None] / (s * (s + a.ravel()[:, None]))
    return float(np.abs(G / (1 + G * P)).max())


def test_front_points_are_verified_and_trade_off(tmp_path, capsys):
    out, fig = tmp_path / "front.csv", tmp_path / "front.png"
    code = cli.main(["pareto", EX2, "--minimize", "hf_gain", "--versus", "noise_effort", "--points", "2",
                     "--range", "600:850", "--starts", "1", "--quiet", "--no-prove", "-o", str(out), "--plot", str(fig)])
    assert code == 0
    text = capsys.readouterr().out
    assert "the problem's [reference]" in text and "violated (violates tracking (W7))" in text
    assert "certified" not in text
    with out.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    bound = "specs[3].bound"  # the added noise_effort spec, after the file's three
    assert [float(r[bound]) for r in rows] == [600.0, 850.0]
    for r in rows:
        assert r["status"] == "verified"
        peak = _noise_peak(json.loads(r["controller_num"]), json.loads(r["controller_den"]))
        assert peak <= float(r[bound]) * (1 + 1e-6)
        assert peak <= float(r["worst:noise_effort"]) * (1 + 1e-6)  # the certificate's worst covers the grid
    # a looser bound enlarges the feasible set, so the tighter point cannot have the lower k_hf
    assert float(rows[0]["k_hf_db"]) >= float(rows[1]["k_hf_db"]) - 1e-6
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("argv, field", [
    (["--versus", "tracking:1"], "--versus"),
    (["--versus", "specs[2]"], "--versus"),  # the tracking spec has no constant bound
    (["--versus", "specs[9]"], "--versus"),
    (["--versus", "noise_effort", "--minimize", "gain_at:x"], "--minimize"),
    (["--versus", "noise_effort", "--points", "1"], "--points"),
])
def test_bad_input_is_one_line_exit_2(argv, field, tmp_path, capsys):
    assert cli.main(["pareto", EX2, *argv, "-o", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and field in err, err
