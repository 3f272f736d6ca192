"""The README's quickstart, run as printed: its problem file through ``solve`` and ``check``.

The returned design is then checked by a brute-force NumPy evaluation typed here from the file's formulas
(P = k/(s (tau s + 1)), the stability and tracking bounds), not by qftopt's own evaluators.
"""

import json
import re
import shlex
from pathlib import Path

import numpy as np

from qftopt import cli
from qftopt.cli.options import EXIT

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def quickstart_file() -> str:
    match = re.search(r"<!-- quickstart:begin -->\n```toml\n(.*?)```\n<!-- quickstart:end -->", README, re.DOTALL)
    assert match, "README has no quickstart block between its markers"
    return match.group(1)


def quickstart_commands() -> list[list[str]]:
    """The ``$ qftopt solve|check ...`` lines of the README's console block, comments stripped."""
    lines = re.findall(r"^\$ (qftopt (?:solve|check) [^#\n]*)", README, re.MULTILINE)
    return [shlex.split(line)[1:] for line in lines]


def test_the_quickstart_file_is_the_bundled_dc_motor():
    assert quickstart_file() == (ROOT / "problems" / "dc_motor.toml").read_text(encoding="utf-8")


def test_the_quickstart_runs_as_printed_and_its_design_holds(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    Path("motor.toml").write_text(quickstart_file(), encoding="utf-8")
    commands = quickstart_commands()
    assert [c[0] for c in commands] == ["solve", "check"]
    for argv in commands:
        assert cli.main(argv) == 0, f"qftopt {' '.join(argv)} did not end proved"
        assert "PROVED" in capsys.readouterr().out

    d = json.loads(Path("design.json").read_text(encoding="utf-8"))
    assert d["status"] == "proved"
    g_num, g_den = (np.asarray(d["controller"][k], float) for k in ("num", "den"))
    f_num, f_den = (np.asarray(d["prefilter"][k], float) for k in ("num", "den"))

    # the README's family and specs, typed from the file: 41 x 41 plants, 3000 frequencies
    k, tau = np.meshgrid(np.linspace(1.0, 4.0, 41), np.geomspace(0.05, 0.2, 41), indexing="ij")
    k, tau = k.ravel()[:, None], tau.ravel()[:, None]
    w = np.geomspace(1e-2, 1e3, 3000)[None, :]
    s = 1j * w
    L = np.polyval(g_num, s) / np.polyval(g_den, s) * k / (s * (tau * s + 1))
    T0 = L / (1 + L)
    assert np.abs(T0).max() <= 1.3 * (1 + 1e-6)
    band = w[0] <= 10
    T = (np.polyval(f_num, s) / np.polyval(f_den, s) * T0)[:, band]
    sb = s[:, band]
    upper = 1.1 / ((sb / 3) ** 2 + 1.4 * sb / 3 + 1)
    lower = 0.9 / ((sb + 1) * (sb / 4 + 1))
    assert (np.abs(T) <= np.abs(upper) * (1 + 1e-6)).all()
    assert (np.abs(T) >= np.abs(lower) * (1 - 1e-6)).all()

    # closed-loop poles of every grid plant: den_G s (tau s + 1) + num_G k
    for ki, ti in zip(k[:, 0], tau[:, 0]):
        char = np.polyadd(np.polymul(g_den, [ti, 1.0, 0.0]), ki * g_num)
        assert np.roots(char).real.max() < 0


def test_the_readme_exit_codes_are_the_cli_s():
    assert EXIT["violated"] == EXIT["not converged"]
    for status in ("proved", "verified", "violated"):
        assert f"{EXIT[status]} {status}" in README


def test_the_readme_api_example_runs_as_printed(tmp_path, monkeypatch):
    """The README's Python block, executed as printed in a folder holding the quickstart's motor.toml."""
    block = re.search(r"## Python API\n\n```python\n(.*?)```", README, re.DOTALL)
    assert block, "README has no Python API block"
    monkeypatch.chdir(tmp_path)
    Path("motor.toml").write_text(quickstart_file(), encoding="utf-8")
    scope: dict = {}
    exec(compile(block.group(1), "README.md", "exec"), scope)  # noqa: S102 - the README's own example
    assert scope["sol"].status == "proved" and scope["report"].status == "proved"
    saved = json.loads(Path("design.json").read_text(encoding="utf-8"))
    assert saved["status"] == "proved"
    w = np.geomspace(0.1, 100.0, 9)
    typed = np.polyval(saved["controller"]["num"], 1j * w) / np.polyval(saved["controller"]["den"], 1j * w)
    np.testing.assert_allclose(scope["G"](1j * w), typed, rtol=1e-9)
