"""``qftopt check PROBLEM [--design reference|NAME|DESIGN.json] [--json] [--prove-time S | --no-prove]``.

The sampled check (dense grid and box search), then the interval proof within its budget. Exit codes: 0 proved,
4 verified (nothing violated, the proof not closed or skipped), 1 violated, 2 bad input.
"""

from __future__ import annotations

import sys

from ..lti import design as dz
from ..problem import loader as pb
from ..studies.reports import dumps, format_report
from .options import EXIT, add_prove_flags, prove_time


def add_parser(sub):
    p = sub.add_parser("check", help="verify a controller and prefilter against every spec and plant, and prove it")
    p.add_argument("problem", help="problem file (TOML)")
    p.add_argument("--design", default="reference", help="'reference' (the problem's [reference]), the name of one of its [[references]], or DESIGN.json")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    add_prove_flags(p, "the design over the whole box and band; exit 0 proved, 4 verified, 1 violated")
    p.add_argument("--jobs", type=int, default=2, help="worker processes of the interval proof (default 2)")
    return p


def run(args) -> int:
    budget = prove_time(args)
    problem = pb.load(args.problem)
    design = dz.resolve(problem, args.design)
    from ..api import certify

    say = None if args.json else (lambda msg: print(f"[qftopt] {msg}", file=sys.stderr, flush=True))
    report = certify(problem, design, prove_time=budget, progress=say, jobs=args.jobs)
    print(dumps(report.to_dict()) if args.json else format_report(report, f"{problem.name}: {design.name}"))
    return EXIT[report.status]
