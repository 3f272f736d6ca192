"""Time of qftopt's phases against a plain NumPy loop that does the same work for the founding problem.

Usage::

    python benchmarks/speed.py [--repeat N]

For ``problems/pump_actuator.toml`` and ``problems/qft_toolbox_ex2.toml`` it prints the time of:
importing :mod:`qftopt.cli` and building its parser (in a fresh interpreter), building the check
family, the plant responses on the check grid, certifying the reference design
(:func:`qftopt.verify.sampled.certify`) and the closed-loop poles of the whole family. Each phase is the best
of ``--repeat`` runs (default 3), and is also shown as a ratio to the *yardstick*: a plain NumPy script,
typed here independently of the problem file, that loops in Python over the 3-point grid of every
parameter of the pump's P1-P4 (2916 plants, 729 per model; the unused K of P1 and P2 is looped over
too), and computes at 4000 log-spaced frequencies from 1e-3 to 1e5 rad/s |L/(1+L)|, |1/(1+L)|, the
tracking range (the spread of |F G P/(1+L)| over the plants against T_U and T_L) and the roots of every
closed-loop polynomial (``np.roots`` after scaling s). It uses the paper's design, eqs. (27) and (29),
with H = 1/(0.025 s + 1). The yardstick's worst values are printed next to the certificate's as a
cross-check (the certificate is a little higher: it refines between grid frequencies).

Then (unless ``--no-solve``) the phases of ``solve`` at default flags as the solver reports them (setup
with the global stage, the search over all starts, the certificate, the proof; per exchange round the NLP, its
build and the dense screen), and the wall time and peak memory of ``qftopt check`` and ``qftopt solve``
in fresh interpreters, also as ratios to the yardstick measured in the same run.

Then (unless ``--no-rounds``) the exchange rounds of both problems three ways, in-process with one job and no
proof: cold rounds on a growing working set (every round from the last iterate, zero multipliers), warm rounds
(IPOPT from the last round's primal and dual solution, :data:`qftopt.synth.exchange.WARM_ROUNDS`), and warm rounds
on a working set that also shrinks (:mod:`qftopt.synth.workingset`), each with a full screen every round, and
the default, whose rounds between full screens screen near the last worst points
(:data:`qftopt.synth.exchange.FULL_EVERY`): rounds, focused rounds, IPOPT iterations, working-set sizes, NLP and
screen seconds, the objective and the status; and each round of the default (the last) with its start.

Last, the targets of issue 18 against the commands' wall times, each over the yardstick run just before it. Every timing line is taken on
whatever the machine is doing: the load average is printed at the start and at the end.
"""

from __future__ import annotations

import argparse
import itertools
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from qftopt.lti import design as dz
from qftopt.problem import loader as pb
from qftopt.qft import family as fam
from qftopt.verify.sampled import certify

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ("pump_actuator", "qft_toolbox_ex2")
IMPORT_CLI = ("import time; t0 = time.perf_counter(); from qftopt import cli; cli.build_parser(); "
              "print(time.perf_counter() - t0)")

# The pump of the paper (Table 1), typed independently of problems/pump_actuator.toml.
VD, AA, ALPHA = 8e-6, 3167e-6, 0.75
GRID = {
    "tau_m": np.linspace(2.3, 4.0, 3),
    "Km": np.linspace(5.6, 6.0, 3),
    "C": np.geomspace(2.20e-12, 7.03e-12, 3),
    "m_rod": np.linspace(9.0, 11.0, 3),
    "f": np.linspace(600.0, 1200.0, 3),
    "K": np.geomspace(1.88e-10, 37.6e-10, 3),  # K_b of P3, K_a of P4; P1 and P2 do not use it
}


def best_of(repeat: int, fn):
    """(best wall time in s, result of the last run) of ``repeat`` calls of ``fn``."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def cli_import_seconds(repeat: int) -> float:
    """Median time of ``from qftopt import cli; cli.build_parser()`` in fresh interpreters."""
    runs = [float(subprocess.run([sys.executable, "-c", IMPORT_CLI], capture_output=True, text=True, check=True,
                                 cwd=ROOT).stdout) for _ in range(repeat)]
    return statistics.median(runs)


def pump_plant(model: int, tau_m, Km, C, m_rod, f, K) -> tuple[np.ndarray, np.ndarray]:
    """(num, den), descending powers of s, of the paper's eqs. (11), (12), (16), (19)."""
    motor = [1.0, tau_m]
    gain = AA * VD * tau_m * Km
    if model < 2:  # quadrants I, II
        num = [(1 + ALPHA**2) * gain / (ALPHA if model == 1 else 1.0)]
        return np.array(num), np.polymul(motor, [m_rod * C, C * f, (1 + ALPHA**2) * AA**2])
    k_dc = K if model == 2 else ALPHA * K  # the K_b term of P3, the alpha K_a term of P4
    num = [(1 + ALPHA) * C * gain, k_dc * gain]
    cubic = [m_rod * C**2, m_rod * C * K + f * C**2, f * C * K + (1 + ALPHA**2) * AA**2 * C,
             (1.0 if model == 2 else ALPHA**2) * K * AA**2]
    return np.array(num), np.polymul(motor, cubic)


