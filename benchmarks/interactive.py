"""One slider move of the interactive notebook: the vertex check and the redraw, against the full certificate.

    .venv/bin/python benchmarks/interactive.py [PROBLEM ...] [--moves N]

For each problem (default: the pump and the two-mass servo): the one-time setup of
:class:`qftopt.studies.interactive.Shaper` (bounds, vertex responses, first draw), then ``--moves`` moves of the
controller's gain, each timed as the panel runs it (``design_at``, ``evaluate``, ``render``), split into the
vertex check and the redraw; the yardstick is the full certificate (``qftopt.certify``) of the same design in the
same run. The target is a move in under 0.5 s on the pump. The machine's load (``os.getloadavg``) is printed
beside the timings: on a shared machine they are upper bounds; the process's CPU time per move (one thread does
the work) and the ratio to the yardstick are the steadier numbers.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

import qftopt
from qftopt.studies.interactive import Shaper

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = [ROOT / "problems" / "pump_actuator.toml", ROOT / "problems" / "two_mass_servo.toml"]


def load() -> str:
    return "load {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("problems", nargs="*", default=[str(p) for p in DEFAULT])
    ap.add_argument("--moves", type=int, default=10)
    args = ap.parse_args()
    print(f"{'problem':<16} {'vertices':>8} {'freqs':>6} {'setup s':>8} {'first draw s':>12} {'check ms':>9} "
          f"{'redraw ms':>9} {'move ms':>8} {'max ms':>7} {'CPU ms':>7} {'certify s':>9} {'move/certify':>12}  load")
    for path in args.problems:
        problem = qftopt.load_problem(path)
        shaper = Shaper(problem)
        t0 = time.perf_counter()
        shaper.render(shaper.evaluate())
        first = time.perf_counter() - t0
        k0 = shaper.sliders()[0].value
        check, draw, move, cpu = [], [], [], []
        for g in np.geomspace(0.7, 1.4, args.moves):
            c0 = time.process_time()
            t0 = time.perf_counter()
            design = shaper.design_at({"G.log_gain": k0 * g})
            snap = shaper.evaluate(design)
            t1 = time.perf_counter()
            shaper.render(snap)
            t2 = time.perf_counter()
            check.append(t1 - t0)
            draw.append(t2 - t1)
            move.append(t2 - t0)
            cpu.append(time.process_time() - c0)
        t0 = time.perf_counter()
        qftopt.certify(problem, shaper.design)
        full = time.perf_counter() - t0
        med = float(np.median(move))
        print(f"{problem.name:<16} {shaper.family.size:>8} {len(problem.grid.check):>6} {shaper.setup_seconds:>8.2f} "
              f"{first:>12.2f} {1e3 * np.median(check):>9.0f} {1e3 * np.median(draw):>9.0f} {1e3 * med:>8.0f} "
              f"{1e3 * max(move):>7.0f} {1e3 * np.median(cpu):>7.0f} {full:>9.2f} {med / full:>12.3f}  {load()}")


if __name__ == "__main__":
    main()
