"""The lower bound on the objective per bundled problem: its value, status, gap to a certified design, boxes
and time, at one budget.

    python benchmarks/lower_bound.py [--seconds 20 | --boxes N | --default] [--no-stall] [--problems dc_motor,...]
                                     [--designs FILE]

The incumbent of each problem is the objective of the design that ``solve`` returns at default flags (without
a proof or a bound; cached in ``--designs``, a JSON file, so that runs before and after a change compare the
same designs), with the structure that design has (a corner removed at the box edge is another structure).
The bound is :func:`qftopt.synth.lowerbound.lower_bound` with that incumbent and ``--seconds``; ``--default``
runs it at its default budget instead (the stopping rule of the module). Times are loaded wall times: the
`uptime` load is printed beside each row; the box counts do not depend on the load.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

from qftopt.problem import loader as pb
from qftopt.qft import family as fam
from qftopt.synth import lowerbound as lbm
from qftopt.synth import solve

ROOT = Path(__file__).resolve().parents[1]
DB = lbm.rx.DB
BOUNDED = ("dc_motor,unstable_family,delay_pi,qft_toolbox_ex1,qft_toolbox_ex2,qft_toolbox_step,acc_benchmark,"
           "thompson_nwokah_aircraft,two_mass_servo,pump_actuator")
COUNTS = ("integrators", "real_zeros", "real_poles", "complex_zeros", "complex_poles")  # what a degenerate design changes


def _load() -> str:
    try:
        return f"{os.getloadavg()[0]:.1f}"
    except OSError:
        return "n/a"


def incumbent(name: str, cache: dict) -> dict | None:
    """The objective (natural log) and controller structure of solve's design of ``name``, cached."""
    if name not in cache:
        problem = dataclasses.replace(pb.load(ROOT / "problems" / f"{name}.toml"), reference=None)
        # a bound budget of a microsecond: solve reports the structure its design has, at no cost
        sol = solve(problem, jobs=2, prove_time=None, bound_time=1e-6)
        if not sol.ok or sol.lower_bound is None or sol.lower_bound.structure is None:
            cache[name] = None
        else:
            cache[name] = {"objective": float(sol.best.objective),
                           "structure": {k: getattr(sol.lower_bound.structure, k) for k in COUNTS}}
    return cache[name]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--default", action="store_true", help="the bound's default budget instead of --seconds")
    ap.add_argument("--no-stall", action="store_true", help="no stall test: the whole budget (as before it existed)")
    ap.add_argument("--boxes", type=int, default=None, help="a box budget instead of --seconds (the same at any load)")
    ap.add_argument("--problems", default=BOUNDED)
    ap.add_argument("--designs", default=str(ROOT / "benchmarks" / ".lower_bound_designs.json"))
    args = ap.parse_args()
    path = Path(args.designs)
    cache = json.loads(path.read_text()) if path.exists() else {}
    budget = f"{args.boxes} boxes" if args.boxes else ("default" if args.default else f"{args.seconds:g} s") + (", no stall test" if args.no_stall else "")
    print(f"lower bound per bundled problem, budget {budget}; {os.cpu_count()} cores")
    print("| problem | objective dB | bound dB | status | stopped | gap dB | relaxation dB | boxes | open | rows | s | "
          "cpu s | load |")
    print("|---|---:|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---|")
    for name in args.problems.split(","):
        inc = incumbent(name, cache)
        path.write_text(json.dumps(cache, indent=1))
        if inc is None:
            print(f"| {name} | no design | | | | | | | | | | | {_load()} |", flush=True)
            continue
        base = pb.load(ROOT / "problems" / f"{name}.toml")
        problem = dataclasses.replace(base, controller=dataclasses.replace(base.controller, **inc["structure"]),
                                      reference=None)
        family = fam.build(problem, problem.grid.check_parameter_points)
        kw = ({} if args.default else {"seconds": args.seconds}) | ({"stall": False} if args.no_stall else {})
        if args.boxes:
            kw.update(seconds=1e9, max_boxes=args.boxes)
        t0, c0 = time.perf_counter(), time.process_time()
        lb = lbm.lower_bound(problem, incumbent=inc["objective"], family=family, **kw)
        wall = time.perf_counter() - t0
        print(f"| {name} | {DB * inc['objective']:.3f} | {lb.value_db:.3f} | {lb.status} | {lb.stopped} | "
              f"{lb.gap_db(inc['objective']):.3f} | {DB * lb.relaxation:.3f} | {lb.boxes} | {lb.open} | {lb.rows} | {wall:.1f} | "
              f"{time.process_time() - c0:.1f} | {_load()} |",
              flush=True)


if __name__ == "__main__":
    main()
