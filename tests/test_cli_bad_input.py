"""`qftopt check`: bad input is one line naming the field, exit 2, never a traceback; exit codes; --json keys."""

from __future__ import annotations

import json

import numpy as np
import pytest

from qftopt import cli

GOOD = """\
name = "loose"
[parameters]
a = { min = 1.0, max = 2.0 }
[[plants]]
name = "P"
tf = "a/(s + 1)"
[grid]
design = [0.1, 1.0, 10.0]
check = { min = 0.01, max = 100, points = 300 }
[[specs]]
kind = "stability"
bound = 2.0
[[specs]]
kind = "sensitivity"
bound = 2.0
[[specs]]
kind = "tracking"
upper = "2"
lower = "0.001/(s + 1)**2"
[reference]
controller = "1/s"
"""


def run(argv: list[str], capsys) -> tuple[int, str, str]:
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def assert_bad(code: int, err: str, field: str) -> None:
    assert code == 2
    assert "Traceback" not in err and "internal error" not in err
    assert err.count("\n") == 1 and err.startswith("qftopt: error:"), err
    assert field in err, f"{field!r} not in {err!r}"


def _sub(old: str, new: str) -> str:
    assert old in GOOD
    return GOOD.replace(old, new)


BAD_PROBLEMS = {
    "malformed TOML": (GOOD + "name = = 3\n", "malformed TOML"),
    "unknown top-level key": ("bogus = 1\n" + GOOD, "bogus: unknown key"),
    "unknown nested key": (_sub('kind = "sensitivity"\nbound = 2.0', 'kind = "sensitivity"\nbonud = 2.0'),
                           "specs[1].bonud: unknown key"),
    "unknown parameter key": (_sub("max = 2.0 }", "max = 2.0, nominl = 1.5 }"), "parameters.a.nominl"),
    "missing plants": (_sub('[[plants]]\nname = "P"\ntf = "a/(s + 1)"\n', ""), "plants: missing required field"),
    "missing tf": (_sub('tf = "a/(s + 1)"\n', ""), "plants[0].tf: missing required field"),
    "missing bound": (_sub('kind = "stability"\nbound = 2.0', 'kind = "stability"'), "specs[0].bound: missing"),
    "missing lower": (_sub('lower = "0.001/(s + 1)**2"\n', ""), "specs[2].lower: missing"),
    "reversed parameter range": (_sub("min = 1.0, max = 2.0", "min = 3.0, max = 2.0"), "parameters.a: reversed range"),
    "reversed frequency range": (_sub("min = 0.01, max = 100", "min = 100, max = 0.01"), "grid.check: reversed range"),
    "zero bound": (_sub("kind = \"stability\"\nbound = 2.0", "kind = \"stability\"\nbound = 0"), "specs[0].bound"),
    "negative bound": (_sub("kind = \"stability\"\nbound = 2.0", "kind = \"stability\"\nbound = -1.6"),
                       "specs[0].bound: must be positive"),
    "negative bound expression": (_sub("kind = \"stability\"\nbound = 2.0", "kind = \"stability\"\nbound = \"-1.6\""),
                                  "specs[0].bound: must be positive"),
    "zero bound expression": (_sub("kind = \"stability\"\nbound = 2.0", "kind = \"stability\"\nbound = \"2*0\""),
                              "specs[0].bound: must be positive"),
    "infinite weight": (_sub("kind = \"stability\"\nbound = 2.0", "kind = \"stability\"\nbound = \"1/(s - s)\""),
                        "specs[0].bound"),
    "zero tracking bound": (_sub('upper = "2"', 'upper = "0*s"'), "specs[2].upper: is identically zero"),
    "undeclared name": (_sub("a/(s + 1)", "b/(s + 1)"), "plants[0].tf: undeclared name 'b'"),
    "code execution": (_sub('"a/(s + 1)"', "'__import__(\"os\").system(\"true\")'"), "plants[0].tf"),
    "attribute access": (_sub('"a/(s + 1)"', "'s.__class__'"), "plants[0].tf"),
    "zero plant 0*s": (_sub("a/(s + 1)", "0*s"), "plants[0].tf: is identically zero"),
    "zero plant s - s": (_sub("a/(s + 1)", "s - s"), "plants[0].tf: is identically zero"),
    "zero plant up to rounding": (_sub("a/(s + 1)", "(s+3)**3 - (s**3 + 9*s**2 + 27*s + 27)"),
                                  "plants[0].tf: is identically zero"),
    "zero sensor": (_sub("[grid]", '[sensor]\ntf = "0"\n[grid]'), "sensor.tf: is identically zero"),
    "bad spec kind": (_sub('kind = "stability"', 'kind = "stabilty"'), "specs[0].kind"),
    "nominal outside range": (_sub("max = 2.0 }", "max = 2.0, nominal = 5 }"), "parameters.a.nominal"),
    "too many frequencies": (_sub("points = 300", "points = 100000000000"), "grid.check.points"),
    "delayed reference": (_sub('controller = "1/s"', 'controller = "exp(-s)/s"'), "reference.controller"),
    "huge exponent": (_sub("a/(s + 1)", "a/(s/1e6 + 1)**1000000"), "plants[0].tf"),
    "bad tracking mode": (_sub('kind = "tracking"', 'kind = "tracking"\nmode = "spreed"'), "specs[2].mode: must be one of"),
    "tracking mode not a string": (_sub('kind = "tracking"', 'kind = "tracking"\nmode = 1'), "specs[2].mode"),
    "mode on a magnitude spec": (_sub('kind = "sensitivity"', 'kind = "sensitivity"\nmode = "spread"'),
                                 "specs[1].mode: only a tracking spec"),
    "spread mode without prefilter corners": (_sub('kind = "tracking"', 'kind = "tracking"\nmode = "spread"'),
                                              "specs[2].mode: 'spread' needs a [prefilter]"),
}


