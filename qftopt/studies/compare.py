"""Two designs side by side on the same check family: the sampled check and the metrics of each (``qftopt compare``).

The status is the sampled check's ("verified" or "violated"): ``qftopt check`` proves a design.
"""

from __future__ import annotations

from ..lti.design import Design
from ..problem.model import Problem
from ..qft import family as fam
from .metrics import design_metrics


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
                    **design_metrics(problem, d, family, problem.grid.check)})
    return {"problem": problem.name, "designs": out}


def _spec_cell(s: dict) -> str:
    worst = f"{s['worst']:+.3g} dB" if s["kind"] == "tracking" else f"{s['worst']:.4g}"
    return f"{worst} / {s['bound']:.3g}, margin {s['margin_db']:+.2f} dB" + ("" if s["ok"] else " VIOLATED")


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
    rows.append(("closed loops", "stable" if a["stable"] else "UNSTABLE", "stable" if b["stable"] else "UNSTABLE"))
    rows.append(("status (sampled check)", a["status"], b["status"]))
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows)
