"""Random interior plants against a design: does a verified (or proved) design hold inside the parameter box?

    python benchmarks/interior.py [--plants 20000] [--seed 1] PROBLEM DESIGN [PROBLEM DESIGN ...]

PROBLEM is a problem file or a bundled problem's name; DESIGN is a DESIGN.json, ``reference`` or the name of
one of the problem's [[references]]. For every model, plants are drawn uniformly over the box of the
parameters it uses (log-uniformly where a parameter is gridded logarithmically), ``--plants`` in all. Every
spec is evaluated on the problem's check grid and every closed-loop pole is computed. The table gives, per
spec, the worst excess over these plants and where it is, beside the sampled certificate's box worst (both
<= 0 holds), and the slowest closed-loop pole.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from qftopt.lti import design as ds
from qftopt.problem import loader as pb
from qftopt.qft import family as fam
from qftopt.verify import sampled as verify

CHUNK = 256


def random_family(problem: pb.Problem, n: int, rng: np.random.Generator) -> fam.PlantFamily:
    models, values = [], {p.name: [] for p in problem.parameters}
    per_model = int(np.ceil(n / len(problem.plants)))
    for k, m in enumerate(problem.plants):
        models += [k] * per_model
        for p in problem.parameters:
            if p.name not in m.parameters or p.min == p.max:
                values[p.name].append(np.full(per_model, p.nominal))
            elif p.spacing == "log":
                values[p.name].append(np.exp(rng.uniform(np.log(p.min), np.log(p.max), per_model)))
            else:
                values[p.name].append(rng.uniform(p.min, p.max, per_model))
    return fam.PlantFamily(problem, np.array(models), {k: np.concatenate(v) for k, v in values.items()}, 0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("pairs", nargs="+", help="PROBLEM DESIGN, repeated (a file or a bundled name; a DESIGN.json, "
                                             "'reference' or a [[references]] name)")
    ap.add_argument("--plants", type=int, default=20000)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    if len(args.pairs) % 2:
        ap.error("give PROBLEM DESIGN pairs")
    print("| problem | spec | certificate box worst | worst of random interior plants | where | holds |")
    print("|---|---|---:|---:|---|---|")
    for prob_path, design_path in zip(args.pairs[::2], args.pairs[1::2]):
        problem = pb.load(prob_path)
        design = ds.resolve(problem, design_path)
        t0 = time.perf_counter()
        report = verify.certify(problem, design)
        family = random_family(problem, args.plants, np.random.default_rng(args.seed))
        w = np.asarray(problem.grid.check)
        worst = np.full(len(problem.specs), -np.inf)
        where = [""] * len(problem.specs)
        max_re = -np.inf
        for start in range(0, family.size, CHUNK):
            rows = np.arange(start, min(family.size, start + CHUNK))
            for k, spec in enumerate(problem.specs):
                v = verify.spec_values(spec, family, design, w, rows)
                v = np.where(np.isnan(v), np.inf, v)
                i, j = np.unravel_index(np.argmax(v), v.shape)
                if v[i, j] > worst[k]:
                    worst[k] = float(v[i, j])
                    params = ", ".join(f"{n}={x:.4g}" for n, x in family.parameters_of(int(rows[i])).items())
                    where[k] = f"{family.model_name(int(rows[i]))} ({params}), {w[j]:.4g} rad/s"
            max_re = max(max_re, float(np.nanmax(fam.closed_loop_poles(family, design.controller, rows).real)))
        for k, (spec, r) in enumerate(zip(problem.specs, report.specs)):
            box = r.box_worst if r.box_worst is not None else r.worst
            excess = worst[k]
            ok = excess <= verify.TOLERANCE
            print(f"| {problem.name} | {spec.label} | {_excess(spec, r, box)} | {excess:+.3g} | {where[k]} | "
                  f"{'yes' if ok else '**no**'} |")
        stable = max_re <= -problem.grid.min_decay
        print(f"| {problem.name} | closed-loop poles | largest real part {report.max_closed_loop_real_part:.4g} | "
              f"{max_re:.4g} | | {'yes' if stable else '**no**'} |")
        print(f"<!-- {family.size} plants, {time.perf_counter() - t0:.1f} s -->", flush=True)


def _excess(spec, r, box) -> str:
    """The certificate's box worst as an excess on the random plants' scale (dB for tracking, relative otherwise)."""
    if spec.kind == "tracking":
        return f"{box:+.3g}"
    return f"{box / r.bound - 1:+.3g}"


if __name__ == "__main__":
    main()
