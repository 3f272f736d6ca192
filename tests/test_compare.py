"""``qftopt compare`` shows the trade-off: the worst load-force transfer |P_d/(1+L)| below crossover, per design.

On the pump, the disturbance paths are typed here from the paper's eqs. (1)-(10) (the problem file's header
derives them) and evaluated over the check family's grid with NumPy: the comparison's worst value, its plant and
frequency must be that brute force's. The issue that asked for the row measured the optimised design about 2x
worse than the paper's there.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from conftest import AA, ALPHA, horner, paper_plant, paper_response

import qftopt
from qftopt.studies.compare import format_comparison

ROOT = Path(__file__).resolve().parents[1]
GRID = {"tau": np.linspace(2.3, 4.0, 3), "km": np.linspace(5.6, 6.0, 3), "c": np.geomspace(2.20e-12, 7.03e-12, 3),
        "m": np.linspace(9.0, 11.0, 3), "f": np.linspace(600.0, 1200.0, 3)}  # Table 1, 3 points (parameter_points)
K = np.geomspace(1.88e-10, 37.6e-10, 3)
NOMINAL = {"tau": 3.0, "km": 5.8, "c": 3.46e-12, "m": 10.0, "f": 900.0}
K_NOMINAL = np.sqrt(1.88e-10 * 37.6e-10)


def disturbance(model: str, s, tau, km, c, m, f, ka=None, kb=None):
    """v/F_L with u = 0: -C s / (m C s^2 + C f s + (1 + alpha^2) Aa^2) in quadrants I, II; -C s (C s + K) / D(s)."""
    if model in ("P1", "P2"):
        return -c * s / (m * c * s**2 + c * f * s + (1 + ALPHA**2) * AA**2)
    _, den, _ = paper_plant(model, tau, km, c, m, f, ka, kb)
    return -c * s * (c * s + (kb if model == "P3" else ka)) / horner(den, s)


def plants():
    for model, extra in (("P1", None), ("P2", None), ("P3", "kb"), ("P4", "ka")):
        grids = dict(GRID, **({extra: K} if extra else {}))
        yield model, dict(NOMINAL, **({extra: K_NOMINAL} if extra else {}))
        for corner in itertools.product(*grids.values()):
            yield model, dict(zip(grids, corner))


@pytest.fixture(scope="module")
def comparison(pump):
    return qftopt.compare(pump, ROOT / "docs" / "designs" / "pump_actuator.json", against="reference")


def test_disturbance_below_crossover_is_the_brute_force(pump, comparison):
    w_all = np.asarray(pump.grid.check)
    top = min(d["crossover_range"][0] for d in comparison["designs"])
    w = w_all[w_all <= top]
    s = 1j * w
    H = 1 / (0.025 * s + 1)
    names = {"tau_m": "tau", "Km": "km", "C": "c", "m_rod": "m", "f": "f", "Ka": "ka", "Kb": "kb"}
    for d in comparison["designs"]:
        got = d["disturbance_below_crossover"]
        assert got["band"] == top
        design = qftopt.load_design(ROOT / "docs" / "designs" / "pump_actuator.json") if d["name"] != "reference" \
            else qftopt.reference_design(pump)
        G = design.controller.freqresp(w)
        peak = max(np.abs(disturbance(m, s, **p) / (1 + G * paper_response(m, s, **p) * H)).max() for m, p in plants())
        assert got["worst"] == pytest.approx(peak, rel=1e-9)
        at = {names[k]: v for k, v in got["parameters"].items()}
        s0 = 1j * got["frequency"]
        g0 = design.controller.freqresp(np.array([got["frequency"]]))[0]
        value = abs(disturbance(got["plant"], s0, **at) / (1 + g0 * paper_response(got["plant"], s0, **at)
                                                             / (0.025 * s0 + 1)))
        assert value == pytest.approx(got["worst"], rel=1e-9)
    optimised, paper = (d["disturbance_below_crossover"]["worst"] for d in comparison["designs"])
    assert 1.5 < optimised / paper < 2.5  # "about 2x worse" (issue 20)
    text = format_comparison(comparison)
    row = next(ln for ln in text.splitlines() if ln.startswith("worst |Pd/(1+L)|"))
    assert f"w <= {top:.3g} rad/s" in row and f"{optimised / paper:.2f}x the other's" in row


def test_no_row_without_disturbance_paths():
    problem = qftopt.load_problem(ROOT / "problems" / "qft_toolbox_ex2.toml")
    cmp = qftopt.compare(problem, "reference")
    assert all("disturbance_below_crossover" not in d for d in cmp["designs"])
    assert "Pd/(1+L)" not in format_comparison(cmp)


def test_step_rows_and_the_step_envelope_figure(tmp_path, capsys):
    """The step problem of the toolbox plant: both designs' envelope rows, and the figure's responses against
    scipy.signal.step of the loop typed here (P = k a/(s (s + a)), H = 1)."""
    import json

    from scipy import signal

    from qftopt import cli
    from qftopt.qft import family as fam
    from qftopt.studies.figures import step_envelopes

    problem = qftopt.load_problem(ROOT / "problems" / "qft_toolbox_step.toml")
    ours = ROOT / "docs" / "designs" / "qft_toolbox_ex2.json"
    assert cli.main(["compare", str(problem.path), str(ours), "--against", str(ours), "--figures", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "step (20 %, 2 s): step envelope" in out and (tmp_path / "step_envelopes.png").is_file()
    design = qftopt.load_design(ours)
    family = fam.build(problem)
    fig = step_envelopes(problem, [design], family)
    ax = fig.axes[0]
    lines = [ln for ln in ax.get_lines() if len(ln.get_xdata()) > 2][: family.size]
    data = json.loads(ours.read_text())
    nG, dG, nF, dF = (np.asarray(data[b][k]) for b in ("controller", "prefilter") for k in ("num", "den"))
    t = lines[0].get_xdata()
    lo, hi = problem.specs[2].step.envelope(t)
    fractions = []
    for row, line in enumerate(lines):
        k, a = family.values["k"][row], family.values["a"][row]
        nP, dP = np.array([k * a]), np.array([1.0, a, 0.0])
        num = np.polymul(np.polymul(nF, nG), nP)
        den = np.polymul(dF, np.polyadd(np.polymul(dG, dP), np.polymul(nG, nP)))
        _, y = signal.step((num, den), T=t)
        np.testing.assert_allclose(line.get_ydata(), y, atol=1e-6)
        fractions.append(np.mean((y >= lo - 1e-6) & (y <= hi + 1e-6)))
    assert f"inside the envelope {100 * min(fractions):.1f} % of the time (worst plant)" in ax.get_title()