def scaled_roots(desc: np.ndarray) -> np.ndarray:
    """Roots of one polynomial after s = sigma z, sigma = |a_0 / a_n|^(1/n)."""
    n = desc.size - 1
    sigma = abs(desc[-1] / desc[0]) ** (1.0 / n)
    return np.roots(desc * sigma ** np.arange(n, -1, -1.0)) * sigma


def yardstick() -> dict:
    """The plain loop over 2916 plants: worst |T|, worst |S|, tracking excess, largest closed-loop real part."""
    w = np.geomspace(1e-3, 1e5, 4000)
    s = 1j * w
    g_num, g_den = 200 * np.array([1 / 8, 1.0]), np.polymul([1.0, 0.0], np.polymul([1 / 20, 1.0], [1 / 20, 1.0]))
    f_num, f_den = np.array([1 / 16, 0.4, 1.0]), np.polymul([0.5, 1.0], [1 / 3, 1.0])
    h_num, h_den = np.array([1.0]), np.array([0.025, 1.0])
    G = np.polyval(g_num, s) / np.polyval(g_den, s)
    F = np.polyval(f_num, s) / np.polyval(f_den, s)
    H = np.polyval(h_num, s) / np.polyval(h_den, s)
    t_u = np.abs((s / 2.3 + 1) * (s / 40 + 1) / ((s / 3 + 1) * (s / 4 + 1) * (s / 8 + 1)))
    t_l = np.abs(1 / ((s / 2 + 1) * (s / 3 + 1) * (s / 4 + 1) * (s / 200 + 1) ** 2))
    worst_t = worst_s = max_re = -np.inf
    t_max, t_min = np.full(w.size, -np.inf), np.full(w.size, np.inf)
    for model in range(4):
        for point in itertools.product(*GRID.values()):
            num, den = pump_plant(model, *point)
            P = np.polyval(num, s) / np.polyval(den, s)
            L = G * P * H
            worst_t = max(worst_t, np.max(np.abs(L / (1 + L))))
            worst_s = max(worst_s, np.max(np.abs(1 / (1 + L))))
            T = np.abs(F * G * P / (1 + L))
            t_max, t_min = np.maximum(t_max, T), np.minimum(t_min, T)
            char = np.polyadd(np.polymul(np.polymul(g_den, den), h_den), np.polymul(np.polymul(g_num, num), h_num))
            max_re = max(max_re, np.max(scaled_roots(char).real))
    excess = np.maximum(20 * np.log10(t_max / t_u), 20 * np.log10(t_l / t_min))
    return {"plants": 4 * 3 ** len(GRID), "stability": worst_t, "sensitivity": worst_s,
            "tracking_db": float(np.max(excess)), "max_real_part": max_re}


def phases(path: Path, repeat: int) -> tuple[list[tuple[str, float]], dict]:
    """(phase, seconds) rows of one problem, and the reference design's certificate."""
    problem = pb.load(path)
    design = dz.reference(problem)
    build_s, family = best_of(repeat, lambda: fam.build(problem, problem.grid.check_parameter_points))
    w = np.asarray(problem.grid.check)
    response_s, _ = best_of(repeat, lambda: family.response(w))
    certify_s, report = best_of(repeat, lambda: certify(problem, design, family=family))
    poles_s, _ = best_of(repeat, lambda: fam.closed_loop_poles(family, design.controller))
    rows = [(f"family build ({family.size} plants)", build_s),
            (f"plant responses ({family.size} x {w.size})", response_s),
            ("certify the reference design", certify_s),
            (f"closed-loop poles ({family.size} plants)", poles_s)]
    return rows, report


def box_evaluations(path: Path) -> tuple[int, int]:
    """(calls, points) of the excess function in the box search of the reference design's certificate."""
    from qftopt.verify import boxsearch

    problem = pb.load(path)
    count = [0, 0]
    ascend = boxsearch.ascend

    def counted(f, *args):
        def g(z):
            count[0] += 1
            count[1] += z.shape[0]
            return f(z)

        return ascend(g, *args)

    boxsearch.ascend = counted
    try:
        certify(problem, dz.reference(problem))
    finally:
        boxsearch.ascend = ascend
    return count[0], count[1]


