"""Text and JSON rendering of certification reports."""

from __future__ import annotations

import json
import math
from typing import TYPE_CHECKING

from ..verify.verdict import PROVED, VIOLATED, unresolved

if TYPE_CHECKING:  # the certifier imports scipy.optimize; rendering a report does not need it
    from ..verify.sampled import Report


def _fmt(x: float) -> str:
    return "inf" if math.isinf(x) else f"{x:.4g}"


def _where(at: dict) -> str:
    params = ", ".join(f"{k}={v:.3g}" for k, v in at["parameters"].items())
    return f"{at['plant']} at {at['frequency']:.4g} rad/s ({params})"


def format_report(report: Report, title: str = "") -> str:
    """A readable table: one row per spec, the closed-loop stability line, the proof, then the status line
    (:func:`summary`)."""
    lines = [title] if title else []
    sl = report.sampled_loop
    extra = f" {'continuous':>10}" if sl else ""
    lines.append(f"{'spec':<22} {'worst':>10} {'bound':>8} {'margin dB':>10}{extra}  {'status':<20} where")
    for k, r in enumerate(report.specs):
        status = "VIOLATED" if not r.ok else r.status if r.proof != "unresolved" else f"verified, {_left(r.left)}"
        worst = f"{r.worst:+.3g} dB" if r.kind == "tracking" else _fmt(r.worst)
        cont = f" {sl['specs'][k]['continuous_margin_db']:>10.3f}" if sl else ""
        lines.append(f"{r.name:<22} {worst:>10} {_fmt(r.bound):>8} {r.margin_db:>10.3f}{cont}  {status:<20} "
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
    lines.extend(line for line in [_proof(report)] if line)
    lines.extend(f"note: {n}" for n in report.notes)
    lines.append(summary(report))
    return "\n".join(lines)


def _left(fraction: float | None) -> str:
    """The proof's unresolved fraction of box x band, for a table cell."""
    return "proof open" if not fraction else f"{100 * fraction:.3g} % open"


def _left_text(fraction: float) -> str:
    """The proof's unresolved fraction in words (0: boxes are left only outside the check grid's frequencies)."""
    return f"{100 * fraction:.3g} % of box x band left" if fraction else "boxes left outside the check band only"


def _proof(report: Report) -> str:
    """One line: the interval proof's outcome per spec and for stability, its boxes and time."""
    p = report.proof
    if p is None:
        return ""
    parts = [f"{o['name']} {o['status']}" + (f" ({_left_text(o['left'])})" if o["status"] == "unresolved" else "")
             for o in [*p["specs"], p["stability"]]]
    boxes = sum(o["boxes"] for o in [*p["specs"], p["stability"]])
    return f"interval proof: {', '.join(parts)}; {boxes} boxes, {p['seconds']:.1f} s of {p['time_limit']:.3g} s"


def summary(report: Report) -> str:
    """One line: the status and what it rests on."""
    status = report.status
    if status == PROVED:
        p = report.proof
        return f"PROVED: every spec and closed-loop stability over the whole box and band (interval proof, {p['seconds']:.1f} s)"
    if status == VIOLATED:
        bad = [r.name for r in report.binding()] + ([] if report.stable else ["closed-loop stability"])
        bad += [f"{c['name']} (step envelope)" for c in report.time_domain if not c["ok"]]
        if not report.prefilter_stable:
            bad.append("prefilter stability")
        if not report.hf_gain_ok:
            bad.append("max_hf_gain")
        return "VIOLATED: " + ", ".join(dict.fromkeys(bad))
    steps = "; the step envelopes are checked on samples of time" if report.time_domain else ""
    if report.proof is None:
        return f"VERIFIED (dense grid and box search); the interval proof did not run{steps}"
    if report.proof["ok"]:
        return f"VERIFIED (dense grid and box search); the interval proof closed every spec{steps}"
    left = "; ".join(f"{name} {_left_text(f)}" + ("" if why == "time limit reached" else f" ({why})")
                     for name, f, why in unresolved(report))
    return (f"VERIFIED (dense grid and box search); not proved (interval proof, {report.proof['seconds']:.0f} s of "
            f"{report.proof['time_limit']:.3g} s): {left or 'the proof did not close'}{steps}")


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
