"""``qftopt compare PROBLEM DESIGN.json [--against reference|OTHER.json] [--json]``: side by side.

Margins, gains, crossover and noise peak of both designs, and where the problem has disturbance paths the worst
|P_d/(1+L)| below crossover (what a quieter design pays in disturbance rejection); with a step spec, each design's
envelope check, and with ``--figures DIR`` the step responses in their envelope.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ..lti import design as dz
from ..problem import loader as pb
from ..studies.compare import compare, format_comparison
from ..studies.reports import dumps


def add_parser(sub):
    p = sub.add_parser("compare", help="compare a design with a reference or another design, spec by spec")
    p.add_argument("problem", help="problem file (TOML)")
    p.add_argument("design", help="DESIGN.json (or 'reference')")
    p.add_argument("--against", default="reference", help="'reference' (default), the name of one of the problem's [[references]], or OTHER.json")
    p.add_argument("--json", action="store_true", help="print the comparison as JSON")
    p.add_argument("--figures", metavar="DIR", help="write step_envelopes.png there when the problem has a step spec")
    return p


def run(args) -> int:
    problem = pb.load(args.problem)
    designs = [dz.resolve(problem, args.design), dz.resolve(problem, args.against)]
    cmp = compare(problem, designs)
    print(dumps(cmp) if args.json else format_comparison(cmp))
    if args.figures:
        from ..studies import plots
        from ..studies.figures import step_envelopes

        fig = step_envelopes(problem, designs)
        if fig is None:
            print("no step-envelope figure: the problem has no step spec (or a sampled controller)", file=sys.stderr)
        else:
            print(plots.save(fig, Path(args.figures) / "step_envelopes.png"), file=sys.stderr if args.json else sys.stdout)
    return 0
