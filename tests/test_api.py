"""The public API (``import qftopt``), ``Problem.replace``, python-control conversion, Tustin and ``qftopt export``.

Expected values come from elsewhere: a replaced problem is compared with the problem parsed from an edited
copy of the file's text; frequency responses with python-control's own evaluation; the sampled controller
with ``control.sample_system`` and ``scipy.signal.cont2discrete``; the exported C code, compiled and run,
with ``scipy.signal.lfilter``.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import control
import numpy as np
import pytest
from conftest import PUMP, ROOT
from scipy.signal import cont2discrete, lfilter

import qftopt
from qftopt import cli
from qftopt.errors import ProblemError

EX2 = ROOT / "problems" / "qft_toolbox_ex2.toml"
EX2_DESIGN = ROOT / "docs" / "designs" / "qft_toolbox_ex2.json"
PUMP_DESIGN = ROOT / "docs" / "designs" / "pump_actuator.json"
PUMP_TEXT = PUMP.read_text(encoding="utf-8")


def _edited(write_problem, old: str, new: str):
    assert PUMP_TEXT.count(old) == 1, old
    return qftopt.load_problem(write_problem(PUMP_TEXT.replace(old, new)))


@pytest.mark.parametrize("path, value, old, new", [
    ("specs[2].bound", 1.5, "bound = 1.8", "bound = 1.5"),
    ("parameters.Ka.max", 5e-9, "Ka    = { min = 1.88e-10, max = 37.6e-10,", "Ka    = { min = 1.88e-10, max = 5e-9,"),
    ("sensor.tf", "1/(0.05*s + 1)", 'tf = "1/(0.025*s + 1)"', 'tf = "1/(0.05*s + 1)"'),
    ("controller.real_poles", 3, "real_poles = 2\nbox = [0.01, 10000]", "real_poles = 3\nbox = [0.01, 10000]"),
    ("prefilter.max_hf_gain", None, "max_hf_gain = 1.0\n", ""),
    ("objective.frequency", 50.0, "\nfrequency = 100\n", "\nfrequency = 50\n"),
])
def test_replace_gives_the_problem_of_the_edited_file(pump, write_problem, path, value, old, new):
    replaced = pump.replace(path, value)
    assert replaced == _edited(write_problem, old, new)
    assert replaced != pump
    assert pump == qftopt.load_problem(PUMP)  # the original is unchanged


@pytest.mark.parametrize("path, value, field", [
    ("specs[7].bound", 1.0, "specs[7]"),
    ("specs[1].bond", 1.0, "specs[1].bond"),
    ("parameters.Kz.max", 1.0, "parameters.Kz"),
    ("parameters.Ka.max", 1e-12, "parameters.Ka"),
    ("specs[1].bound", -2.0, "specs[1].bound"),
    ("controller.real_poles", 1.5, "controller.real_poles"),
    ("nonsense", 1, "nonsense"),
    ("specs..bound", 1, "specs..bound"),
    ("sensor.tf", "__import__('os')", "sensor.tf"),
])
def test_replace_rejects_bad_input_naming_the_field(pump, path, value, field):
    with pytest.raises(ProblemError) as err:
        pump.replace(path, value)
    assert str(err.value).startswith(field), str(err.value)


def test_import_qftopt_is_cheap():
    code = ("import sys, qftopt; assert callable(qftopt.load_problem); "
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'casadi', 'cvxpy', 'matplotlib', 'control'}))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60,
                          check=False)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def test_to_control_matches_qftopt_evaluation():
    design = qftopt.load_design(PUMP_DESIGN)
    G, F = design.to_control()
    w = np.geomspace(1e-2, 1e4, 200)
    for ours, theirs in ((design.controller, G), (design.prefilter, F)):
        assert isinstance(theirs, control.TransferFunction)
        np.testing.assert_allclose(ours.freqresp(w), theirs(1j * w), rtol=1e-9)


def test_from_control_round_trip_and_rejections():
    G = control.tf([3.0, 6.0], [1.0, 5.0, 0.0])  # 3 (s + 2) / (s (s + 5))
    F = control.tf([4.0], [1.0, 4.0])
    d = qftopt.Design.from_control(G, F, name="hand")
    w = np.geomspace(0.1, 100, 50)
    np.testing.assert_allclose(d.controller.freqresp(w), G(1j * w), rtol=1e-12)
    np.testing.assert_allclose(d.prefilter.freqresp(w), F(1j * w), rtol=1e-12)
    assert qftopt.Design.from_control(G).prefilter.freqresp(w) == pytest.approx(np.ones(w.size))
    with pytest.raises(ProblemError, match="controller"):
        qftopt.Design.from_control(control.tf([1.0], [1.0, 1.0], 0.01))


@pytest.mark.parametrize("prewarp", [None, 100.0, 1000.0])
def test_tustin_matches_python_control_and_scipy(prewarp):
    design = qftopt.load_design(PUMP_DESIGN)
    ts = 1e-3
    sampled = design.to_discrete(ts, prewarp=prewarp)
    for key, block in (("controller", design.controller), ("prefilter", design.prefilter)):
        ours = getattr(sampled, key)
        ref = control.sample_system(block.to_control(), ts, method="tustin", prewarp_frequency=prewarp)
        num, den = np.ravel(ref.num[0][0]), np.ravel(ref.den[0][0])
        np.testing.assert_allclose(ours.den, den / den[0], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(ours.num, np.concatenate([np.zeros(ours.num.size - num.size), num]) / den[0],
                                   rtol=1e-7, atol=1e-13)
        if prewarp is None:
            nd, dd, _ = cont2discrete((block.num, block.den), ts, method="bilinear")
            np.testing.assert_allclose(ours.num, np.ravel(nd) / dd[0], rtol=1e-7, atol=1e-13)
        else:  # prewarping: the sampled response equals the continuous one at the prewarp frequency
            assert ours.freqresp(prewarp) == pytest.approx(block.freqresp(prewarp), rel=1e-9)


def test_tustin_rejects_bad_sampling():
    d = qftopt.load_design(PUMP_DESIGN)
    with pytest.raises(ProblemError, match="prewarp"):
        d.to_discrete(1e-3, prewarp=4000.0)  # above pi/ts
    with pytest.raises(ProblemError, match="ts"):
        d.to_discrete(-1.0)
    with pytest.raises(ProblemError, match="method"):
        d.to_discrete(1e-3, method="zoh")


def test_export_json_and_compiled_c_agree_with_lfilter(tmp_path, capsys):
    assert cli.main(["export", str(PUMP_DESIGN), "--ts", "0.001", "--prewarp", "50"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["ts"] == 0.001 and data["prewarp"] == 50.0
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    assert cli.main(["export", str(PUMP_DESIGN), "--ts", "0.001", "--prewarp", "50", "--format", "c",
                     "-o", str(tmp_path / "qftopt_design.h")]) == 0
    x = np.sin(0.7 * np.arange(400)) + (np.arange(400) > 50)
    driver = tmp_path / "main.c"
    driver.write_text('#include <stdio.h>\n#include "qftopt_design.h"\nint main(void) {\n'
                      "  qftopt_G_state g = {0}; qftopt_F_state f = {0}; double x;\n"
                      '  while (scanf("%lf", &x) == 1) printf("%.17g %.17g\\n", qftopt_G_step(&g, x), '
                      "qftopt_F_step(&f, x));\n  return 0;\n}\n")
    exe = tmp_path / "run"
    subprocess.run([cc, "-std=c99", "-O2", "-Wall", "-Werror", "-o", str(exe), str(driver)], check=True, timeout=60)
    done = subprocess.run([str(exe)], input="\n".join(f"{v:.17g}" for v in x), capture_output=True, text=True,
                          check=True, timeout=60)
    y = np.loadtxt(done.stdout.splitlines())
    for col, key in enumerate(("controller", "prefilter")):
        ref = lfilter(data[key]["num"], data[key]["den"], x)
        np.testing.assert_allclose(y[:, col], ref, rtol=1e-7, atol=1e-9 * np.abs(ref).max())


def test_export_bad_input_is_one_line(capsys):
    assert cli.main(["export", str(PUMP_DESIGN), "--ts", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--ts" in err
    assert cli.main(["export", str(PUMP_DESIGN), "--ts", "0.001", "--prewarp", "1e6"]) == 2
    assert "--prewarp" in capsys.readouterr().err


def test_export_takes_the_sampling_the_design_file_records(tmp_path, capsys):
    import tomllib

    from qftopt.studies.designfile import sampling_dict

    sampled = ROOT / "problems" / "pump_actuator_sampled.toml"
    ts = tomllib.loads(sampled.read_text())["controller"]["sample_time"]
    recorded = sampling_dict(qftopt.load_problem(sampled))
    assert recorded == {"sampling": {"sample_time": ts, "prewarp": None}}
    data = json.loads(PUMP_DESIGN.read_text())
    path = tmp_path / "design.json"
    path.write_text(json.dumps({**data, "sampling": {"sample_time": ts, "prewarp": 50.0}}))
    assert cli.main(["export", str(path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["ts"], out["prewarp"]) == (ts, 50.0)
    assert cli.main(["export", str(path), "--ts", "0.002"]) == 0  # the flag wins
    assert json.loads(capsys.readouterr().out)["ts"] == 0.002
    assert cli.main(["export", str(PUMP_DESIGN)]) == 2  # a continuous design and no --ts
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--ts" in err
    path.write_text(json.dumps({**data, "sampling": {"sample_time": -1}}))
    assert cli.main(["export", str(path)]) == 2
    assert "sampling.sample_time" in capsys.readouterr().err


def ex2_loops(G: np.ndarray, w: np.ndarray, n: int = 31) -> np.ndarray:
    """L = G P over an n x n log grid of k, a in [1, 10] for toolbox example 2, P = k a / (s (s + a)): (n*n, w)."""
    k, a = (v.ravel()[:, None] for v in np.meshgrid(np.geomspace(1, 10, n), np.geomspace(1, 10, n)))
    return G * k * a / (1j * w * (1j * w + a))


def ex2_reference(s):
    """The [reference] controller of ex2, typed from its TOML."""
    return (3.0787e6 * s**2 + 3.5365e8 * s + 3.8529e8) / (s**3 + 1528.8 * s**2 + 1.0636e6 * s + 4.2810e7)


def ex2_reference_tracking_excess(k: float, a: float, w: np.ndarray) -> np.ndarray:
    """The tracking excess (dB) of the file's [reference] on ex2, typed from its TOML: G, F, T_U and T_L."""
    s = 1j * w
    F = 1 / (s**2 / 16 + 1.4 * s / 4 + 1)
    L = ex2_reference(s) * k * a / (s * (s + a))
    T = np.abs(F * L / (1 + L))
    up = np.abs(0.6584 * (s + 30) / (s**2 + 4 * s + 19.752))
    lo = np.abs(120 / (s**3 + 17 * s**2 + 82 * s + 120))
    return np.maximum(20 * np.log10(T / up), 20 * np.log10(lo / T))


