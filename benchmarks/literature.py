"""Published QFT problems and designs: the published designs dense-checked, qftopt at the same and at one
richer controller structure (default flags, no reference used), as a Markdown table.

    python benchmarks/literature.py [--problems qft_toolbox_ex1,...] [--design-frequencies-only]

For each problem, every named reference ([reference] and [[references]]) is checked by `qftopt check`'s
sampled certificate (dense grid, box search, closed-loop stability: "verified" or "violated"), and `solve` runs
at its defaults (4 starts, seed 0, 2 worker processes, the interval proof within its default budget; its status
is "proved", "verified" or "not converged") with every reference removed, at the problem file's structure and at the richer
structure below, and for the problems of SPREAD (whose source poses tracking as a spread) in
``mode = "spread"`` at the file's structure. "worst margin" is the smallest margin in dB over the specs (negative: violated), with the
spec's name; "unstable" counts closed loops (grid and box plants) with a root at Re s > -min_decay.

``--design-frequencies-only`` reproduces the literature's own setting: the published designs' specs are
evaluated at the design frequencies and on the design parameter grid only (no refinement between them, no
box search; stability still by the closed-loop poles or the delay count), and qftopt solves with the check
grid replaced by the design frequencies and the check parameter grid by the design one (its certificate
then still refines between those frequencies and searches the box). Its numbers are labelled as such:
they are not certificates.
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import time
from pathlib import Path

import numpy as np

from qftopt.lti import design as dz
from qftopt.problem import loader as pb
from qftopt.qft import family as fam
from qftopt.synth.solve import solve
from qftopt.verify.sampled import certify, reported, spec_values

ROOT = Path(__file__).resolve().parents[1]

# the richer structure of each problem: one more zero and pole (or a zero and a pole for a static gain),
# the relative degree unchanged, so k_hf stays comparable
RICHER = {
    "qft_toolbox_ex1": {"real_zeros": 2, "real_poles": 1},
    "qft_toolbox_ex2": {"real_zeros": 3, "real_poles": 2},
    "acc_benchmark": {"real_zeros": 2, "real_poles": 1},
    "unstable_family": {"real_zeros": 1, "real_poles": 1},
    "thompson_nwokah_aircraft": {"real_zeros": 3, "real_poles": 3},
    "delay_pi": {"real_zeros": 2, "real_poles": 1},
}

# problems whose source poses tracking as the classical spread bound, the prefilter designed after the
# controller: qftopt also solves them in mode = "spread" (the problem files keep the joint default, a superset)
SPREAD = {
    "qft_toolbox_ex2": "qftex2.m: sisobnds(7, ...) tracking bounds, lpshape for G, then pfshape for F",
    "thompson_nwokah_aircraft": "QFT tracking bounds on the Nichols chart, then the prefilter",
}


def spread_mode(problem: pb.Problem) -> pb.Problem:
    specs = tuple(dataclasses.replace(s, mode="spread") if s.kind == "tracking" else s for s in problem.specs)
    return dataclasses.replace(problem, specs=specs)


def structure_text(g) -> str:
    parts = [f"{n} {k}" for n, k in (("int", g.integrators), ("z", g.real_zeros), ("p", g.real_poles),
                                      ("cz", g.complex_zeros), ("cp", g.complex_poles)) if n and k]
    return ", ".join(parts) or "gain"


def tf_structure(tf) -> str:
    z, p = tf.zeros, tf.poles
    ints = int(np.sum(np.abs(p) < 1e-12))
    cz, cp = int(np.sum(z.imag > 0)), int(np.sum(p.imag > 0))
    rz, rp = int(np.sum(z.imag == 0)), int(np.sum(p.imag == 0)) - ints
    parts = [f"{n} {k}" for n, k in (("int", ints), ("z", rz), ("p", rp), ("cz", cz), ("cp", cp)) if k]
    return ", ".join(parts) or "gain"


def margins(report) -> str:
    worst = min(report.specs, key=lambda r: r.margin_db)
    return f"{worst.margin_db:+.3f} ({worst.name})"


def loops(report) -> str:
    if not report.stable:
        return f"{report.unstable_plants} unstable" if report.unstable_plants >= 0 else "undecided"
    re = report.max_closed_loop_real_part
    return "stable (argument principle)" if np.isnan(re) else f"stable, max Re {re:.3g}"


def gains(problem, tf) -> tuple[str, str]:
    wh = problem.high_frequency
    k_hf = f"{20 * np.log10(abs(tf.gain)):.2f} (r = {tf.relative_degree})"
    return k_hf, f"{20 * np.log10(abs(tf.freqresp(wh))):.2f} at {wh:g}"


def design_frequencies_only(problem: pb.Problem) -> pb.Problem:
    grid = dataclasses.replace(problem.grid, check=problem.grid.design,
                               check_parameter_points=problem.grid.parameter_points)
    return dataclasses.replace(problem, grid=grid)


def rows_for(name: str, dfo: bool) -> list[str]:
    problem = pb.load(ROOT / "problems" / f"{name}.toml")
    out = []
    for ref in problem.references:
        d = dz.reference(problem, ref.name)
        t0 = time.perf_counter()
        if dfo:
            fam_d = fam.build(problem, problem.grid.parameter_points)
            w = np.asarray(problem.grid.design)
            report = certify(problem, d, family=fam_d, frequencies=w, box=False)  # for the closed-loop poles
            for spec, r in zip(problem.specs, report.specs):  # the worst at the design points only, no refinement
                v = spec_values(spec, fam_d, d, w, np.arange(fam_d.size))
                r.margin_db = reported(spec, float(np.max(v)))[2]
                r.ok = r.margin_db >= 0
            report.ok = all(r.ok for r in report.specs) and report.stable
        else:
            report = certify(problem, d)
        secs = time.perf_counter() - t0
        k_hf, g_hf = gains(problem, d.controller)
        src = f" ({ref.source})" if ref.source else ""
        out.append(f"| {name} | published: {ref.name}{src} | {tf_structure(d.controller)} | "
                   f"{report.status} | {margins(report)} | {loops(report)} | {k_hf} | {g_hf} | {secs:.1f} (check) |")
    bare = dataclasses.replace(problem, reference=None, references=())
    if dfo:
        bare = design_frequencies_only(bare)
    variants = [("qftopt", bare)]
    if name in RICHER:
        variants.append(("qftopt, richer", dataclasses.replace(
            bare, controller=dataclasses.replace(bare.controller, **RICHER[name]))))
    if name in SPREAD:
        variants.append(("qftopt, spread mode (as published)", spread_mode(bare)))
    for label, p in variants:
        t0 = time.perf_counter()
        sol = solve(p, starts=4, seed=0, jobs=2)
        secs = time.perf_counter() - t0
        if sol.ok:
            k_hf, g_hf = gains(p, sol.design.controller)
            out.append(f"| {name} | {label} | {structure_text(p.controller)} | {sol.status} | {margins(sol.report)} | "
                       f"{loops(sol.report)} | {k_hf} | {g_hf} | {secs:.1f} |")
        else:
            why = margins(sol.report) if sol.report is not None else (sol.binding[0]["spec"] if sol.binding else "-")
            out.append(f"| {name} | {label} | {structure_text(p.controller)} | {sol.describe()} | {why} | - | - | - | "
                       f"{secs:.1f} |")
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--problems", default=",".join(RICHER))
    ap.add_argument("--design-frequencies-only", action="store_true")
    args = ap.parse_args()
    setting = ("DESIGN FREQUENCIES ONLY (the literature's setting; not certificates)" if args.design_frequencies_only
               else "dense certificate")
    print(f"Setting: {setting}. Machine: {platform.machine()}, {platform.system()}, Python {platform.python_version()}; "
          "qftopt solve at default flags (4 starts, seed 0, 2 jobs), references removed.\n")
    print("| problem | design | controller structure | status | worst margin dB (spec) | closed loops | k_hf dB | "
          "\\|G(jw)\\| dB at w rad/s | wall s |")
    print("|---|---|---|---|---|---|---|---|---:|")
    for name in args.problems.split(","):
        for row in rows_for(name.strip(), args.design_frequencies_only):
            print(row, flush=True)


if __name__ == "__main__":
    main()
