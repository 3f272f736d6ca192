"""What ``qftopt solve`` and ``qftopt check`` conclude on every bundled problem at default flags, as a Markdown table.

    python benchmarks/statuses.py [--problems pump_actuator,...] [--prove-time S]

Each command runs as a user runs it (a subprocess of the installed CLI): its exit code (0 proved, 4 verified,
1 violated / not converged, 2 bad input) and its last line, the status line, which says what the proof left.
``check`` checks the problem's [reference] (a problem without one is skipped). The load average (``uptime``)
beside each row: the wall times of a loaded machine are not comparable with an idle one's.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(args: list[str]) -> tuple[int, str, float]:
    """(exit code, the output's last line, wall seconds) of ``qftopt ARGS``."""
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "qftopt", *args], capture_output=True, text=True, check=False,
                          cwd=ROOT)
    lines = [ln for ln in done.stdout.splitlines() if ln.strip()] or done.stderr.strip().splitlines() or [""]
    last = next((ln for ln in reversed(lines) if ln.startswith(("PROVED", "VERIFIED", "VIOLATED"))), lines[0])
    return done.returncode, last, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--problems", default=",".join(sorted(p.stem for p in (ROOT / "problems").glob("*.toml"))))
    ap.add_argument("--prove-time", default=None, help="passed to both commands (default: their default)")
    args = ap.parse_args()
    budget = [] if args.prove_time is None else ["--prove-time", args.prove_time]
    print("| problem | command | exit | status line | wall s | load |")
    print("|---|---|---:|---|---:|---:|")
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.problems.split(","):
            path = str(ROOT / "problems" / f"{name}.toml")
            runs = [("solve", ["solve", path, "-o", str(Path(tmp) / f"{name}.json"), "--quiet", *budget])]
            if "[reference]" in Path(path).read_text(encoding="utf-8"):
                runs.append(("check", ["check", path, *budget]))
            for label, argv in runs:
                code, last, secs = _run(argv)
                print(f"| {name} | {label} | {code} | {last} | {secs:.0f} | {os.getloadavg()[0]:.1f} |", flush=True)


if __name__ == "__main__":
    main()
