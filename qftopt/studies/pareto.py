"""Two-objective fronts by the epsilon-constraint method: sweep a bound on the second objective, minimise the first.

The second objective is a spec's closed-loop function (``specs[i]``, an existing spec with a constant bound,
or ``KIND:WMAX``, a new spec of that kind for w <= WMAX, e.g. ``disturbance:0.5`` for the load-force path
|P_d/(1+L)| below 0.5 rad/s). Each point is a :mod:`qftopt.studies.sweep` point of ``specs[i].bound``: solved,
verified and proved within the budget, warm-started from its neighbour. Only points with a design (proved or
verified) make the front, each with its status; its x value is the certificate's worst value of that spec (at
or below the bound), its y value the objective of the design.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ProblemError
from ..lti.design import Design
from ..problem.model import SPEC_KINDS, Problem
from .sweep import SOLVED

MAGNITUDE_KINDS = tuple(k for k in SPEC_KINDS if k != "tracking")


@dataclass(frozen=True)
class Anchor:
    """A design drawn on the front's axes: its objective, its value of the second objective, and its status."""

    name: str
    objective_db: float
    value: float
    status: str  # against the problem's own specs (without the epsilon constraint): proved, verified or violated
    note: str = ""
    reference: bool = False  # a design to compare with (its value also becomes a bound of the front)


def objective_problem(problem: Problem, minimize: str) -> tuple[Problem, float | None]:
    """The problem with ``[objective]`` from ``gain_at:W``, ``hf_gain`` or ``noise_effort``; and W (or None)."""
    kind, _, arg = minimize.partition(":")
    if kind == "gain_at":
        try:
            w = float(arg)
        except ValueError:
            raise ProblemError("minimize", f"expected gain_at:FREQUENCY (rad/s), got {minimize!r}") from None
        if not (math.isfinite(w) and w > 0):
            raise ProblemError("minimize", "the frequency must be positive")
        return problem.replace_fields({"objective.minimize": "gain_at", "objective.frequency": w,
                                       "objective.high_frequency": w}), w
    if kind in ("hf_gain", "noise_effort") and not arg:
        return problem.replace("objective.minimize", kind), None
    raise ProblemError("minimize", f"expected gain_at:FREQUENCY, hf_gain or noise_effort, got {minimize!r}")


def versus_problem(problem: Problem, versus: str) -> tuple[Problem, int, bool]:
    """The problem with the constrained spec; (problem, its index, whether it was added)."""
    m = re.fullmatch(r"specs\[(\d+)\]", versus)
    if m:
        i = int(m.group(1))
        if i >= len(problem.specs):
            raise ProblemError("versus", f"specs[{i}]: index out of range ({len(problem.specs)} specs)")
        if problem.specs[i].kind == "tracking" or problem.specs[i].bound_value() is None:
            raise ProblemError("versus", f"specs[{i}] needs a constant bound (not tracking, not a weight)")
        return problem, i, False
    kind, _, wmax = versus.partition(":")
    if kind not in MAGNITUDE_KINDS:
        raise ProblemError("versus", f"expected specs[i] or KIND[:WMAX] with KIND one of "
                                       f"{', '.join(MAGNITUDE_KINDS)}; got {versus!r}")
    spec: dict = {"kind": kind, "bound": 1.0}
    if wmax:
        try:
            spec["max_frequency"] = float(wmax)
        except ValueError:
            raise ProblemError("versus", f"WMAX must be a frequency in rad/s, got {wmax!r}") from None
    spec["name"] = f"{kind} (w <= {wmax} rad/s)" if wmax else kind
    specs = list(problem.source["specs"]) + [spec]
    return problem.replace("specs", specs), len(specs) - 1, True


def spec_value(problem: Problem, index: int, design: Design) -> tuple[float, bool]:
    """(the certificate's worst value of ``specs[index]``, whether every other spec holds and the loops are stable)."""
    from ..verify.sampled import certify

    report = certify(problem, design)
    others = all(r.ok for j, r in enumerate(report.specs) if j != index)
    return float(report.specs[index].worst), bool(others and report.stable)


def objective_db(design: Design, frequency: float | None, minimize: str) -> float:
    """The front's y value: |G(jW)| in dB for gain_at, k_hf in dB for hf_gain."""
    from .metrics import gain_db

    if frequency is not None:
        return gain_db(design, frequency)
    return float(20 * np.log10(abs(design.controller.gain)))


