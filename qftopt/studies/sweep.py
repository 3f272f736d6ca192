"""Parameter sweeps: one solve (verified, and proved within a budget) per point of a grid of problem variants.

A point is the problem with one or more fields replaced (:meth:`qftopt.problem.model.Problem.replace`, the
same validation as a file). Points run through a ``concurrent.futures.Executor``: a local
``ProcessPoolExecutor``, or a Dask ``distributed.Client``'s executor (same interface, so the same code
runs on a cluster). The first point runs alone; every later point starts from the design (proved or verified) of
its nearest solved neighbour on the grid (a warm start, first of its ``starts``), so the results can
depend on the order in which points finish (``warm_start_from`` records which start was used). A point's
status is that of its solve: ``proved``, ``verified`` (the proof's unresolved fraction per spec in the
``left:`` columns) or ``not converged`` (with the reason and the binding specs).

Rows go to a CSV as points finish. A rerun skips the points already in the file (by their values) and
warm-starts from their stored designs. Failed points keep their status and binding spec, never an
objective.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, wait
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ProblemError
from ..lti.design import Design
from ..lti.tf import TF
from ..problem.loader import from_dict
from ..problem.model import Problem
from ..verify.verdict import NOT_CONVERGED, PROVE_TIME, PROVED, VERIFIED

FIXED = ("status", "objective", "k_hf_db", "relative_degree", "gain_hf_db", "high_frequency")
TAIL = ("binding", "wall_s", "starts", "warm_start_from", "controller", "controller_num", "controller_den",
        "prefilter_num", "prefilter_den")
DONE = (PROVED, VERIFIED, NOT_CONVERGED)  # statuses a rerun keeps; an "error" row is run again
SOLVED = (PROVED, VERIFIED)  # statuses of a point with a design


@dataclass(frozen=True)
class Vary:
    """One swept field: its path and values."""

    path: str
    values: tuple[float, ...]


def parse_vary(text: str, log: bool = False) -> Vary:
    """``"specs[1].bound=1.2:2.4:7"`` (START:STOP:N, linear or with ``log`` geometric) or ``"PATH=a,b,c"``."""
    flag = "vary"
    if "=" not in text:
        raise ProblemError(flag, f"expected PATH=START:STOP:N or PATH=V1,V2,..., got {text!r}")
    path, rhs = (t.strip() for t in text.split("=", 1))
    from ..problem import paths

    paths.parse(path)

    def number(s: str) -> float:
        try:
            v = float(s)
        except ValueError:
            raise ProblemError(f"{flag} {path}", f"not a number: {s!r}") from None
        if not math.isfinite(v):
            raise ProblemError(f"{flag} {path}", f"not finite: {s!r}")
        return v

    if ":" in rhs:
        parts = rhs.split(":")
        if len(parts) != 3:
            raise ProblemError(f"{flag} {path}", f"expected START:STOP:N, got {rhs!r}")
        lo, hi = number(parts[0]), number(parts[1])
        try:
            n = int(parts[2])
        except ValueError:
            raise ProblemError(f"{flag} {path}", f"N must be an integer, got {parts[2]!r}") from None
        if n < 1 or (n == 1 and lo != hi):
            raise ProblemError(f"{flag} {path}", f"N must be at least 2 for a range (1 when START = STOP), got {n}")
        if log and (lo <= 0 or hi <= 0):
            raise ProblemError(f"{flag} {path}", "a log sweep needs positive START and STOP")
        values = np.geomspace(lo, hi, n) if log else np.linspace(lo, hi, n)
    else:
        values = [number(s) for s in rhs.split(",") if s.strip()]
        if not values:
            raise ProblemError(f"{flag} {path}", "no values")
    return Vary(path, tuple(float(f"{float(v):.12g}") for v in values))  # 1.6, not 1.5999999999999999


def _as_value(v: float):
    """Integral values as int (structure counts must be integers in the TOML), others as float."""
    return int(v) if float(v).is_integer() and abs(v) < 2**53 else float(v)


def variant(problem: Problem, assignments: Sequence[tuple[str, float]]) -> Problem:
    """``problem`` with every (path, value) replaced, validated as a file would be."""
    return problem.replace_fields({path: _as_value(value) if isinstance(value, float) else value
                                   for path, value in assignments})


def columns(problem: Problem, varies: Sequence[Vary]) -> list[str]:
    return ([v.path for v in varies] + list(FIXED) + [f"margin_db:{s.label}" for s in problem.specs]
            + [f"worst:{s.label}" for s in problem.specs] + [f"left:{s.label}" for s in problem.specs] + list(TAIL))


def _describe_binding(binding: list[dict]) -> str:
    out = []
    for b in binding:
        if "reason" in b:
            out.append(f"{b['spec']}: {b['reason']}")
        else:
            out.append(f"{b['spec']} at {b['plant']}, {b['frequency']:.4g} rad/s, excess {b['excess']:.3g}")
    return "; ".join(out)


def solve_point(source: dict, path: str, assignments: tuple, starts: int, seed: int,
                initial: Design | None, warm_from: int | None, prove_time: float | None = PROVE_TIME) -> dict:
    """Solve, verify and prove one point (runs in a worker); returns its CSV row, with ``_design`` when it has one.

    ``left:SPEC``: the fraction of box x band the proof left unresolved (0 proved; empty when it did not run).
    """
    from ..synth import solve
    from .metrics import design_metrics

    t0 = time.perf_counter()
    problem = variant(Problem(**{**from_dict(source).__dict__, "path": path}), assignments)
    sol = solve(problem, starts=starts, seed=seed, jobs=1, initial=initial, prove_time=prove_time)
    row: dict = {p: v for p, v in assignments}
    row.update(status=sol.status, starts=starts, warm_start_from="" if warm_from is None else warm_from,
               high_frequency=problem.high_frequency,
               binding="; ".join(t for t in (sol.reason, _describe_binding(sol.binding)) if t))
    if sol.ok:
        d = sol.design
        m = design_metrics(problem, d, sol.family, problem.grid.check)
        row.update(objective=float(sol.best.objective), k_hf_db=m["k_hf_db"], relative_degree=m["relative_degree"],
                   gain_hf_db=m["gain_db"][f"{problem.high_frequency:g}"], controller=d.controller.describe(),
                   controller_num=json.dumps(d.controller.num.tolist()),
                   controller_den=json.dumps(d.controller.den.tolist()),
                   prefilter_num=json.dumps(d.prefilter.num.tolist()),
                   prefilter_den=json.dumps(d.prefilter.den.tolist()))
        row["binding"] = ", ".join(r.name for r in sol.report.specs if r.margin_db < 0.05)  # met with < 0.05 dB
        for r in sol.report.specs:
            row[f"margin_db:{r.name}"] = r.margin_db
            row[f"worst:{r.name}"] = r.worst
            row[f"left:{r.name}"] = "" if r.left is None else r.left
        row["_design"] = d
    row["wall_s"] = time.perf_counter() - t0
    return row


def design_of(row: dict) -> Design | None:
    """The design (proved or verified) stored in a CSV row, or None."""
    if row.get("status") not in SOLVED or not row.get("controller_num"):
        return None
    g = TF.from_coeffs(json.loads(row["controller_num"]), json.loads(row["controller_den"]))
    f = TF.from_coeffs(json.loads(row["prefilter_num"]), json.loads(row["prefilter_den"]))
    return Design(g, f, name="sweep point")


def read_rows(path: Path, cols: list[str]) -> list[dict]:
    """Rows of an earlier run of the same sweep; ProblemError if the file has other columns."""
    if not path.exists() or path.stat().st_size == 0:
        return []
    with path.open(newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        if reader.fieldnames != cols:
            raise ProblemError(str(path), "exists with other columns (another sweep?); choose another -o")
        return list(reader)


def _typed(row: dict) -> dict:
    """A CSV row with its numeric cells as floats (empty cells stay empty)."""
    text = {"status", "binding", "controller", "controller_num", "controller_den", "prefilter_num", "prefilter_den"}
    out = {}
    for k, v in row.items():
        try:
            out[k] = v if k in text or v == "" else float(v)
        except ValueError:
            out[k] = v
    return out


def _key(values: Sequence[float]) -> tuple:
    return tuple(float(f"{float(v):.12g}") for v in values)


def _executor(spec: str, jobs: int) -> tuple[Executor | None, int, Callable[[], None]]:
    """(executor or None for in-process, points in flight, close)."""
    if spec == "local":
        if jobs == 1:
            return None, 1, lambda: None
        from ..parallel import pool as process_pool

        pool = process_pool(jobs)
        return pool, jobs, lambda: pool.shutdown(wait=True, cancel_futures=True)
    if spec.startswith("dask://"):
        try:
            from distributed import Client
        except ImportError:
            raise ProblemError("executor", "Dask is not installed (pip install 'qftopt[dask]')") from None
        try:
            client = Client(spec[len("dask://"):], timeout=10)
        except OSError as exc:
            raise ProblemError("executor", f"cannot reach the Dask scheduler at {spec}: {exc}") from None
        slots = max(jobs, sum(client.nthreads().values()))
        return client.get_executor(pure=False), slots, client.close
    raise ProblemError("executor", f"expected 'local' or dask://HOST:PORT, got {spec!r}")


def run(problem: Problem, varies: Sequence[Vary], output: str | Path, starts: int = 2, seed: int = 0, jobs: int = 1,
        executor: str = "local", progress: bool = True, initial: Design | None = None,
        prove_time: float | None = PROVE_TIME) -> list[dict]:
    """Solve every point of the grid of ``varies`` and write the CSV ``output``; returns its rows (grid order).

    Parameters
    ----------
    problem : the base problem (read from a file or a dict, so that it can be replaced).
    varies : the swept fields; the grid is their Cartesian product.
    starts : NLP starts per point (a warm start counts as one).
    jobs : points solved at once (worker processes for ``executor="local"``).
    executor : ``"local"`` or ``"dask://HOST:PORT"`` (a running Dask scheduler).
    progress : a progress bar on stderr.
    initial : the warm start of a point with no solved neighbour yet (e.g. a design of the base problem).
    prove_time : seconds for the interval proof of each point's design (None or 0: no proof).
    """
    if starts < 1:
        raise ProblemError("starts", "must be at least 1")
    if jobs < 1:
        raise ProblemError("jobs", "must be at least 1")
    if problem.source is None:
        raise ProblemError("problem", "a sweep needs a problem read from a file or a dict")
    grid = list(itertools.product(*(range(len(v.values)) for v in varies)))
    points = [tuple(v.values[i] for v, i in zip(varies, idx)) for idx in grid]
    for vals in points:  # every point is validated before anything is solved
        variant(problem, list(zip((v.path for v in varies), vals)))
    cols = columns(problem, varies)
    out = Path(output)
    old = read_rows(out, cols)
    rows: dict[int, dict] = {}
    by_key = {_key(vals): k for k, vals in enumerate(points)}
    outside = []  # rows of earlier runs at points outside this grid: kept in the file
    for r in old:
        k = by_key.get(_key([float(r[v.path]) for v in varies]))
        if k is not None and r["status"] in DONE:
            rows[k] = r
        elif k is None:
            outside.append(r)
    designs = {k: d for k, r in rows.items() if (d := design_of(r)) is not None}
    pending = [k for k in range(len(points)) if k not in rows]
    fresh = not out.exists() or out.stat().st_size == 0 or not old
    fh = out.open("w" if fresh else "a", newline="", encoding="utf-8")
    writer = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
    if fresh:
        writer.writeheader()
        fh.flush()
    bar = _bar()(total=len(points), initial=len(rows), desc="sweep", unit="point", file=sys.stderr,
               disable=not progress, dynamic_ncols=True)
    pool, slots, close = _executor(executor, jobs)

    def distance(a: int, b: int) -> int:
        return sum(abs(x - y) for x, y in zip(grid[a], grid[b]))

    def nearest(k: int) -> int | None:
        return min(designs, key=lambda j: (distance(k, j), j), default=None)

    def next_point() -> int:
        k = min(pending, key=lambda j: (distance(j, nearest(j)) if designs else 0, j))
        pending.remove(k)
        return k

    def submit(k: int):
        warm = nearest(k)
        args = (dict(problem.source), problem.path, tuple(zip((v.path for v in varies), points[k])), starts, seed,
                designs.get(warm, initial), "initial" if warm is None and initial is not None else warm, prove_time)
        return pool.submit(solve_point, *args) if pool is not None else _Done(solve_point, args)

    def record(k: int, fut) -> None:
        try:
            row = fut.result()
        except Exception as exc:  # noqa: BLE001 - an internal error of one point is reported in its row
            row = {**dict(zip((v.path for v in varies), points[k])), "status": "error",
                   "binding": f"{type(exc).__name__}: {exc}"}
        if (d := row.pop("_design", None)) is not None:
            designs[k] = d
        rows[k] = row
        writer.writerow(row)
        fh.flush()
        bar.set_postfix_str(f"{row['status']} at {', '.join(f'{p}={v:g}' for p, v in zip(cols, points[k]))}")
        bar.update(1)

    running: dict = {}
    finished_any = bool(rows)
    try:
        while pending or running:
            while pending and len(running) < slots and (finished_any or not running):
                k = next_point()
                running[submit(k)] = k
            done, _ = wait(list(running), return_when=FIRST_COMPLETED) if pool is not None else (list(running), None)
            for fut in done:
                record(running.pop(fut), fut)
                finished_any = True
    finally:
        close()
        bar.close()
        fh.close()
    ordered = [rows[k] for k in sorted(rows)]
    tmp = out.with_suffix(out.suffix + ".tmp")
    with tmp.open("w", newline="", encoding="utf-8") as fh2:
        w = csv.DictWriter(fh2, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        w.writerows(ordered + outside)
    os.replace(tmp, out)
    return [_typed({c: "" if r.get(c) is None else str(r.get(c, "")) for c in cols}) for r in ordered]


def _bar():
    """tqdm without its monitor thread (a thread alive at a fork is unsafe), as a subclass: no global setting."""
    from tqdm import tqdm

    class Bar(tqdm):
        monitor_interval = 0

    return Bar


class _Done:
    """A finished call with the ``result()`` of a future: the in-process path of ``jobs = 1``."""

    def __init__(self, fn, args):
        try:
            self._value, self._exc = fn(*args), None
        except Exception as exc:  # noqa: BLE001 - re-raised by result(), as a future does
            self._value, self._exc = None, exc

    def result(self):
        if self._exc is not None:
            raise self._exc
        return self._value
