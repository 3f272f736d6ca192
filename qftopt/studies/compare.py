"""Two designs side by side on the same check family: the sampled check and the metrics of each (``qftopt compare``).

The status is the sampled check's ("verified" or "violated"): ``qftopt check`` proves a design.

Where every plant model has a disturbance path, the comparison also shows what each design pays for its other
figures: the worst |P_d/(1+L)| over the family in the band below crossover (up to the lower of the two designs'
lowest gain-crossover frequencies, so both are read on the same band), where the loop gain rejects the disturbance;
where the problem has a step spec, the certificate's envelope check of each design (and
:func:`qftopt.studies.figures.step_envelopes` draws the step responses in their envelope).
"""

from __future__ import annotations

import numpy as np

from ..lti.design import Design
from ..problem.model import Problem
from ..qft import family as fam
from ..qft import specs as sp
from .metrics import design_metrics

ROWS = 64  # plants per block of the disturbance scan


def compare(problem: Problem, designs: list[Design]) -> dict:
    """Certificate and metrics of each design on the same check family and grid."""
    from ..verify.sampled import certify

    family = fam.build(problem, problem.grid.check_parameter_points)
    out = []
    for d in designs:
        report = certify(problem, d, family=family)
        out.append({"name": d.name, "controller": d.controller.describe(), "prefilter": d.prefilter.describe(),
                    "status": report.status, "stable": report.stable,
                    "max_closed_loop_real_part": report.max_closed_loop_real_part,
                    "specs": [{"name": r.name, "kind": r.kind, "worst": r.worst, "bound": r.bound,
                               "margin_db": r.margin_db, "ok": r.ok} for r in report.specs],
                    "step": [{k: c[k] for k in ("name", "ok", "n_plants", "plants_within", "overshoot", "settling_time",
                                                "worst_excursion")} for c in report.time_domain],
                    **design_metrics(problem, d, family, problem.grid.check)})
    if all(m.disturbance is not None for m in problem.plants):
        top = min(d["crossover_range"][0] for d in out)
        for d, design in zip(out, designs):
            d["disturbance_below_crossover"] = disturbance_peak(family, design, top)
    return {"problem": problem.name, "designs": out}


def disturbance_peak(family: fam.PlantFamily, design: Design, top: float) -> dict:
    """The worst |P_d/(1+L)| over ``family`` at the check frequencies up to ``top`` rad/s.

    Returns
    -------
    dict
        ``{"band": top, "worst", "plant", "parameters", "frequency"}`` (worst in the units of P_d: output per
        disturbance input).
    """
    problem = family.problem
    w = np.asarray(problem.grid.check, dtype=float)
    w = w[w <= top]
    if not (np.isfinite(top) and w.size):
        return {"band": float(top), "worst": float("nan"), "plant": "", "parameters": {}, "frequency": float("nan")}
    G, F, H = design.controller.freqresp(w), design.prefilter.freqresp(w), problem.sensor_response(w)
    best = (-np.inf, 0, 0)
    for start in range(0, family.size, ROWS):
        rows = np.arange(start, min(family.size, start + ROWS))
        loop = sp.Loop(P=family.response(w, "tf", rows), G=G, F=F, H=H, Pd=family.response(w, "disturbance", rows))
        with np.errstate(all="ignore"):
            mag = np.abs(sp.closed_loop("disturbance", loop))
        i, j = np.unravel_index(np.nanargmax(mag), mag.shape)
        if mag[i, j] > best[0]:
            best = (float(mag[i, j]), int(rows[i]), int(j))
    value, row, j = best
    return {"band": float(top), "worst": value, "plant": family.model_name(row), "parameters": family.parameters_of(row),
            "frequency": float(w[j])}


def _spec_cell(s: dict) -> str:
    worst = f"{s['worst']:+.3g} dB" if s["kind"] == "tracking" else f"{s['worst']:.4g}"
    return f"{worst} / {s['bound']:.3g}, margin {s['margin_db']:+.2f} dB" + ("" if s["ok"] else " VIOLATED")


def _step_cell(c: dict) -> str:
    return (f"{c['plants_within']}/{c['n_plants']} plants inside, overshoot {c['overshoot']:.3g} %, settled "
            f"{c['settling_time']:.3g} s" + ("" if c["ok"] else " VIOLATED"))


def format_comparison(cmp: dict) -> str:
    a, b = cmp["designs"]
    rows = [("", a["name"], b["name"])]
    rows.append(("G(s)", a["controller"], b["controller"]))
    rows.append(("F(s)", a["prefilter"], b["prefilter"]))
    for sa, sb in zip(a["specs"], b["specs"]):
        rows.append((sa["name"], _spec_cell(sa), _spec_cell(sb)))
    rows.append(("k_hf (dB, rel. degree)", f"{a['k_hf_db']:.2f} (r={a['relative_degree']})",
                 f"{b['k_hf_db']:.2f} (r={b['relative_degree']})"))
    for f in a["gain_db"]:
        rows.append((f"|G(j{f})| dB", f"{a['gain_db'][f]:.2f}", f"{b['gain_db'][f]:.2f}"))
    rows.append(("gain crossover (rad/s)", "{:.3g} - {:.3g}".format(*a["crossover_range"]),
                 "{:.3g} - {:.3g}".format(*b["crossover_range"])))
    rows.append(("peak |G H/(1+L)| dB", f"{a['noise_peak_db']:.2f}", f"{b['noise_peak_db']:.2f}"))
    for ca, cb in zip(a["step"], b["step"]):
        rows.append((f"{ca['name']}: step envelope", _step_cell(ca), _step_cell(cb)))
    if "disturbance_below_crossover" in a:
        da, db = a["disturbance_below_crossover"], b["disturbance_below_crossover"]
        rows.append((f"worst |Pd/(1+L)|, w <= {da['band']:.3g} rad/s", *(
            f"{d['worst']:.4g} ({d['plant']} at {d['frequency']:.3g} rad/s)" + (
                f", {d['worst'] / o['worst']:.2f}x the other's" if d["worst"] > o["worst"] else "")
            for d, o in ((da, db), (db, da)))))
    rows.append(("closed loops", "stable" if a["stable"] else "UNSTABLE", "stable" if b["stable"] else "UNSTABLE"))
    rows.append(("status (sampled check)", a["status"], b["status"]))
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows)