def epsilons(lo: float, hi: float, n: int) -> tuple[float, ...]:
    if not (lo > 0 and hi > lo and n >= 2):
        raise ProblemError("range", f"need 0 < LO < HI and at least 2 points, got {lo:g}:{hi:g} with {n}")
    return tuple(float(f"{v:.6g}") for v in np.geomspace(lo, hi, n))


def round_down(v: float, digits: int = 6) -> float:
    """``v`` to ``digits`` significant digits, never above ``v`` (a bound that the design at ``v`` just meets)."""
    step = 10.0 ** (math.floor(math.log10(v)) - digits + 1)
    out = float(f"{math.floor(v / step) * step:.{digits}g}")
    return out if out <= v else float(f"{(math.floor(v / step) - 1) * step:.{digits}g}")


def front(rows: Sequence[dict], path: str, label: str, frequency: float | None) -> list[dict]:
    """The rows with a design (proved or verified) as (bound, value, objective in dB, status) points, dominated
    ones marked."""
    col = "gain_hf_db" if frequency is not None else "k_hf_db"
    pts = [{"bound": float(r[path]), "value": float(r[f"worst:{label}"]), "objective_db": float(r[col]),
            "status": r["status"], "row": r} for r in rows if r["status"] in SOLVED]
    for p in pts:
        p["dominated"] = any(q is not p and q["value"] <= p["value"] and q["objective_db"] <= p["objective_db"]
                             and (q["value"] < p["value"] or q["objective_db"] < p["objective_db"]) for q in pts)
    return pts


def plot(problem: Problem, label: str, frequency: float | None, rows: Sequence[dict], path: str,
         anchors: Sequence[Anchor], out: str | Path, unit: str = "") -> Path:
    """The front (filled markers: proved; open: verified), the failed bounds, and the anchor designs on the same axes."""
    from . import plots

    fig, axes = plots.new_figure(1, 1, size=(8.5, 5.8))
    ax = axes[0][0]
    pts = sorted(front(rows, path, label, frequency), key=lambda p: p["value"])
    ax.plot([p["value"] for p in pts], [p["objective_db"] for p in pts], "o-", lw=2, ms=7, color="tab:blue",
            label=f"qftopt, with {label} <= bound ({len(pts)} points)")
    verified = [p for p in pts if p["status"] != "proved"]
    if verified:
        ax.plot([p["value"] for p in verified], [p["objective_db"] for p in verified], "o", ms=9, mfc="white",
                color="tab:blue", label=f"verified, not proved ({len(verified)} points)")
    for p in pts:
        ax.annotate(f"{p['objective_db']:.1f}", (p["value"], p["objective_db"]), textcoords="offset points",
                    xytext=(5, 6), fontsize=8, color="tab:blue")
    bad = [r for r in rows if r["status"] not in SOLVED]
    if bad:
        y0 = min([p["objective_db"] for p in pts] + [a.objective_db for a in anchors], default=0.0)
        ax.plot([float(r[path]) for r in bad], [y0] * len(bad), "x", ms=10, mew=2, color="tab:gray",
                label="bound with no design (" + ", ".join(sorted({r["status"] for r in bad})) + ")")
    markers = iter(("*", "s", "D", "^", "v", "P"))
    colours = iter(("tab:red", "tab:green", "tab:purple", "tab:orange", "tab:brown", "tab:pink"))
    for a in (a for a in anchors if a.reference):
        ax.axvline(a.value, color="0.5", ls=":", lw=1)
    for a in anchors:
        ax.plot([a.value], [a.objective_db], next(markers), ms=14, color=next(colours), linestyle="none",
                label=f"{a.name}: {a.status}{a.note}")
        ax.annotate(f"{a.objective_db:.1f}", (a.value, a.objective_db), textcoords="offset points", xytext=(7, -12),
                    fontsize=8)
    ax.set_xscale("log")
    spec = problem.specs[int(re.search(r"\d+", path).group())]
    ax.set_xlabel(f"worst {SPEC_KINDS[spec.kind]} of {label} over the family{unit}")
    ax.set_ylabel(f"|G(j{frequency:g})| (dB)" if frequency is not None else "k_hf (dB)")
    ax.set_title(f"{problem.name}: epsilon-constraint front (lower left is better)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return plots.save(fig, out)
