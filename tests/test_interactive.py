"""The callbacks of the interactive notebook (qftopt.studies.interactive, .specify) against the certificate and typed formulas.

* The vertex check of a slider point agrees with ``qftopt.certify`` (the whole check family and the box search) to
  1e-9 on the paper's design, whose worst plants are vertices; its worst values are recomputed at the reported
  plant and frequency from the paper's plants typed in ``conftest``.
* The sliders are the Bode-form parameters of the QFT Toolbox design (the numbers of its header); moving the gain
  scales the loop by exactly that factor.
* The Specify fields map to TOML values, the nearest stored design is the one nearest in log distance, and a
  solved point's coordinates match a NumPy brute force over the vertices.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import notebook_builder, paper_response

import qftopt
from qftopt.studies import interactive as ia
from qftopt.studies import specify as sy

ROOT = Path(__file__).resolve().parents[1]
NAMES = {"tau_m": "tau", "Km": "km", "C": "c", "m_rod": "m", "f": "f", "Ka": "ka", "Kb": "kb"}


def paper_loop(at: dict) -> complex:
    """L = G P H at the reported point, with the paper's G (27), the plant typed from the paper and H of the file."""
    s = 1j * at["frequency"]
    G = 200 * (s / 8 + 1) / (s * (s / 20 + 1) ** 2)
    P = paper_response(at["plant"], s, **{NAMES[k]: v for k, v in at["parameters"].items()})
    return G * P / (0.025 * s + 1)


@pytest.fixture(scope="module")
def pump_shaper(pump):
    return ia.Shaper(pump, frequencies=[2.0, 20.0])


def test_vertex_check_agrees_with_the_certificate_on_the_paper_design(pump, pump_shaper):
    paper = qftopt.reference_design(pump)
    snap = pump_shaper.evaluate(paper)
    full = qftopt.certify(pump, paper)
    assert snap.report.n_plants == 2 * 2**5 + 2 * 2**6 + 4  # P1, P2: 5 parameters; P3, P4: 6; and 4 nominals
    for v, c in zip(snap.report.specs, full.specs):
        assert v.worst == pytest.approx(c.worst, rel=1e-9, abs=1e-12), v.name
        assert v.ok == c.ok
    L = {r.kind: paper_loop(r.at) for r in snap.report.specs}
    worst = {r.kind: r.worst for r in snap.report.specs}
    assert abs(L["stability"] / (1 + L["stability"])) == pytest.approx(worst["stability"], rel=1e-9)
    assert abs(1 / (1 + L["sensitivity"])) == pytest.approx(worst["sensitivity"], rel=1e-9)
    assert worst["sensitivity"] > 1.8 and not snap.report.ok  # the paper's design misses (26)
    assert snap.report.stable == full.stable
    assert any("sensitivity (26)" in ln and "VIOLATED" in ln for ln in snap.lines())


def test_a_move_redraws_the_loop(pump, pump_shaper):
    k = pump_shaper.sliders(pump_shaper.vector(qftopt.reference_design(pump)))[0]
    assert k.name == "G.log_gain" and k.value == pytest.approx(200.0, rel=1e-12)  # eq. (27): 200/s at low frequency
    first = pump_shaper.render(pump_shaper.evaluate(pump_shaper.design_at({"G.log_gain": 200.0})))
    moved = pump_shaper.evaluate(pump_shaper.design_at({"G.log_gain": 260.0}))
    second = pump_shaper.render(moved)
    assert first[:8] == second[:8] == b"\x89PNG\r\n\x1a\n" and first != second
    by_hand = {r.kind: r.worst for r in moved.report.specs}
    assert abs(1 / (1 + 1.3 * paper_loop(moved.report.specs[2].at))) == pytest.approx(by_hand["sensitivity"], rel=1e-9)