@pytest.mark.parametrize("case", sorted(BAD_PROBLEMS))
def test_bad_problem_file(case, write_problem, capsys):
    text, field = BAD_PROBLEMS[case]
    code, out, err = run(["check", str(write_problem(text))], capsys)
    assert_bad(code, err, field)
    assert out == ""


def test_missing_problem_file(tmp_path, capsys):
    missing = tmp_path / "nope.toml"
    code, _, err = run(["check", str(missing)], capsys)
    assert_bad(code, err, str(missing))
    assert "no such file" in err


BAD_DESIGNS = {
    "not JSON": ("{bad", "not a readable JSON design"),
    "not an object": ("[1, 2]", "expected a JSON object"),
    "no controller": ('{"prefilter": {"num": [1], "den": [1]}}', "controller: missing required field"),
    "num not a list": ('{"controller": {"num": "x", "den": [1, 0]}}', "controller.num"),
    "den missing": ('{"controller": {"num": [1]}}', "controller.den"),
    "zero den": ('{"controller": {"num": [1], "den": [0, 0]}}', "controller.den: is identically zero"),
    "bool coefficient": ('{"controller": {"num": [true], "den": [1, 0]}}', "controller.num"),
    "prefilter not an object": ('{"controller": {"num": [1], "den": [1, 0]}, "prefilter": 3}', "prefilter"),
    "overflowing coefficients": ('{"controller": {"num": [1e308, 1e308], "den": [1e-308, 0]}}', "controller"),
    # issue 16, item 5: a degree that would hang the certificate, coefficients whose roots overflow
    "degree 5000": (json.dumps({"controller": {"num": [1] * 5000, "den": [1] * 5001}}),
                    "controller.num: degree 4999 is above the limit"),
    "1e308 denominator": ('{"controller": {"num": [1, 1], "den": [1, 1e308, 1e308]}}', "controller: coefficients"),
}


@pytest.mark.parametrize("case", sorted(BAD_DESIGNS))
def test_bad_design_json(case, write_problem, tmp_path, capsys):
    text, field = BAD_DESIGNS[case]
    design = tmp_path / "DESIGN.json"
    design.write_text(text)
    code, _, err = run(["check", str(write_problem(GOOD)), "--design", str(design)], capsys)
    assert_bad(code, err, field)
    assert str(design) in err


def test_missing_design_json(write_problem, tmp_path, capsys):
    missing = tmp_path / "none.json"
    code, _, err = run(["check", str(write_problem(GOOD)), "--design", str(missing)], capsys)
    assert_bad(code, err, str(missing))


@pytest.mark.parametrize("argv", [["check", "--bogus"], ["check"], ["check", "x.toml", "--design"], ["nosuch"], []])
def test_bad_flags(argv, capsys):
    try:
        code = cli.main(argv)
    except SystemExit as exc:  # argparse's error path
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "Traceback" not in err


# Plants many orders of magnitude below the bounds, with G = 1/s: |T| = |L/(1 + L)| is so small that the tracking
# spec's lower bound 0.001/|jw + 1|^2 fails by hundreds of dB. Each case's |L(jw)|
# is typed here; the closed loops are unstable: (1) and (2) keep a pole at s = 0 (P's zero cancels the integrator:
# s + 1e-300 s, s (s + 1) + 1e-300 s), and (3)'s 1e-22 s^5 + s^2 + 1e-30 s + 1e-22 has two roots with s^3 near
# -1e22 in the right half-plane.
TINY = {
    "0*s + 1e-300*s": lambda s: 1e-300 * s / s,
    "1e-300*s/(s + 1)": lambda s: 1e-300 / (s + 1),
    "1e-22/(1e-22*s**4 + s + 1e-30)": lambda s: 1e-22 / (s * (1e-22 * s**4 + s + 1e-30)),
}


@pytest.mark.parametrize("tf", sorted(TINY))
def test_tiny_but_nonzero_plants_are_checked_not_crashed(tf, write_problem, capsys):
    code, out, err = run(["check", str(write_problem(_sub("a/(s + 1)", tf))), "--json"], capsys)
    assert code == 1 and err == ""
    report = json.loads(out)
    assert report["status"] == "violated" and report["stable"] is False
    s = 1j * np.geomspace(0.01, 100, 300)  # the file's check grid
    L = TINY[tf](s)
    excess = 20 * np.log10(np.abs(0.001 / (s + 1) ** 2) / np.abs(L / (1 + L)))
    tracking = report["specs"][2]
    assert tracking["status"] == "violated" and tracking["worst"] == pytest.approx(excess.max(), rel=1e-9)
    assert tracking["at"]["frequency"] == pytest.approx(abs(s[np.argmax(excess)]), rel=1e-9)


