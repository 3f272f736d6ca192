"""``qftopt pareto PROBLEM --minimize gain_at:100 --versus disturbance:0.5 --points N -o FRONT.csv [--plot PNG]``.

The epsilon-constraint method (:mod:`qftopt.studies.pareto`): the bound of the second objective's spec is swept
geometrically from LO to HI (``--range``; by default HI is the value of the design solved without the
constraint and LO 0.7 times the smallest of HI and the reference designs' values), each point is solved,
verified and proved within --prove-time, and the front is drawn with the unconstrained design, the problem's reference and any
``--design`` on the same axes.
"""

from __future__ import annotations

import sys

from ..errors import ProblemError
from ..lti import design as dz
from ..problem import loader as pb
from .options import add_prove_flags, prove_time


def add_parser(sub):
    p = sub.add_parser("pareto", help="two-objective front by the epsilon-constraint method (proved or verified points)")
    p.add_argument("problem", help="problem file (TOML)")
    p.add_argument("--minimize", default="gain_at:100", help="gain_at:W (default gain_at:100), hf_gain or noise_effort")
    p.add_argument("--versus", required=True,
                   help="specs[i] (a spec with a constant bound) or KIND[:WMAX], e.g. disturbance:0.5")
    p.add_argument("--points", type=int, default=5, help="bounds on the second objective (default 5)")
    p.add_argument("--range", default=None, metavar="LO:HI", help="the bounds' range (default: HI = the value of the design solved without the bound, "
                        "LO = 0.7 x the smallest of HI and the reference designs' values)")
    p.add_argument("--design", action="append", default=[], help="another DESIGN.json to draw on the axes")
    p.add_argument("--starts", type=int, default=2, help="NLP starts per point (default 2)")
    p.add_argument("--seed", type=int, default=0, help="seed of the global stage (default 0)")
    p.add_argument("--jobs", type=int, default=1, help="points solved at once (default 1)")
    p.add_argument("--executor", default="local", help="'local' or dask://HOST:PORT")
    p.add_argument("-o", "--output", required=True, help="results CSV (resumable, as for sweep)")
    p.add_argument("--plot", default=None, help="the front's figure (PNG, SVG or PDF)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    add_prove_flags(p, "each point's design (the anchors get the sampled check)")
    return p


def _range(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(t) for t in text.split(":"))
    except ValueError:
        raise ProblemError("--range", f"expected LO:HI, got {text!r}") from None
    return lo, hi


def run(args) -> int:
    from ..studies import pareto as pt
    from ..studies import sweep
    from ..synth import solve
    from ..verify.sampled import certify

    if args.points < 2:
        raise ProblemError("--points", "at least 2")
    budget = prove_time(args)
    problem = pb.load(args.problem)
    base, freq = pt.objective_problem(problem, args.minimize)
    aug, k, added = pt.versus_problem(base, args.versus)
    label = aug.specs[k].label
    rng = _range(args.range) if args.range else None
    extra = [dz.load(d) for d in args.design]
    say = (lambda m: None) if args.quiet else (lambda m: print(f"[pareto] {m}", file=sys.stderr, flush=True))
    anchors: list[pt.Anchor] = []
    say(f"solving {base.name} without the bound on {label}" if added else f"solving {base.name} as given")
    free = solve(base, starts=args.starts, seed=args.seed, jobs=args.jobs, prove_time=budget)
    if free.ok:
        v, _ = pt.spec_value(aug, k, free.design)
        anchors.append(pt.Anchor("qftopt, " + ("without the bound" if added else "the file's bound"),
                                 pt.objective_db(free.design, freq, args.minimize), v, free.status))
    designs = ([dz.reference(base)] if base.reference is not None else []) + extra
    for d in designs:
        v, _ = pt.spec_value(aug, k, d)
        rep = certify(base, d)
        broken = [r.name for r in rep.specs if not r.ok] + ([] if rep.stable else ["closed-loop stability"])
        anchors.append(pt.Anchor("the problem's [reference]" if d.name == "reference" else d.name,
                                 pt.objective_db(d, freq, args.minimize), v, rep.status,
                                 f" (violates {', '.join(broken)})" if broken else "", reference=True))
    if rng is None:
        if not free.ok:
            raise ProblemError("--range", f"the problem without the bound is {free.describe()}; give --range LO:HI")
        hi = anchors[0].value if added else float(base.specs[k].bound_value())
        rng = (0.7 * min([hi] + [a.value for a in anchors if a.reference]), hi)
    eps = pt.epsilons(rng[0], rng[1], args.points)
    # one more bound at each reference design's own value (rounded down): the front at equal rejection
    at_ref = {a.name: pt.round_down(a.value) for a in anchors if a.reference and rng[0] <= a.value <= rng[1]}
    eps = tuple(sorted(set(eps) | set(at_ref.values())))
    path = f"specs[{k}].bound"
    say(f"{args.points} bounds on {label} from {eps[0]:.4g} to {eps[-1]:.4g}")
    rows = sweep.run(aug, [sweep.Vary(path, eps)], args.output, starts=args.starts, seed=args.seed, jobs=args.jobs,
                     executor=args.executor, progress=not args.quiet, initial=free.design, prove_time=budget)
    ylab = f"|G(j{freq:g})| dB" if freq is not None else "k_hf dB"
    print(f"{'bound':>12} {'status':>14} {'worst':>12} {ylab:>14}")
    for p in sorted(pt.front(rows, path, label, freq), key=lambda p: p["bound"]):
        print(f"{p['bound']:12.5g} {p['status']:>14} {p['value']:12.5g} {p['objective_db']:14.2f}"
              + ("  (dominated)" if p["dominated"] else ""))
    for r in rows:
        if r["status"] not in sweep.SOLVED:
            print(f"{float(r[path]):12.5g} {r['status']:>14}  binding: {r['binding']}")
    for a in anchors:
        print(f"{a.name}: {label} worst {a.value:.5g}, {ylab} {a.objective_db:.2f}, {a.status}{a.note}")
    by_bound = {float(r[path]): r for r in rows}
    for a in (a for a in anchors if a.reference):
        r = by_bound.get(at_ref.get(a.name))
        if r is not None and r["status"] in sweep.SOLVED:
            y = float(r["gain_hf_db"] if freq is not None else r["k_hf_db"])
            print(f"at {a.name}'s {label} ({at_ref[a.name]:.6g}): {r['status']} {ylab} {y:.2f}, "
                  f"{abs(a.objective_db - y):.2f} dB {'below' if y < a.objective_db else 'above'} it")
        elif r is not None:
            print(f"at {a.name}'s {label} ({at_ref[a.name]:.6g}): {r['status']} ({r['binding']})")
    if args.plot:
        print(f"figure: {pt.plot(aug, label, freq, rows, path, anchors, args.plot)}", file=sys.stderr)
    return 1 if any(r["status"] == "error" for r in rows) else 0
