"""The cost of the interval proof (``qftopt check --rigorous``) on the bundled problems, before and after.

    python benchmarks/rigorous.py [--time-limit 120] [--before-limit 60] [--jobs 2] [--no-before]
                                  [PROBLEM.toml DESIGN.json ...]

Without arguments: every bundled problem with a solved design in ``docs/designs/`` (a file whose "problem" field
names it), and every bundled problem's reference designs. For each pair and each spec (and closed-loop
stability) it prints one markdown row:

* before: the same branch and bound with the former enclosure only (:class:`qftopt.verify.enclosures.Methods`
  with every technique off: the direct form, one evaluation of the loop as written, no monotonicity test, no
  Taylor form; one process);
* after: the defaults, on ``--jobs`` processes.

Status, boxes evaluated, processor seconds (summed over the branch and bounds and their worker processes) and the
fraction of box x band left; per problem, the wall time of the 'after' run and the machine's load at its start:
the timings of a loaded machine are not those of an idle one (processor seconds and box counts much less so).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from qftopt import parallel
from qftopt.errors import ProblemError
from qftopt.lti import design as dz
from qftopt.problem import loader as pb
from qftopt.verify import enclosures as en
from qftopt.verify import rigorous as rg

ROOT = Path(__file__).resolve().parents[1]
BEFORE = en.Methods(complement=False, reduce=False, discs=False, taylor=False, variants=(None,), tighten=False,
                    hints=False)


def bundled() -> list[tuple[Path, str]]:
    """(problem file, design) pairs: solved designs in docs/designs, then each problem's references."""
    pairs = []
    for path in sorted((ROOT / "docs" / "designs").glob("*.json")):
        name = json.loads(path.read_text()).get("problem")
        if name and (ROOT / "problems" / f"{name}.toml").exists():
            pairs.append((ROOT / "problems" / f"{name}.toml", str(path)))
    for path in sorted((ROOT / "problems").glob("*.toml")):
        problem = pb.load(path)
        names = (["reference"] if problem.reference is not None else []) + [r.name for r in problem.references]
        pairs += [(path, n) for n in dict.fromkeys(names)]
    return pairs


def _row(problem, label, o, before) -> str:
    def cell(x):
        return f"{x.status} | {x.boxes} | {x.cpu:.1f} | {100 * x.left:.3g} %" if x else "- | - | - | -"

    detail = ""
    if o.status == "violated":
        p = o.point
        detail = f"{p['plant']} at {p['frequency']:.4g} rad/s, excess {p['excess']:.3g}"
    elif o.status == "unresolved":
        detail = o.reason
    return f"| {problem.name} | {label} | {o.name} | {cell(before)} | {cell(o)} | {detail} |"


def _cpu(report) -> float:
    return sum(o.cpu for o in [*report.specs, report.stability])


def _boxes(report) -> int:
    return sum(o.boxes for o in [*report.specs, report.stability])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pairs", nargs="*", help="PROBLEM.toml DESIGN.json pairs (default: the bundled problems)")
    ap.add_argument("--time-limit", type=float, default=120.0, help="seconds per problem, after (default 120)")
    ap.add_argument("--before-limit", type=float, default=60.0, help="seconds per problem, before (default 60)")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes, after (default 2)")
    ap.add_argument("--no-before", action="store_true", help="skip the 'before' runs")
    args = ap.parse_args()
    pairs = [(Path(p), d) for p, d in zip(args.pairs[::2], args.pairs[1::2])] or bundled()
    print(f"after: defaults, {args.jobs} jobs, {args.time_limit:g} s per problem; before: the former enclosure, "
          f"1 job, {args.before_limit:g} s per problem\n")
    print("| problem | design | spec | before | boxes | cpu s | left | after | boxes | cpu s | left | detail |")
    print("|---|---|---|---|---:|---:|---:|---|---:|---:|---:|---|")
    for prob_path, which in pairs:
        problem = pb.load(prob_path)
        try:
            design = dz.resolve(problem, which)
        except ProblemError as exc:
            print(f"| {problem.name} | {which} | {exc} |")
            continue
        label = Path(which).stem if which.endswith(".json") else which
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        after = rg.prove(problem, design, args.time_limit, jobs=args.jobs, pmap=parallel.pmap)
        wall = time.perf_counter() - t0
        before = None if args.no_before else rg.prove(problem, design, args.before_limit, methods=BEFORE)
        rows = [*after.specs, after.stability]
        olds = [*before.specs, before.stability] if before else [None] * len(rows)
        for o, b in zip(rows, olds):
            print(_row(problem, label, o, b), flush=True)
        print(f"| {problem.name} | {label} | (all) | {'PROVED' if before and before.ok else ''} | "
              f"{_boxes(before) if before else ''} | {_cpu(before) if before else 0:.1f} | | "
              f"{'PROVED' if after.ok else 'not proved'} | {_boxes(after)} | "
              f"{_cpu(after):.1f} | | wall {wall:.1f} s, load {load:.1f} at the start |", flush=True)


if __name__ == "__main__":
    main()
