"""``qftopt export DESIGN.json [--ts TS] [--prewarp W] [--format json|c] [-o FILE]``: a sampled controller.

Without ``--ts``, the design file's ``sampling`` (written by ``qftopt solve`` for a problem with
``[controller] sample_time``) gives the period and the prewarp: the loop the design was checked for."""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from ..errors import ProblemError
from ..lti import design as dz
from ..studies.export import export_c, export_dict


def add_parser(sub):
    p = sub.add_parser("export", help="sampled controller and prefilter coefficients (Tustin) as JSON or C")
    p.add_argument("design", help="DESIGN.json")
    p.add_argument("--ts", type=float, default=None,
                   help="sampling period, s (default: the design file's sampling.sample_time)")
    p.add_argument("--prewarp", type=float, default=None,
                   help="prewarping frequency, rad/s (default: the design file's sampling.prewarp with its "
                        "sample time, else none)")
    p.add_argument("--method", default="tustin", help="discretisation method (tustin)")
    p.add_argument("--format", default="json", choices=("json", "c"))
    p.add_argument("-o", "--output", default=None, help="output file (default: standard output)")
    return p


def run(args) -> int:
    design = dz.load(args.design)
    ts, prewarp = args.ts, args.prewarp
    if ts is None:
        recorded = dz.load_sampling(args.design)
        if recorded is None:
            raise ProblemError("--ts", f"required: {args.design} records no sampling (its loop is continuous)")
        ts, prewarp = recorded[0], prewarp if prewarp is not None else recorded[1]
    if not (math.isfinite(ts) and ts > 0):
        raise ProblemError("--ts", f"must be a positive number of seconds, got {ts}")
    text = (json.dumps(export_dict(design, ts, args.method, prewarp), indent=2) + "\n"
            if args.format == "json" else export_c(design, ts, args.method, prewarp))
    if args.output:
        Path(args.output).write_text(text, encoding="utf-8")
        print(f"wrote {args.output}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0