def test_sliders_are_the_structure_parameters_of_the_toolbox_design():
    problem = qftopt.load_problem(ROOT / "problems" / "qft_toolbox_ex2.toml")
    shaper = ia.Shaper(problem, frequencies=[1.0, 10.0])
    got = {s.name: s for s in shaper.sliders()}
    # the header of qft_toolbox_ex2.toml: zeros -1.100, -113.77; poles -42.81, -742.99 +/- 669.29j; DC gain
    # 3.8529e8 / 4.2810e7 of G's coefficients; F = 1/(s^2/16 + 1.4 s/4 + 1)
    wn = np.hypot(742.99, 669.29)
    expected = {"G.log_gain": 3.8529e8 / 4.2810e7, "G.zero[0]": 1.100, "G.zero[1]": 113.77, "G.pole[0]": 42.81,
                "G.pole_pair[0].frequency": wn, "G.pole_pair[0].damping": 742.99 / wn,
                "F.pole_pair[0].frequency": 4.0, "F.pole_pair[0].damping": 0.7}
    for name, v in expected.items():
        assert got[name].value == pytest.approx(v, rel=2e-3), name
        assert got[name].lo <= got[name].value <= got[name].hi
    assert got["G.pole_pair[0].damping"].log is False and got["G.zero[0]"].log is True
    w = np.geomspace(0.1, 1e4, 50)
    before = shaper.design.controller.freqresp(w)
    after = shaper.design_at({"G.log_gain": 2 * got["G.log_gain"].value})
    np.testing.assert_allclose(after.controller.freqresp(w) / before, 2.0, rtol=1e-12)
    s = 1j * w
    np.testing.assert_allclose(after.prefilter.freqresp(w), 1 / (s**2 / 16 + 1.4 * s / 4 + 1), rtol=1e-12)


def test_fields_and_the_nearest_stored_design(pump):
    fields = {f.path: f for f in sy.fields(pump)}
    assert fields["specs[2].bound"].value == 1.8 and fields["prefilter.max_hf_gain"].value == 1.0
    assert fields["parameters.m_rod.max"].value == 11.0
    lag = fields["sensor.tf"]
    assert lag.value == 0.025 and lag.toml(0.05) == "1/(0.05*s + 1)"
    variant = pump.replace_fields({"sensor.tf": lag.toml(0.05)})
    assert variant.sensor_response(np.array([20.0]))[0] == pytest.approx(1 / (1 + 0.05j * 20), rel=1e-12)
    spec = sy.Specifier(pump, sy.stored_designs(ROOT / "docs" / "designs" / "studies"), versus="disturbance:0.5")
    # |log| distances: 2.0 is 0.095 from 2.2 and 0.105 from the file's 1.8; 0.07 is 0.34 from 0.05, 0.36 from 0.1;
    # 30 kg is 0.29 from 40 and 0.41 from 20
    assert spec.nearest({"specs[2].bound": 2.0}).fields == {"specs[2].bound": 2.2}
    assert spec.nearest({"specs[2].bound": 1.7}).fields == {}
    assert spec.nearest({"sensor.tf": "1/(0.07*s + 1)"}).fields == {"sensor.tf": "1/(0.05*s + 1)"}
    assert spec.nearest({"parameters.m_rod.max": 30.0}).fields == {"parameters.m_rod.max": 40.0}
    assert all(s.kind != "front" for s in [spec.nearest({})])


def test_solve_places_a_proved_point(write_problem):
    problem = qftopt.load_problem(write_problem(notebook_builder().MOTOR))  # the DC motor of notebook 04
    spec = sy.Specifier(problem, versus="sensitivity")
    out = spec.solve({"specs[0].bound": 1.4})
    assert out.status == "proved" and out.stored is not None and out.start.startswith("none")  # the solve's proof
    x, y = out.stored.point
    num, den = out.stored.design.controller.num, out.stored.design.controller.den
    assert y == pytest.approx(20 * np.log10(abs(num[0] / den[0])), abs=1e-9)  # k_hf = lim s G(s), relative degree 1
    w = np.asarray(problem.grid.check)
    s = 1j * w
    G = np.polyval(num, s) / np.polyval(den, s)
    k0, t0 = problem.parameter("k").nominal, problem.parameter("tau").nominal
    plants = [(k, t) for k in (0.5, 2.0) for t in (0.05, 0.2)] + [(k0, t0)]  # the corners of the file's box, nominal
    peak = max(np.abs(1 / (1 + G * k / (s * (t * s + 1)))).max() for k, t in plants)
    assert peak * (1 - 1e-9) <= x <= peak * (1 + 1e-3)
    assert spec.nearest({"specs[0].bound": 1.45}) is out.stored


def test_the_check_button_is_qftopt_check_with_its_spread_note():
    problem = qftopt.load_problem(ROOT / "problems" / "qft_toolbox_ex2.toml").replace("specs[2].mode", "spread")
    shaper = ia.Shaper(problem, frequencies=[1.0])
    mine, cli = shaper.check(), qftopt.certify(problem, shaper.design)
    assert [r.worst for r in mine.specs] == [r.worst for r in cli.specs] and mine.ok == cli.ok
    assert mine.notes == cli.notes and any("spread" in n for n in mine.notes)
