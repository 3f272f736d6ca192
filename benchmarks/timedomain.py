"""What sampling costs the founding problem, and what the step-envelope check costs.

    .venv/bin/python benchmarks/timedomain.py [--no-solve]

Tables:

1. The paper's design on the pump at sample times from 0.25 to 5 ms: per spec, the margin of the loop as it runs
   (Tustin, zero-order hold, one sample of delay) beside the continuous loop's, and the slowest closed-loop pole.
   Above 1 ms the design grid and the tracking band are cut to 0.9 and 0.6 of pi/T (they must lie below Nyquist).
2. ``qftopt solve`` of problems/pump_actuator_sampled.toml (1 ms), its margins beside the continuous ones.
3. The certificate's parts on the pump (1948 plants): the closed-loop poles of the sampled loop (eigenvalues of the
   discrete loop) against the continuous loop's (roots of the characteristic polynomial), as a ratio in one run.
4. ``qftopt solve`` of problems/qft_toolbox_step.toml and its step-envelope check: plants, samples, the time it
   takes against the whole certificate.

Timings are wall-clock on a shared machine: each line shows ``uptime``'s load beside it; the counts and ratios
are the figures to compare.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import qftopt
from qftopt.lti import design as dz
from qftopt.qft import family as fam
from qftopt.verify import sampled as verify
from qftopt.verify import sampledloop, timedomain


def load() -> str:
    return f"load {os.getloadavg()[0]:.2f}"


def margins_table(report) -> list[str]:
    sl = report.sampled_loop
    return [f"    {r['name']:<20} sampled {r['sampled_margin_db']:+8.3f} dB  continuous {r['continuous_margin_db']:+8.3f} dB"
            f"  cost {r['cost_db']:+.4f} dB" for r in sl["specs"]]


def sample_times() -> None:
    print("1. the paper's design on the pump, by sample time (margins on the check grid, dB)")
    base = qftopt.load_problem("pump_actuator_sampled")
    design = dz.reference(base)
    for ts in (0.00025, 0.0005, 0.001, 0.002, 0.005):
        nyq = np.pi / ts
        prob = base.replace_fields({"controller.sample_time": ts, "grid.design.max": min(3000.0, 0.9 * nyq),
                                    "specs[0].max_frequency": min(2000.0, 0.6 * nyq)})
        t0 = time.perf_counter()
        rep = verify.certify(prob, design)
        print(f"  T = {1e3 * ts:g} ms (pi/T = {nyq:.0f} rad/s): {'certified' if rep.ok else 'not certified'}, "
              f"slowest pole {rep.max_closed_loop_real_part:.4f} (continuous "
              f"{rep.sampled_loop['continuous_max_real_part']:.4f}); {time.perf_counter() - t0:.1f} s, {load()}")
        print("\n".join(margins_table(rep)))


def solve_sampled_pump() -> None:
    print("2. qftopt solve problems/pump_actuator_sampled.toml (T = 1 ms)")
    prob = qftopt.load_problem("pump_actuator_sampled")
    t0 = time.perf_counter()
    sol = qftopt.solve(prob)
    rounds = sum(len(s.rounds) for s in sol.starts)
    iters = sum(r.iterations for s in sol.starts for r in s.rounds)
    print(f"  {sol.status}: G = {sol.design.controller.describe() if sol.design else '-'}; {len(sol.starts)} starts, "
          f"{rounds} rounds, {iters} IPOPT iterations; {time.perf_counter() - t0:.1f} s, {load()}")
    if sol.report is not None:
        print("\n".join(margins_table(sol.report)))


def pole_cost() -> None:
    print("3. closed-loop poles of the pump's check family (1948 plants), the paper's controller")
    sampled = qftopt.load_problem("pump_actuator_sampled")
    cont = sampledloop.continuous(sampled)
    g = dz.reference(sampled).controller
    out = {}
    for name, prob in (("continuous", cont), ("sampled", sampled)):
        family = fam.build(prob, prob.grid.check_parameter_points)
        t0 = time.perf_counter()
        for a in range(0, family.size, 256):
            fam.closed_loop_poles(family, g, np.arange(a, min(a + 256, family.size)))
        out[name] = time.perf_counter() - t0
        print(f"  {name:<10} {family.size} plants: {out[name]:.3f} s, {load()}")
    print(f"  ratio sampled/continuous {out['sampled'] / out['continuous']:.2f} (same run)")


def step_problem() -> None:
    print("4. qftopt solve problems/qft_toolbox_step.toml (overshoot <= 20 %, settling <= 2 s) and its envelope check")
    prob = qftopt.load_problem("qft_toolbox_step")
    t0 = time.perf_counter()
    sol = qftopt.solve(prob)
    print(f"  {sol.status} in {time.perf_counter() - t0:.1f} s, {load()}")
    if sol.design is None:
        return
    family = fam.build(prob, prob.grid.check_parameter_points)
    t0 = time.perf_counter()
    rep = verify.certify(prob, sol.design, family=family)
    t_cert = time.perf_counter() - t0
    t0 = time.perf_counter()
    (check,) = timedomain.check(prob, sol.design, family)
    t_env = time.perf_counter() - t0
    print(f"  T_U = {check.upper}; T_L = {check.lower}")
    print(f"  envelope: {check.plants_within}/{check.n_plants} grid plants inside ({rep.time_domain[0]['n_plants']} "
          f"with the box search's), {check.samples} samples to {check.span:.3g} s; largest overshoot "
          f"{check.overshoot:.3g} %, latest settling {check.settling_time:.4g} s; worst excursion "
          f"{check.worst_excursion:+.3g} of the step")
    print(f"  certificate {t_cert:.2f} s, of which the envelope of the grid plants {t_env:.2f} s "
          f"(ratio {t_env / t_cert:.2f}), {load()}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-solve", action="store_true", help="skip the two solves (tables 2 and 4)")
    args = parser.parse_args()
    sample_times()
    if not args.no_solve:
        solve_sampled_pump()
    pole_cost()
    if not args.no_solve:
        step_problem()


if __name__ == "__main__":
    main()
