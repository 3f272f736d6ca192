"""``qftopt solve PROBLEM [-o DESIGN.json] [--json] [--starts N] [--seed S] [--prove-time S | --no-prove]
[--bound-time S | --no-bound] [--polish-time S | --no-polish] [--no-reduced]``.

Synthesise, verify (dense grid and box search) and prove (interval branch and bound, within the budget; its
counterexamples join the exchange loop), then bound the objective from below over the design's structure
(within --bound-time) and print the gap. Exit codes: 0 proved, 4 verified (the design is written; the proof did
not close or was skipped), 1 not converged (no design), 2 bad input.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

from ..errors import ProblemError
from ..problem import loader as pb
from ..studies.designfile import solution_dict
from ..studies.reports import dumps, format_report
from ..verify.verdict import BOUND_TIME, POLISH_TIME
from .options import EXIT, add_prove_flags, prove_time


def add_parser(sub):
    p = sub.add_parser("solve", help="synthesise a proved controller and prefilter (CasADi + IPOPT, interval proof)")
    p.add_argument("problem", help="problem file (TOML)")
    p.add_argument("-o", "--output", default="design.json", help="where to write the design (default design.json)")
    p.add_argument("--json", action="store_true", help="print the design file's content as JSON")
    p.add_argument("--starts", type=int, default=4,
                   help="NLP starts: the reference (when its structure matches), then the global stage's best (default 4)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random starts (default 0)")
    p.add_argument("--jobs", type=int, default=2, help="worker processes for the starts and the interval proof (default 2)")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.add_argument("--objective", choices=pb.OBJECTIVES, help="override [objective] minimize")
    p.add_argument("--frequency", type=float, help="with --objective gain_at: the frequency, rad/s")
    add_prove_flags(p, "the design (shared by every proof of the solve); exit 0 proved, 4 verified, 1 not converged")
    p.add_argument("--bound-time", type=float, default=BOUND_TIME, metavar="S",
                   help="seconds for the lower bound on the objective over the design's structure, and the gap "
                        f"(default {BOUND_TIME:g}; unfinished: the best node bound)")
    p.add_argument("--no-bound", action="store_true", help="skip the lower bound")
    p.add_argument("--polish-time", type=float, default=POLISH_TIME, metavar="S",
                   help="seconds for the feasible polish of each design that passes the sampled check: trust-region "
                        f"steps kept only if the dense screen passes (default {POLISH_TIME:g})")
    p.add_argument("--no-polish", action="store_true", help="skip the polish")
    p.add_argument("--no-reduced", action="store_true",
                   help="skip the solves of the structures with one real zero and pole fewer on a block, whose "
                        "design is one more start (a richer structure then may end worse than a smaller one)")
    return p


def _override_objective(problem: pb.Problem, args) -> pb.Problem:
    """The problem with [objective] minimize (and frequency) replaced by the command line's."""
    if args.objective is None:
        return problem
    freq = args.frequency if args.frequency is not None else problem.objective.frequency
    if args.objective == "gain_at" and (freq is None or not freq > 0):
        raise ProblemError("--frequency", "a positive frequency is needed for --objective gain_at")
    if args.objective == "nearest_reference" and problem.reference is None:
        raise ProblemError("--objective", "nearest_reference needs a [reference] table")
    objective = dataclasses.replace(problem.objective, minimize=args.objective, frequency=freq)
    return dataclasses.replace(problem, objective=objective)


def _progress(quiet: bool):
    if quiet:
        return None
    return lambda msg: print(f"[qftopt] {msg}", file=sys.stderr, flush=True)


def run(args) -> int:
    if args.starts < 1:
        raise ProblemError("--starts", "must be at least 1")
    if args.jobs < 1:
        raise ProblemError("--jobs", "must be at least 1")
    budget = prove_time(args)
    if not (math.isfinite(args.bound_time) and args.bound_time > 0):
        raise ProblemError("--bound-time", f"must be a positive number of seconds, got {args.bound_time:g} "
                                           "(--no-bound skips the bound)")
    if not (math.isfinite(args.polish_time) and args.polish_time > 0):
        raise ProblemError("--polish-time", f"must be a positive number of seconds, got {args.polish_time:g} "
                                            "(--no-polish skips the polish)")
    from ..synth import solve

    problem = _override_objective(pb.load(args.problem), args)
    sol = solve(problem, starts=args.starts, seed=args.seed, jobs=args.jobs, progress=_progress(args.quiet),
                prove_time=budget, bound_time=None if args.no_bound else args.bound_time, reduced=not args.no_reduced,
                polish_time=None if args.no_polish else args.polish_time)
    data = solution_dict(problem, sol, args.starts, args.seed)
    if sol.ok:
        Path(args.output).write_text(dumps(data) + "\n", encoding="utf-8")
    if args.json:
        print(dumps(data))
        return EXIT[sol.status]
    if sol.ok:
        d = sol.design
        print(f"{sol.status} design for {problem.name} -> {args.output}")
        print(f"  G(s) = {d.controller.describe()}")
        print(f"  F(s) = {d.prefilter.describe()}")
        print(f"  objective {problem.objective.minimize} = {data['objective']['value']:.6g}; "
              f"k_hf = {data['k_hf_db']:.2f} dB (relative degree {data['relative_degree']}); "
              f"|G(j{problem.high_frequency:g})| = {data['gain_at_high_frequency_db']:.2f} dB")
        if sol.gap_line():
            print(f"  {sol.gap_line()}")
        m = sol.margin
        print("  NLP margin: none (the initial design, not re-solved)" if m is None else
              f"  NLP margin {m.db:.2g} dB (tracking: at most {100 * m.share:.2g} % of its window)")
        if sol.resolved:
            print(f"  resolved: {', '.join(sol.resolved['removed'])} at the search-box edge removed and re-solved "
                  f"(objective before {sol.resolved['objective_before']:.6g}, relative degree before "
                  f"{sol.resolved['relative_degree_before']})")
        if sol.degenerate:
            print(f"  degenerate: at the search-box edge: {', '.join(sol.degenerate)}")
        if sol.refuted:
            print(f"  the interval proof refuted {sol.refuted} earlier designs; their counterexamples joined the "
                  "exchange loop")
        if sol.changes and problem.objective.minimize == "nearest_reference":
            print("  changes to the reference:")
            for c in sol.changes:
                print(f"    {c['variable']:<28} {c['reference']:>10.4g} -> {c['design']:<10.4g} "
                      f"({c['log_change']:+.3f})")
        t = sol.timings
        print(f"  time: setup {t['setup']:.2f} s, search {t['search']:.2f} s, certify {t['certify']:.2f} s, "
              f"prove {t['prove']:.2f} s" + (f", lower bound {t['bound']:.2f} s" if "bound" in t else "")
              + f", total {t['total']:.2f} s")
        print(format_report(sol.report))
        return EXIT[sol.status]
    print(f"{sol.describe()}: no design for {problem.name}")
    for note in sol.report.notes if sol.report is not None else []:
        print(f"  certificate: {note}")
    for b in sol.binding:
        if "reason" in b:
            print(f"  binding: {b['spec']}: {b['reason']}")
            continue
        params = ", ".join(f"{k}={v:.3g}" for k, v in b["parameters"].items())
        print(f"  binding: {b['spec']} at {b['plant']} ({params}), {b['frequency']:.4g} rad/s, excess {b['excess']:.3g}")
    return EXIT[sol.status]