# ---------------------------------------------------------------- exit codes and the JSON contract


def _assert_json_contract(report: dict, n_specs: int) -> None:
    assert isinstance(report["ok"], bool) and isinstance(report["stable"], bool)
    assert isinstance(report["max_closed_loop_real_part"], float)
    assert len(report["specs"]) == n_specs
    for spec in report["specs"]:
        assert {"kind", "worst", "bound", "ok", "at"} <= set(spec)
        assert isinstance(spec["kind"], str) and isinstance(spec["ok"], bool)
        assert isinstance(spec["worst"], float) and isinstance(spec["bound"], float)
        assert set(spec["at"]) >= {"plant", "parameters", "frequency"}
        assert isinstance(spec["at"]["plant"], str) and isinstance(spec["at"]["parameters"], dict)
        assert isinstance(spec["at"]["frequency"], float) and spec["at"]["frequency"] > 0


def test_exit_0_when_everything_holds(write_problem, capsys):
    path = write_problem(GOOD)
    code, out, err = run(["check", str(path), "--json"], capsys)
    assert code == 0 and err == ""
    report = json.loads(out)
    _assert_json_contract(report, 3)
    assert report["ok"] and report["stable"] and report["max_closed_loop_real_part"] < 0
    # the loop a/(s(s+1)) + 1: poles of s^2 + s + a; largest real part -1/2 for a in [1, 2]
    assert report["max_closed_loop_real_part"] == pytest.approx(-0.5, abs=1e-9)
    assert report["status"] == "proved" and all(s["status"] == "proved" for s in report["specs"])
    assert report["proof"]["ok"] and report["proof"]["stability"]["status"] == "proved"
    code, out, _ = run(["check", str(path)], capsys)
    assert code == 0 and out.splitlines()[-1].startswith("PROVED") and "CERTIFIED" not in out


def test_exit_4_when_verified_but_not_proved(write_problem, capsys):
    code, out, _ = run(["check", str(write_problem(GOOD)), "--no-prove", "--json"], capsys)
    report = json.loads(out)
    assert code == 4 and report["status"] == "verified" and report["proof"] is None
    assert all(s["status"] == "verified" and s["proof"] is None for s in report["specs"])
    code, out, _ = run(["check", str(write_problem(GOOD)), "--no-prove"], capsys)
    assert code == 4 and out.splitlines()[-1].startswith("VERIFIED") and "did not run" in out.splitlines()[-1]


@pytest.mark.parametrize("args, flag", [(["--no-prove", "--prove-time", "5"], "--prove-time: not with --no-prove"),
                                        (["--prove-time", "0"], "--prove-time: must be a positive"),
                                        (["--prove-time", "inf"], "--prove-time: must be a positive"),
                                        (["--prove-time", "3", "--time-limit", "3"], "--time-limit: is the old name")])
def test_bad_proof_budget(args, flag, write_problem, capsys):
    code, _, err = run(["check", str(write_problem(GOOD)), *args], capsys)
    assert_bad(code, err, flag)


@pytest.mark.parametrize("args, flag", [(["--polish-time", "0"], "--polish-time: must be a positive"),
                                        (["--polish-time", "nan"], "--polish-time: must be a positive"),
                                        (["--bound-time", "-1"], "--bound-time: must be a positive")])
def test_bad_solve_budgets(args, flag, write_problem, capsys):
    code, _, err = run(["solve", str(write_problem(GOOD)), *args], capsys)
    assert_bad(code, err, flag)


def test_exit_1_for_the_paper_design(pump_path, capsys):
    code, out, err = run(["check", str(pump_path), "--design", "reference", "--json"], capsys)
    assert code == 1 and err == ""
    report = json.loads(out)
    _assert_json_contract(report, 3)
    assert report["ok"] is False and report["stable"] is True
    failing = [s["kind"] for s in report["specs"] if not s["ok"]]
    assert failing == ["sensitivity"]


def test_exit_1_for_an_unstable_loop_that_meets_the_magnitude_bounds(write_problem, capsys):
    """|L/(1+L)| and |1/(1+L)| can stay bounded while 1 + L has a RHP zero: stability is a separate proof."""
    text = _sub('controller = "1/s"', 'controller = "-1/s"').replace("bound = 2.0", "bound = 1e6")
    text = text.replace('upper = "2"', 'upper = "1e6"').replace('lower = "0.001/(s + 1)**2"', 'lower = "1e-12"')
    code, out, _ = run(["check", str(write_problem(text)), "--json"], capsys)
    report = json.loads(out)
    assert code == 1 and report["stable"] is False and report["max_closed_loop_real_part"] > 0
    assert all(s["ok"] for s in report["specs"])
