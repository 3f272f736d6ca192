"""Text and JSON rendering of certification reports."""

from __future__ import annotations

import json
import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the certifier imports scipy.optimize; rendering a report does not need it
    from ..verify.sampled import Report


def _fmt(x: float) -> str:
    return "inf" if math.isinf(x) else f"{x:.4g}"


def _where(at: dict) -> str:
    params = ", ".join(f"{k}={v:.3g}" for k, v in at["parameters"].items())
    return f"{at['plant']} at {at['frequency']:.4g} rad/s ({params})"


def format_report(report: Report, title: str = "") -> str:
    """A readable table: one row per spec, then the closed-loop stability line."""
    lines = [title] if title else []
    sl = report.sampled_loop
    extra = f" {'continuous':>10}" if sl else ""
    lines.append(f"{'spec':<22} {'worst':>10} {'bound':>8} {'margin dB':>10}{extra}  {'':<8} where")
    for k, r in enumerate(report.specs):
        status = "ok" if r.ok else "VIOLATED"
        worst = f"{r.worst:+.3g} dB" if r.kind == "tracking" else _fmt(r.worst)
        cont = f" {sl['specs'][k]['continuous_margin_db']:>10.3f}" if sl else ""
        lines.append(f"{r.name:<22} {worst:>10} {_fmt(r.bound):>8} {r.margin_db:>10.3f}{cont}  {status:<8} "
                     f"{_where(r.at)}")
    if sl:
        warp = "no prewarp" if sl["prewarp"] is None else f"prewarped at {sl['prewarp']:g} rad/s"
        costs = ", ".join(f"{s['name']} {s['cost_db']:+.3g} dB" for s in sl["specs"])
        lines.append(f"sampled loop: T = {sl['sample_time']:g} s (Tustin, {warp}; zero-order hold and one sample of "
                     f"delay), checked up to pi/T = {sl['nyquist']:.4g} rad/s; margin dB column: the sampled loop, "
                     f"continuous: the same design run continuously (on the check grid); sampling costs {costs}; "
                     f"continuous loop's largest pole real part {sl['continuous_max_real_part']:.4g}")
        lines.extend(f"note: {n}" for n in sl["notes"])
    lines.extend(_step_lines(report))
    stab = "all stable" if report.stable else f"{report.unstable_plants} UNSTABLE"
    maxre = report.max_closed_loop_real_part
    how = "argument principle" if math.isnan(maxre) else f"largest real part {maxre:.4g}"
    lines.append(f"closed loops: {stab} ({how}) "
                 f"over {report.n_plants} plants x {report.n_frequencies} frequencies, {report.seconds:.2f} s")
    lines.extend(line for line in [_box_and_poles(report)] if line)
    lines.extend(f"note: {n}" for n in report.notes)
    failed = [r.name for r in report.binding()] + [f"{c['name']} (step envelope)" for c in report.time_domain
                                                    if not c["ok"]]
    lines.append("CERTIFIED" if report.ok else "NOT CERTIFIED: " + ", ".join(failed) +
                 ("" if report.stable else " (unstable closed loop)"))
    return "\n".join(lines)


def _step_lines(report: Report) -> list[str]:
    """Per step spec: the T_U and T_L it was turned into, and the time-domain check of the envelope."""
    out = []
    for c in report.time_domain:
        params = ", ".join(f"{k}={v:.3g}" for k, v in c["worst_parameters"].items())
        verdict = "all inside" if c["ok"] else "OUTSIDE"
        out += [f"{c['name']}: T_U = {c['upper']}; T_L = {c['lower']}",
                (f"{c['name']}: step envelope {verdict}: {c['plants_within']}/{c['n_plants']} plants inside over "
                f"{c['span']:.4g} s ({c['samples']} samples); worst excursion {c['worst_excursion']:+.3g} of the step "
                f"at t = {c['worst_time']:.4g} s, {c['worst_plant']} ({params}); largest overshoot "
                f"{c['overshoot']:.3g} %, latest settling {c['settling_time']:.4g} s")]
        if c["note"]:
            out.append(f"{c['name']}: {c['note']}")
    return out


def _box_and_poles(report: Report) -> str:
    """One line: the box search (which specs it found worse than the grid, in dB) and the slowest closed-loop pole."""
    parts = []
    if report.box is not None:
        b = report.box
        worse = [f"{r.name} {_db_above(r):+.2g} dB" for r in report.specs
                 if r.box_worst is not None and _db_above(r) > 1e-9]
        parts.append(f"box search: {b['searches']} local searches, poles of {b['plants']} more plants, "
                     f"{b['seconds']:.2f} s; worse than the grid: {', '.join(worse) or 'none'}")
    p = report.slowest_pole
    if p is not None and not math.isnan(p["real"]):
        params = ", ".join(f"{k}={v:.3g}" for k, v in p["parameters"].items())
        parts.append(f"slowest pole {p['real']:.4g} +/- {p['imag']:.4g}j at {p['plant']} ({params}), "
                     f"stable means <= {-report.min_decay:.3g}")
    return "; ".join(parts)


def _db_above(r) -> float:
    """How far the box's worst lies above the grid's, in dB (tracking worsts are dB already)."""
    if r.kind == "tracking":
        return r.box_worst - r.grid_worst
    return 20 * math.log10(r.box_worst / r.grid_worst) if r.box_worst > 0 and r.grid_worst > 0 else 0.0


def dumps(obj) -> str:
    return json.dumps(obj, indent=2, default=lambda o: float(o) if hasattr(o, "__float__") else str(o))
