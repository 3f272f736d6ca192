"""``qftopt sweep PROBLEM --vary PATH=START:STOP:N [--vary ...] [--log] [--jobs N] -o RESULTS.csv``.

Every point of the grid is a variant of the problem (the field at PATH set, validated as a file), solved
verified and proved within --prove-time (:mod:`qftopt.studies.sweep`). Rows: the varied values, status (proved,
verified or not converged), objective, k_hf, |G(jw)| at the problem's high frequency, each spec's margin in dB
and the fraction the proof left, the binding specs, wall time and the design.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

from ..errors import ProblemError
from ..problem import loader as pb
from .options import add_prove_flags, prove_time


def add_parser(sub):
    p = sub.add_parser("sweep", help="solve, verify and prove the problem at every point of a grid of field values")
    p.add_argument("problem", help="problem file (TOML)")
    p.add_argument("--vary", action="append", required=True, metavar="PATH=START:STOP:N",
                   help="a field and its values, e.g. specs[1].bound=1.2:2.4:7 or controller.real_poles=2,3; "
                        "repeat for a grid")
    p.add_argument("--log", action="store_true", help="geometric spacing of START:STOP:N ranges")
    p.add_argument("--jobs", type=int, default=1, help="points solved at once (default 1)")
    p.add_argument("--executor", default="local", help="'local' (processes) or dask://HOST:PORT")
    p.add_argument("--starts", type=int, default=2, help="NLP starts per point; a warm start counts as one (default 2)")
    p.add_argument("--seed", type=int, default=0, help="seed of the global stage (default 0)")
    p.add_argument("-o", "--output", required=True, help="results CSV; points already in it are skipped")
    p.add_argument("--plot", default=None, help="figure of |G(jw)| at the high frequency against the first field")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_prove_flags(p, "each point's design")
    return p


def plot(rows: list[dict], paths: list[str], problem: pb.Problem, out: str | Path) -> Path:
    """|G(j w_hf)| of the points with a design against the first varied field, one line per value of the others
    (filled markers: proved; open: verified)."""
    from ..studies import plots, sweep

    hf = problem.high_frequency
    fig, axes = plots.new_figure(1, 1, size=(7.5, 5.0))
    ax = axes[0][0]
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r[p] for p in paths[1:]), []).append(r)
    for key, rs in groups.items():
        label = ", ".join(f"{p} = {v:g}" for p, v in zip(paths[1:], key)) or "proved or verified"
        ok = [r for r in rs if r["status"] in sweep.SOLVED]
        line, = ax.plot([r[paths[0]] for r in ok], [r["gain_hf_db"] for r in ok], "o-", lw=2, label=label)
        verified = [r for r in ok if r["status"] == "verified"]
        if verified:
            ax.plot([r[paths[0]] for r in verified], [r["gain_hf_db"] for r in verified], "o", ms=9, mfc="white",
                    color=line.get_color(), label=f"{label}: verified, not proved")
        bad = [r for r in rs if r["status"] not in sweep.SOLVED]
        if bad:
            ax.plot([r[paths[0]] for r in bad], [min([r["gain_hf_db"] for r in ok], default=0.0)] * len(bad), "x",
                    ms=10, mew=2, color=line.get_color(), label=f"{label}: no design ({bad[0]['status']})")
    spec = re.match(r"specs\[(\d+)\]\.", paths[0])
    ax.set_xlabel(paths[0] + (f" ({problem.specs[int(spec.group(1))].label})" if spec else ""))
    ax.set_ylabel(f"|G(j{hf:g})| of the design (dB)")
    ax.set_title(f"{problem.name}: sweep of {', '.join(paths)}")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=9)
    return plots.save(fig, out)


def run(args) -> int:
    from ..studies import sweep

    budget = prove_time(args)
    problem = pb.load(args.problem)
    varies = [sweep.parse_vary(v, args.log) for v in args.vary]
    if len({v.path for v in varies}) < len(varies):
        raise ProblemError("--vary", "the same field is varied twice")
    rows = sweep.run(problem, varies, args.output, starts=args.starts, seed=args.seed, jobs=args.jobs,
                     executor=args.executor, progress=not args.quiet, prove_time=budget)
    paths = [v.path for v in varies]
    for r in rows:
        vals = "  ".join(f"{p}={r[p]:g}" for p in paths)
        if r["status"] in sweep.SOLVED:
            left = [f"{s.label} {100 * r[f'left:{s.label}']:.3g} % left" for s in problem.specs
                    if r[f"left:{s.label}"] not in ("", 0.0)]
            print(f"{vals}  {r['status']}{' (' + ', '.join(left) + ')' if left else ''}  "
                  f"|G(j{problem.high_frequency:g})| = {r['gain_hf_db']:.2f} dB  "
                  f"k_hf = {r['k_hf_db']:.2f} dB (r = {int(r['relative_degree'])})  {r['wall_s']:.1f} s")
        else:
            print(f"{vals}  {r['status']}  binding: {r['binding']}  {r['wall_s']:.1f} s" if r["wall_s"] != ""
                  else f"{vals}  {r['status']}  {r['binding']}")
    counts = {s: sum(r["status"] == s for r in rows) for s in sweep.SOLVED}
    print(f"{counts['proved']} of {len(rows)} points proved, {counts['verified']} verified -> {args.output}")
    if args.plot:
        print(f"figure: {plot(rows, paths, problem, args.plot)}", file=sys.stderr)
    return 1 if any(r["status"] == "error" for r in rows) else 0