def test_load_solve_certify_convert():
    """The issue's check: load, solve (warm-started from the stored design), certify, convert to python-control."""
    problem = qftopt.load_problem(EX2).replace("specs[1].bound", 1.9)
    stored = qftopt.load_design(EX2_DESIGN)
    sol = qftopt.solve(problem, starts=1, jobs=1, initial=stored, prove_time=None, bound_time=None)
    assert sol.status == "verified" and sol.ok and sol.report.proof is None  # no proof asked for
    report = qftopt.certify(problem, sol.design, prove_time=None)
    assert report.status == "verified" and report.stable
    (sens,) = [r for r in report.specs if r.kind == "sensitivity"]
    assert sens.bound == 1.9 and sens.worst <= 1.9 * (1 + 1e-9)
    # a brute-force scan of max |1/(1 + G P)| on a finer parameter grid than the check's: never above the
    # certificate's box worst, and close to it
    w = np.geomspace(0.01, 1e5, 20000)
    d = sol.design.controller
    scan = np.abs(1 / (1 + ex2_loops(np.polyval(d.num, 1j * w) / np.polyval(d.den, 1j * w), w))).max()
    assert scan <= sens.worst * (1 + 1e-9) and scan >= sens.worst * (1 - 1e-3)
    G, _ = sol.design.to_control()
    assert 20 * np.log10(abs(G(1j * 1000.0))) == pytest.approx(
        20 * np.log10(abs(sol.design.controller.freqresp(1000.0))), abs=1e-9)
    # the file's reference misses tracking by about 4e-5 dB at 0.1 rad/s on the plant k = 1, a = 10 (its TOML
    # says), and keeps its margins and sensitivity well inside the bounds
    assert ex2_reference_tracking_excess(1.0, 10.0, np.geomspace(0.1, 0.13, 301)).max() > 0
    L = ex2_loops(ex2_reference(1j * w), w)
    assert np.abs(L / (1 + L)).max() < 1.2 * 0.99 and np.abs(1 / (1 + L)).max() < 1.9 * 0.99
    cmp = qftopt.compare(problem, sol.design)
    assert [d["status"] for d in cmp["designs"]] == ["verified", "violated"]
    assert [s["ok"] for s in cmp["designs"][1]["specs"]] == [True, True, False]


def test_replace_fields_moves_a_range_at_once(pump, write_problem):
    with pytest.raises(ProblemError, match="parameters.Ka: reversed range"):
        pump.replace("parameters.Ka.min", 4e-9)  # above the file's max: invalid on its own
    both = pump.replace_fields({"parameters.Ka.min": 4e-9, "parameters.Ka.max": 5e-9})
    assert both == _edited(write_problem, "Ka    = { min = 1.88e-10, max = 37.6e-10,",
                           "Ka    = { min = 4e-9, max = 5e-9,")
