"""Cold starts: every bundled problem with its [reference] removed (and the pump with a richer prefilter),
solved at 1, 2, 4 (the default), 8 and 64 starts: the status (verified, or proved with --prove-time), objective,
wall time, and the fraction of single starts that pass the screen.

    python benchmarks/cold_start.py [--starts 1,2,4,8,64] [--problems pump_actuator,...]

Each solve runs in this process with the CLI's defaults otherwise (seed 0, 2 worker processes).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np

from qftopt.problem import loader as pb
from qftopt.synth import solve

ROOT = Path(__file__).resolve().parents[1]


def variants(names: list[str]) -> list[tuple[str, pb.Problem]]:
    out = []
    for name in names:
        p = dataclasses.replace(pb.load(ROOT / "problems" / f"{name}.toml"), reference=None)
        out.append((name, p))
        if name == "pump_actuator":
            # a richer prefilter (3 real poles, a complex zero pair). With max_hf_gain = 1 it is not a superset of
            # the bundled one: max_hf_gain bounds lim s^r F, r the relative degree, so with a third pole it bounds
            # p1 p2 p3 / wz^2 (rad/s) and the pole cannot move out of the way. Compared without max_hf_gain too.
            richer = dataclasses.replace(p.prefilter, real_poles=3)
            out.append(("pump_actuator, prefilter 3 poles", dataclasses.replace(p, prefilter=richer)))
            free = dataclasses.replace(p.prefilter, max_hf_gain=None)
            out.append(("pump_actuator, no max_hf_gain", dataclasses.replace(p, prefilter=free)))
            free3 = dataclasses.replace(free, real_poles=3)
            out.append(("pump_actuator, no max_hf_gain, prefilter 3 poles", dataclasses.replace(p, prefilter=free3)))
            richer_g = dataclasses.replace(p.controller, real_poles=3)
            out.append(("pump_actuator, controller 3 poles", dataclasses.replace(p, controller=richer_g)))
    return out


def objective_text(problem: pb.Problem, sol) -> str:
    if not sol.ok:
        return "-"
    g = sol.design.controller
    if problem.objective.minimize == "gain_at":
        w = problem.objective.frequency
        return f"\\|G(j{w:g})\\| = {20 * np.log10(abs(g.freqresp(w))):.2f} dB"
    if problem.objective.minimize == "hf_gain":
        return f"k_hf = {20 * np.log10(g.gain):.2f} dB (r = {g.relative_degree})"
    return f"{problem.objective.minimize} = {sol.best.objective:.4f}"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--starts", default="1,2,4,8,64")
    ap.add_argument("--problems", default="pump_actuator,qft_toolbox_ex2,mass_spring")
    ap.add_argument("--variant-starts", default="1,2,4,8", help="start counts for the pump's structure variants")
    ap.add_argument("--prove-time", type=float, default=None,
                    help="seconds for the interval proof of each solve (default: none, the synthesis alone is timed)")
    args = ap.parse_args()
    counts = [int(s) for s in args.starts.split(",")]
    print("| problem | starts | status | objective | wall s | single starts that pass the screen |")
    print("|---|---:|---|---|---:|---:|")
    variant_counts = [int(s) for s in args.variant_starts.split(",")]
    for name, problem in variants(args.problems.split(",")):
        for n in counts if "," not in name else variant_counts:
            t0 = time.perf_counter()
            sol = solve(problem, starts=n, seed=0, jobs=2, prove_time=args.prove_time)
            wall = time.perf_counter() - t0
            ok = sum(r.status == "screened" for r in sol.starts)
            print(f"| {name} | {n} | {sol.status} | {objective_text(problem, sol)} | {wall:.1f} | "
                  f"{ok}/{len(sol.starts)} |", flush=True)


if __name__ == "__main__":
    main()
