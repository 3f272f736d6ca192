"""Start-up: building the CLI parser and running ``qftopt check`` load no optimiser and no plotting library.

Each case runs in a fresh interpreter, because this test session has imported everything already,
and looks at ``sys.modules`` afterwards. What is measured is what gets imported, not a time.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from conftest import ROOT

HEAVY = ("casadi", "cvxpy", "matplotlib")

PARSER = """
from qftopt import cli
parser = cli.build_parser()
assert parser.parse_args(["check", "p.toml"]).command == "check"
"""

CHECK = f"""
import contextlib, io
from qftopt import cli
with contextlib.redirect_stdout(io.StringIO()) as out:
    code = cli.main(["check", {str(ROOT / "problems" / "qft_toolbox_ex2.toml")!r}, "--design",
                     {str(ROOT / "docs" / "designs" / "qft_toolbox_ex2.json")!r}, "--prove-time", "2"])
assert code in (0, 4) and "closed loops" in out.getvalue() and "interval proof" in out.getvalue(), (code, out.getvalue())
"""

REPORT = f"""
import json, sys
print(json.dumps(sorted({{name.split(".")[0] for name in sys.modules}} & set({HEAVY!r}))))
"""


def _heavy_modules_after(code: str) -> list[str]:
    done = subprocess.run([sys.executable, "-c", code + REPORT], check=False, capture_output=True,
                          text=True, cwd=ROOT, timeout=120)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("code", [PARSER, CHECK], ids=["build_parser", "check"])
def test_no_optimiser_or_plotting_library_is_imported(code):
    assert _heavy_modules_after(code) == []
