"""Cold starts: every bundled problem with its [reference] removed (and the pump with a richer prefilter),
solved at 1, 2, 4 (the default), 8 and 64 starts: the status (verified, or proved with --prove-time), objective,
wall time, and the fraction of single starts that pass the screen.

    python benchmarks/cold_start.py [--starts 1,2,4,8,64] [--problems pump_actuator,...]
    python benchmarks/cold_start.py --optimality [--bound-seconds 60] [--problems ...]
    python benchmarks/cold_start.py --polish [--problems ...] [--files a.toml,b.toml]

Each solve runs in this process with the CLI's defaults otherwise (seed 0, 2 worker processes).

``--optimality`` (issue 17) prints instead, per problem with a bounded objective: the default solve's status and
objective, the NLP margin of its design and the margin continuation's levels (:mod:`qftopt.synth.margins`: the
objective of each level kept, or why not) with their seconds, the seconds of the reduced structures' solves
(:mod:`qftopt.synth.reduced`), the lower bound that solve computes (``bound_time``,
:func:`qftopt.synth.lowerbound.lower_bound` with that objective as the incumbent, "unfinished" when the budget ends
first) and the gap; then the richer structures, one more real zero and real pole on the controller and,
separately, on the prefilter (the relative degree unchanged, so
the objective stays comparable), solved at default flags cold and warm from the bundled design (embedded
with the extra zero cancelling the extra pole, :func:`qftopt.synth.start.embed`), each against the bundled
objective: "never worse" holds within 0.05 dB. Wall times are loaded times: the `uptime` load is printed.

``--polish`` prints, per problem (bundled, with their [reference] removed, and any problem files given), the
default solve's status and objective, the feasible polish (:mod:`qftopt.synth.polish`): the objective it started
from (the margin continuation's best level), where it ended, whether its design was kept (it passed the sampled
certificate), its steps accepted of those tried, its seconds and why it stopped; and the continuation's levels.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from pathlib import Path

import numpy as np

from qftopt.problem import loader as pb
from qftopt.synth import polish, solve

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


DB = 20 / np.log(10)
WORSE_DB = 0.05  # a richer structure ends at most this much above the bundled one
BUNDLED = "pump_actuator,qft_toolbox_ex1,qft_toolbox_ex2,acc_benchmark,thompson_nwokah_aircraft,delay_pi,unstable_family"


def richer(problem: pb.Problem, which: str) -> pb.Problem:
    """The problem with one more real zero and one more real pole on the controller or the prefilter."""
    st = getattr(problem, which)
    return dataclasses.replace(problem, **{which: dataclasses.replace(st, real_zeros=st.real_zeros + 1,
                                                                      real_poles=st.real_poles + 1)})


def _load() -> str:
    try:
        return ", ".join(f"{v:.1f}" for v in os.getloadavg())
    except OSError:
        return "n/a"


def _objective_db(sol) -> str:
    return f"{DB * sol.best.objective:.3f}" if sol.ok else sol.status


def _levels(sol) -> str:
    """The margin continuation's levels: margin dB: objective dB (or the level's status when not kept)."""
    return "; ".join(("polish" if "polish" in m else "given" if m["db"] is None else f"{m['db']:.2g}") + ": "
                     + (f"{DB * m['objective']:.3f}" if m["status"] == "kept" else m["status"])
                     + (f" ({m['seconds']:.1f} s)" if m["seconds"] else "") for m in sol.margins)


def optimality(names: list[str], bound_seconds: float, prove_time: float | None = None) -> None:
    """The two tables of ``--optimality``; ``prove_time``: of every solve (None: solve's default)."""
    proof = {} if prove_time is None else {"prove_time": prove_time}
    print("| problem | status | objective dB | margin dB used | levels (margin dB: objective dB) | margins s | "
          "reduced s | lower bound dB | bound status | gap dB | wall s (solve, bound) | load |")
    print("|---|---|---:|---:|---|---:|---:|---:|---|---:|---:|---|")
    solved = {}
    for name in names:
        problem = dataclasses.replace(pb.load(ROOT / "problems" / f"{name}.toml"), reference=None)
        t0 = time.perf_counter()
        # solve's own bound: of the structure the design has (a design with corners removed at the box edge has its own)
        sol = solve(problem, jobs=2, bound_time=bound_seconds, reduced=True, polish_time=polish.SECONDS, **proof)
        t1 = time.perf_counter()
        solved[name] = (problem, sol)
        if not sol.ok:
            print(f"| {name} | {sol.status} | | | | {t1 - t0:.1f} | {_load()} |", flush=True)
            continue
        lb = sol.lower_bound
        gap = "" if lb.status == "unsupported" else f"{lb.gap_db(sol.best.objective):.3f}"
        value = "" if lb.status == "unsupported" else f"{lb.value_db:.3f}"
        bound_s = sol.timings.get("bound", 0.0)
        t, used = sol.timings, "given" if sol.margin is None else f"{sol.margin.db:.2g}"
        print(f"| {name} | {sol.status} | {_objective_db(sol)} | {used} | {_levels(sol)} | "
              f"{t.get('margins', 0.0):.1f} | {t.get('reduced', 0.0):.1f} | {value} | {lb.status} | {gap} | "
              f"{t1 - t0 - bound_s:.1f}, {bound_s:.1f} | {_load()} |", flush=True)
    print()
    print("| problem | structure | bundled dB | cold dB | warm from bundled dB | never worse (warm, cold) | load |")
    print("|---|---|---:|---:|---:|---|---|")
    for name in names:
        problem, sol = solved[name]
        if not sol.ok:
            continue
        for which in ("controller", "prefilter"):
            rich = richer(problem, which)
            cold = solve(rich, jobs=2, reduced=True, polish_time=polish.SECONDS, **proof)
            warm = solve(rich, jobs=2, initial=sol.design, polish_time=polish.SECONDS, **proof)
            ok = [r.ok and DB * (r.best.objective - sol.best.objective) <= WORSE_DB for r in (warm, cold)]
            print(f"| {name} | {which} +1 zero +1 pole | {_objective_db(sol)} | {_objective_db(cold)} | "
                  f"{_objective_db(warm)} | {', '.join('yes' if o else 'no' for o in ok)} | {_load()} |", flush=True)


def polish_table(items: list[tuple[str, pb.Problem]], prove_time: float | None, seconds: float) -> None:
    """The table of ``--polish``: each problem solved at the CLI's defaults (``prove_time``: None for solve's),
    with ``seconds`` for the polish."""
    proof = {} if prove_time is None else {"prove_time": prove_time}
    print("| problem | status | objective dB | polish from dB | polish to dB | polish | steps accepted/tried | "
          "polish s | stopped | levels (margin dB: objective dB) | solve s | load |")
    print("|---|---|---:|---:|---:|---|---:|---:|---|---|---:|---|")
    for name, problem in items:
        t0 = time.perf_counter()
        sol = solve(problem, jobs=2, reduced=True, polish_time=seconds, **proof)
        wall = time.perf_counter() - t0
        runs = [m for m in sol.margins if "polish" in m]
        if not runs:
            print(f"| {name} | {sol.describe()} | {_objective_db(sol)} | | | none | | | | {_levels(sol)} | "
                  f"{wall:.1f} | {_load()} |", flush=True)
            continue
        for m in runs:  # one per candidate that stood
            q = m["polish"]
            print(f"| {name} | {sol.status} | {_objective_db(sol)} | {DB * q['before']:.4f} | {DB * q['after']:.4f} | "
                  f"{m['status']} | {q['accepted']}/{q['steps']} | {m['seconds']:.1f} | {q['reason']} | "
                  f"{_levels(sol)} | {wall:.1f} | {_load()} |", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--starts", default="1,2,4,8,64")
    ap.add_argument("--problems", default=None, help="comma-separated bundled problem names")
    ap.add_argument("--variant-starts", default="1,2,4,8", help="start counts for the pump's structure variants")
    ap.add_argument("--optimality", action="store_true", help="objective, lower bound, gap and richer structures")
    ap.add_argument("--bound-seconds", type=float, default=60.0, help="time budget of each lower bound")
    ap.add_argument("--prove-time", type=float, default=None,
                    help="seconds for the interval proof of each solve (default: none, the synthesis alone is timed; "
                         "with --optimality: solve's default)")
    ap.add_argument("--polish", action="store_true", help="the feasible polish's gain per problem")
    ap.add_argument("--files", default="", help="with --polish: comma-separated problem files besides the bundled")
    ap.add_argument("--polish-seconds", type=float, default=None,
                    help="the polish's budget in every solve (0: none, for a baseline; default: solve's)")
    args = ap.parse_args()
    if args.polish:
        names = (args.problems or BUNDLED).split(",") if args.problems != "" else []
        items = [(n, dataclasses.replace(pb.load(ROOT / "problems" / f"{n}.toml"), reference=None)) for n in names]
        items += [(Path(f).stem, pb.load(f)) for f in args.files.split(",") if f]
        polish_table(items, args.prove_time, polish.SECONDS if args.polish_seconds is None else args.polish_seconds)
        return
    if args.optimality:
        optimality((args.problems or BUNDLED).split(","), args.bound_seconds, args.prove_time)
        return
    args.problems = args.problems or "pump_actuator,qft_toolbox_ex2,mass_spring"
    counts = [int(s) for s in args.starts.split(",")]
    print("| problem | starts | status | objective | wall s | single starts that pass the screen |")
    print("|---|---:|---|---|---:|---:|")
    variant_counts = [int(s) for s in args.variant_starts.split(",")]
    for name, problem in variants(args.problems.split(",")):
        for n in counts if "," not in name else variant_counts:
            t0 = time.perf_counter()
            sol = solve(problem, starts=n, seed=0, jobs=2, prove_time=args.prove_time, reduced=True,
                        polish_time=polish.SECONDS)
            wall = time.perf_counter() - t0
            ok = sum(r.status == "screened" for r in sol.starts)
            print(f"| {name} | {n} | {sol.status} | {objective_text(problem, sol)} | {wall:.1f} | "
                  f"{ok}/{len(sol.starts)} |", flush=True)


if __name__ == "__main__":
    main()