def command_seconds(argv: list[str]) -> tuple[float, float]:
    """(wall seconds, peak resident memory in MB) of one ``qftopt`` command in a fresh interpreter."""
    # VmHWM, not RUSAGE_SELF: ru_maxrss survives exec and would count this benchmark's own memory
    code = ("import re, resource, sys, time; t0 = time.perf_counter(); from qftopt import cli; rc = cli.main(sys.argv[1:]); "
            "hwm = int(re.search(r'VmHWM:\\s+(\\d+)', open('/proc/self/status').read()).group(1)); "
            "print(time.perf_counter() - t0, hwm, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, file=sys.stderr)")
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, cwd=ROOT, check=False)
    wall = time.perf_counter() - t0
    if out.returncode not in (0, 1):
        raise RuntimeError(f"qftopt {' '.join(argv)} failed: {out.stderr.strip().splitlines()[-1:]}")
    _, self_kb, child_kb = out.stderr.strip().splitlines()[-1].split()
    return wall, max(int(self_kb), int(child_kb)) / 1024


def solve_phases(name: str) -> list[tuple[str, float]]:
    """The phases of ``qftopt solve`` at default flags (the reduced structures, the proof and the bound), as the
    solver reports them."""
    from qftopt.api import solve

    problem = pb.load(ROOT / "problems" / f"{name}.toml")
    sol = solve(problem)
    t = sol.timings
    rows = [("solve: setup (family, screen, global stage)", t["setup"]),
            ("  of which the reduced structures", t.get("reduced", 0.0)),
            ("solve: search (all starts, --jobs 2)", t["search"]),
            ("solve: margin continuation", t.get("margins", 0.0)),
            ("solve: certificate of the winner", t.get("certify", float("nan"))),
            ("solve: interval proof", t.get("prove", float("nan"))),
            ("solve: lower bound", t.get("bound", 0.0)),
            ("solve: total", t["total"])]
    rounds = [r for st in sol.starts for r in st.rounds]
    if rounds:
        rows += [(f"solve: NLP per round (mean of {len(rounds)})", statistics.mean(r.nlp_seconds for r in rounds)),
                 ("solve: NLP build per round", statistics.mean(r.build_seconds for r in rounds)),
                 ("solve: screen per round", statistics.mean(r.screen_seconds for r in rounds))]
    return rows


ROUND_VARIANTS = (("cold rounds, growing set", False, 0, 1), ("warm rounds, growing set", True, 0, 1),
                  ("warm rounds, shrinking set", True, None, 1), ("warm, shrinking, focused screens", True, None, None))
TARGETS = {("pump_actuator", "solve"): 3.0, ("qft_toolbox_ex2", "solve"): 1.0, ("pump_actuator", "check"): 1.0}


