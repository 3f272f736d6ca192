"""Design studies of the founding problem: variants of ``problems/pump_actuator.toml``, solved once and stored.

Each study changes one thing (the (26) bound, the prefilter's ``max_hf_gain``, the sensor lag, the moving
mass range, the controller order) through :meth:`qftopt.problem.model.Problem.replace_fields`. ``store`` solves every
variant (:func:`qftopt.studies.sweep.solve_point`, the sweep's own worker) and writes one JSON per variant into
``docs/designs/studies/``: the design when it has one (proved or verified), else the status and the binding specs. The notebook
``02_tradeoffs.ipynb`` certifies the stored designs again instead of re-solving, unless asked to solve.

Usage: ``python -m qftopt.studies.variants [--jobs 2] [--starts 2]`` (the studies, about 5 minutes on 2 cores) and
``python -m qftopt.studies.variants --front-csv FRONT.csv`` (the front, from ``qftopt pareto ... -o FRONT.csv`` with
``FRONT_ARGS``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from ..lti.design import Design
from ..problem.model import Problem

PROBLEM = "pump_actuator"  # the bundled problem (qftopt examples)
STARTS, SEED = 2, 0

STUDIES: dict[str, list[tuple[str, dict]]] = {
    "sensitivity": [("M_s = 1.5", {"specs[2].bound": 1.5}), ("M_s = 1.8 (the file's)", {}),
                    ("M_s = 2.2", {"specs[2].bound": 2.2})],
    "prefilter": [("F(inf) <= 1 (the file's)", {}), ("F(inf) <= 2", {"prefilter.max_hf_gain": 2.0}),
                  ("no bound on F(inf)", {"prefilter.max_hf_gain": None})],
    "sensor": [("H = 1/(0.025 s + 1) (the file's)", {}), ("H = 1/(0.05 s + 1)", {"sensor.tf": "1/(0.05*s + 1)"}),
               ("H = 1/(0.1 s + 1)", {"sensor.tf": "1/(0.1*s + 1)"})],
    "mass": [("m_rod 9-11 kg (the file's)", {}), ("m_rod 9-20 kg", {"parameters.m_rod.max": 20.0}),
             ("m_rod 9-40 kg", {"parameters.m_rod.max": 40.0})],
    "order": [("1 zero, 2 poles (eq. 27's)", {}), ("1 zero, 3 poles", {"controller.real_poles": 3}),
              ("2 zeros, 3 poles", {"controller.real_zeros": 2, "controller.real_poles": 3})],
}


def key(fields: dict) -> str:
    """The file name of a variant: ``base`` or the fields and values."""
    if not fields:
        return "base"
    text = "_".join(f"{p}={v}" for p, v in sorted(fields.items()))
    return "".join(ch if ch.isalnum() or ch in "=.-_" else "_" for ch in text)


def variants() -> dict[str, dict]:
    """Every distinct variant of all studies, by key."""
    return {key(f): f for study in STUDIES.values() for _, f in study}


def load(fields: dict, store: Path) -> tuple[dict, Design | None]:
    """The stored result of a variant and its design (None when the solve returned none)."""
    data = json.loads((store / f"{key(fields)}.json").read_text(encoding="utf-8"))
    if "controller" not in data:
        return data, None
    from ..lti import design as dz

    return data, dz.load(store / f"{key(fields)}.json")


FRONT_ARGS = ["--minimize", "gain_at:100", "--versus", "disturbance:0.5", "--points", "6", "--jobs", "2"]


def store_front(csv_path: Path, out: Path) -> None:
    """``front_<i>.json`` from the CSV of ``qftopt pareto PROBLEM *FRONT_ARGS -o CSV``."""
    import csv

    from .sweep import design_of

    with Path(csv_path).open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    path = next(c for c in rows[0] if c.startswith("specs["))
    out.mkdir(parents=True, exist_ok=True)
    for old in out.glob("front_*.json"):
        old.unlink()
    for i, r in enumerate(rows):
        d = design_of(r)
        data = {"path": path, "eps": float(r[path]), "status": r["status"], "binding": r["binding"],
                "command": "qftopt pareto problems/pump_actuator.toml " + " ".join(FRONT_ARGS)}
        if d is not None:
            data.update(d.to_dict())
        (out / f"front_{i}.json").write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")


def load_front(store: Path) -> list[tuple[float, Design | None, str, str]]:
    """The stored front: (eps, design or None, status, binding) by increasing eps."""
    from ..lti import design as dz

    out = []
    for f in sorted(store.glob("front_*.json"), key=lambda p: int(p.stem.split("_")[1])):
        data = json.loads(f.read_text(encoding="utf-8"))
        out.append((data["eps"], dz.load(f) if "controller" in data else None, data["status"],
                    data["binding"]))
    return sorted(out, key=lambda t: t[0])


def solve_variant(problem: Problem, fields: dict, starts: int = STARTS, seed: int = SEED) -> dict:
    """Solve, verify and prove one variant; the stored JSON's content."""
    return _solve(dict(problem.source), problem.path, fields, starts, seed)


def _solve(source: dict, path: str, fields: dict, starts: int, seed: int) -> dict:
    from .sweep import solve_point

    row = solve_point(source, path, tuple(fields.items()), starts, seed, None, None)
    design = row.pop("_design", None)
    out = {"fields": fields, "status": row["status"], "binding": row["binding"], "starts": starts, "seed": seed,
           "solve_seconds": row["wall_s"]}
    if design is not None:
        out.update(design.to_dict())
        out["gain_at_high_frequency_db"] = row["gain_hf_db"]
    return out


def store(out: Path, jobs: int = 2, starts: int = STARTS) -> None:
    from ..parallel import pool
    from ..problem.loader import load as load_problem

    problem = load_problem(PROBLEM)
    todo = variants()
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with pool(jobs) as workers:
        futures = {k: workers.submit(_solve, dict(problem.source), problem.path, f, starts, SEED)
                   for k, f in todo.items()}
        for k, fut in futures.items():
            data = fut.result()
            (out / f"{k}.json").write_text(json.dumps(data, indent=2, default=float) + "\n", encoding="utf-8")
            print(f"{k}: {data['status']} {data.get('gain_at_high_frequency_db', '')} "
                  f"({data['solve_seconds']:.1f} s)", flush=True)
    print(f"{len(todo)} variants in {time.perf_counter() - t0:.0f} s -> {out}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--starts", type=int, default=STARTS)
    ap.add_argument("--front-csv", default=None, help="store the front from this pareto CSV instead of solving")
    ap.add_argument("--out", default="docs/designs/studies", help="the folder of the stored designs")
    a = ap.parse_args()
    if a.front_csv:
        store_front(Path(a.front_csv), Path(a.out))
    else:
        store(Path(a.out), a.jobs, a.starts)