def round_variants(name: str) -> None:
    """The exchange rounds of ``name`` with and without warm starts, a shrinking working set and focused screens (one
    job, in process, so that the switches reach the exchange loop; no proof)."""
    from qftopt.synth import exchange, solve, workingset

    problem = pb.load(ROOT / "problems" / f"{name}.toml")
    default_drop, default_full = workingset.DROP_ROUNDS, exchange.FULL_EVERY
    print(f"{name}: {'variant':<33} {'status':<9} {'objective':>10} {'rounds':>6} {'focused':>7} {'IPOPT it':>8} "
          f"{'it/round':>8} {'pairs mean':>10} {'pairs max':>9} {'NLP s':>7} {'screen s':>8}")
    try:
        for label, warm, drop, full in ROUND_VARIANTS:
            exchange.WARM_ROUNDS, workingset.DROP_ROUNDS = warm, default_drop if drop is None else drop
            exchange.FULL_EVERY = default_full if full is None else full
            sol = solve(problem, jobs=1, prove_time=None)
            rounds = [r for st in sol.starts for r in st.rounds]
            sizes = [[r.solved_pairs for r in st.rounds] for st in sol.starts]
            flat = [n for sz in sizes for n in sz]
            its = sum(r.iterations for r in rounds)
            objective = f"{sol.best.objective:.5f}" if sol.best is not None else "-"
            print(f"{name}: {label:<33} {sol.status:<9} {objective:>10} {len(rounds):>6} "
                  f"{sum(r.focused for r in rounds):>7} {its:>8} {its / max(len(rounds), 1):>8.1f} "
                  f"{statistics.mean(flat):>10.0f} {max(flat):>9} {sum(r.nlp_seconds for r in rounds):>7.2f} "
                  f"{sum(r.screen_seconds for r in rounds):>8.2f}", flush=True)
        print(f"{name}: rounds of the last variant (start, round: IPOPT iterations, pairs the NLP saw, dropped after)")
        for st, sz in zip(sol.starts, sizes):
            print(f"  start {st.start} ({st.status}): " + ", ".join(
                f"{r.index}: {r.iterations} it, {n} pairs, -{r.dropped}{' (focused)' if r.focused else ''}"
                for r, n in zip(st.rounds, sz)))
    finally:
        exchange.WARM_ROUNDS, workingset.DROP_ROUNDS, exchange.FULL_EVERY = True, default_drop, default_full


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-solve", action="store_true", help="skip the solve phases and the command wall times")
    ap.add_argument("--no-rounds", action="store_true", help="skip the exchange rounds with and without warm starts")
    args = ap.parse_args()
    from qftopt.cli import tune_allocator

    tune_allocator()  # as the CLI does, so that the in-process phases allocate as the commands do
    print("load average at the start: " + " ".join(f"{x:.2f}" for x in os.getloadavg()))
    yard_s, yard = best_of(args.repeat, yardstick)
    print(f"yardstick: {yard['plants']} plants x 4000 frequencies in a Python loop: {yard_s:.2f} s")
    print(f"{'problem':<17} {'phase':<36} {'s':>8} {'x yardstick':>12}")
    cli_s = cli_import_seconds(args.repeat)
    print(f"{'-':<17} {'import qftopt.cli + build_parser':<36} {cli_s:>8.3f} {cli_s / yard_s:>12.4f}")
    for name in PROBLEMS:
        rows, report = phases(ROOT / "problems" / f"{name}.toml", args.repeat)
        for phase, seconds in rows:
            print(f"{name:<17} {phase:<36} {seconds:>8.3f} {seconds / yard_s:>12.4f}", flush=True)
        if name == "pump_actuator":
            specs = {r.kind: r.worst for r in report.specs}
            print(f"cross-check, yardstick / certificate: |T| {yard['stability']:.4f} / {specs['stability']:.4f}, "
                  f"|S| {yard['sensitivity']:.4f} / {specs['sensitivity']:.4f}, tracking excess "
                  f"{yard['tracking_db']:+.2e} / {specs['tracking']:+.2e} dB, largest real part "
                  f"{yard['max_real_part']:.4f} / {report.max_closed_loop_real_part:.4f}")
            print(f"{name:<17} {'  of which the box search':<36} {report.box['seconds']:>8.3f} "
                  f"{report.box['seconds'] / yard_s:>12.4f}")
            calls, points = box_evaluations(ROOT / "problems" / f"{name}.toml")
            print(f"box search of the reference design: {report.box['searches']} local searches, {calls} calls of the "
                  f"excess, {points} points (a count: the same at any load)")
    if args.no_solve:
        return
    for name in PROBLEMS:
        for phase, seconds in solve_phases(name):
            print(f"{name:<17} {phase:<36} {seconds:>8.3f} {seconds / yard_s:>12.4f}", flush=True)
    print(f"{'problem':<17} {'command (wall, fresh interpreter)':<36} {'s':>8} {'x yardstick':>12} {'peak MB':>8} "
          f"{'yardstick s':>11} {'load':>5}")
    walls = {}
    for name in PROBLEMS:
        toml = f"problems/{name}.toml"
        for argv in (["check", toml], ["check", toml, "--no-prove"], ["solve", toml, "-o", "/dev/null", "--quiet"],
                     ["solve", toml, "-o", "/dev/null", "--quiet", "--no-prove", "--no-bound"]):
            near_s, _ = best_of(1, yardstick)  # the yardstick in the same minute as the command
            wall, mb = command_seconds(argv)
            label = " ".join(["qftopt", argv[0], *(a for a in argv if a.startswith("--no-"))])
            walls[name, label] = wall / near_s
            print(f"{name:<17} {label:<36} {wall:>8.3f} {wall / near_s:>12.4f} {mb:>8.0f} {near_s:>11.2f} "
                  f"{os.getloadavg()[0]:>5.2f}", flush=True)
    if not args.no_rounds:
        for name in PROBLEMS:
            round_variants(name)
    print("issue 18's targets, each command against the yardstick run just before it (the proof and the bound are "
          "other work: each command with and without them)")
    print(f"{'problem':<17} {'command':<36} {'x yardstick':>12} {'target':>7}  met")
    for (name, label), ratio in walls.items():
        target = TARGETS.get((name, label.split()[1]))
        if target is not None:
            print(f"{name:<17} {label:<36} {ratio:>12.2f} {target:>7.1f}  {'yes' if ratio <= target else 'no'}")
    print("load average at the end: " + " ".join(f"{x:.2f}" for x in os.getloadavg()))


if __name__ == "__main__":
    main()
