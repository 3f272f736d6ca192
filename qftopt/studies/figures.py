"""The QFT figures of a design (``qftopt plot``): plant templates, the bounds with the nominal loop, the
closed-loop tracking magnitudes and every spec's closed-loop function against its bound; with ``paper``, the
reproductions of the founding paper's Figs. 6-8. :mod:`qftopt.studies.plots` (matplotlib) and the certifier are
imported by the functions that draw.
"""

from __future__ import annotations

import numpy as np

from ..errors import ProblemError
from ..lti.design import Design
from ..lti.tf import TF
from ..problem import expr as ex
from ..problem.model import Problem
from ..qft import bounds as qft
from ..qft import family as fam
from ..qft import sampling as sm
from ..qft import specs as sp

FIGURE_FREQUENCIES = (0.5, 1, 2, 5, 10, 20, 50, 100)  # rad/s, when the problem has more than 10
# The paper's loop-shaping sequence (Fig. 7 a-c) and prefilter sequence (Fig. 8 a-b); the last panel is the design.
PAPER_CONTROLLERS = (("G(s) = 1", "1"), ("G(s) = 1/s", "1/s"), ("G(s) = 200/s", "200/s"))
PAPER_PREFILTERS = (("F(s) = 1", "1"), ("F(s) = 1/((s/2+1)(s/3+1))", "1/((s/2 + 1)*(s/3 + 1))"))


def figure_frequencies(problem: Problem, text: str | None) -> np.ndarray:
    """The frequencies of the templates and bounds: ``text`` (comma-separated rad/s), or the design grid or a
    subset of it."""
    if text:
        try:
            w = np.array([float(t) for t in text.split(",") if t.strip()])
        except ValueError:
            raise ProblemError("frequencies", f"expected comma-separated numbers, got {text!r}") from None
        if w.size == 0 or not np.all(np.isfinite(w) & (w > 0)):
            raise ProblemError("frequencies", "frequencies must be positive numbers")
        return np.unique(w)
    design = np.asarray(problem.grid.design)
    if design.size <= 10:
        return design
    inside = [f for f in FIGURE_FREQUENCIES if design[0] <= f <= design[-1]]
    return np.asarray(inside) if len(inside) >= 3 else design[np.linspace(0, design.size - 1, 8).astype(int)]


def closed_loop_frequencies(problem: Problem, worst: tuple[float, ...] = ()) -> np.ndarray:
    """400 log points over the design grid (extended to the ``worst`` points), cut two decades above
    the frequency where the lower tracking model has fallen by 40 dB (the rest is roll-off)."""
    worst = tuple(worst) or (float(np.sqrt(min(problem.grid.design) * max(problem.grid.design))),)
    lo = min(min(problem.grid.design), *worst) / (1.5 if min(worst) < min(problem.grid.design) else 1.0)
    hi = max(max(problem.grid.design), *worst)
    w = np.geomspace(lo, hi, 400)
    for spec in problem.specs:
        if spec.kind == "tracking":
            low = sp.tracking_bounds(spec, w, problem.constants)[1]
            below = np.nonzero(low < 0.01 * low[0])[0]
            if below.size:
                hi = min(hi, max(100 * w[below[0]], max(worst) * 1.5))
    if problem.sampling is not None:  # a sampled loop is checked, and drawn, up to its Nyquist frequency
        hi = min(hi, problem.sampling.nyquist)
    return np.geomspace(lo, hi, 400)


def _tf(problem: Problem, text: str, name: str) -> TF:
    return TF.from_expr(ex.parse(text, name, frozenset(problem.constants)), dict(problem.constants))


def _nominal_loop(problem, family, controller: TF, w):
    """The nominal loop as it runs (the sampled controller, its hold and delay, up to the Nyquist frequency)."""
    if problem.sampling is not None:
        w = w[w <= problem.sampling.nyquist]
        controller = sm.Running(controller, problem.controller.sampling)
    H = problem.sensor_response(w)
    P0 = family.response(w, rows=np.array([family.nominal]))[0]
    return w, controller.freqresp(w) * P0 * H


def _worst(spec, result, family, design) -> tuple[float, float, str, bool]:
    """(w, |f|, label) of the certifier's worst point, evaluated on the named plant."""
    from . import plots

    at = result.at
    rows = np.nonzero([family.model_name(r) == at["plant"] and all(
        np.isclose(v, family.values[k][r], rtol=1e-9) for k, v in at["parameters"].items())
        for r in range(family.size)])[0]
    row = rows[:1] if rows.size else np.array([family.nominal])
    w = np.array([at["frequency"]])
    val = abs(plots.closed_loop_values(spec.kind, family, design.controller, design.prefilter, w, row)[0, 0])
    status = "ok" if result.ok else "VIOLATED"
    what = f"{result.worst:+.3g} dB excess" if spec.kind == "tracking" else f"{result.worst:.4g} / {result.bound:.4g}"
    return float(w[0]), float(val), f"worst: {what} ({status}), {at['plant']} at {w[0]:.3g} rad/s", result.ok


def _describe(tf: TF) -> str:
    return tf.describe().removeprefix("1 ")


def _grid_of(n: int):
    from . import plots

    fig, axes = plots.new_figure((n + 1) // 2, min(n, 2), size=(7.5, 5.5))
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    return fig, list(axes.flat)[:n]


def build_figures(problem: Problem, design: Design, w: np.ndarray, paper: bool = False,
                  phase_step: float = qft.DEFAULT_PHASE_STEP, progress=None) -> tuple[dict, qft.BoundSet]:
    """All figures, name -> Figure, and the bounds they show (with their computation time); ``progress(str)``."""
    from ..verify.sampled import certify
    from . import plots

    progress = progress or (lambda msg: None)
    family = fam.build(problem)
    figs = {}
    g_run, f_run = sm.blocks(problem, design)
    progress(f"{family.size} plants, {w.size} frequencies: templates")
    fig, ax = plots.new_figure(size=(10, 7))
    plots.plot_templates(ax[0, 0], qft.templates(family, w), f"{problem.name}: plant templates at {w.size} "
                         f"frequencies" + (" (paper Fig. 6)" if paper else ""), family=family)
    figs["fig6_templates" if paper else "templates"] = fig

    progress(f"bounds at {w.size} frequencies, phase step {phase_step:g} deg")
    bounds = qft.compute_bounds(problem, family, w, phase_step=phase_step, progress=lambda m: progress(f"  {m}"))
    dense = np.geomspace(w[0] / 10, w[-1] * 10, 1500)
    if paper:
        panels = [(label, _tf(problem, text, "controller")) for label, text in PAPER_CONTROLLERS]
        panels.append((f"G(s) = {_describe(design.controller)} ({design.name})", design.controller))
        fig, axes = plots.new_figure(2, 2, size=(8.0, 6.0))
        for ax, letter, (label, g) in zip(axes.flat, "abcd", panels):
            handles = plots.plot_bounds(ax, bounds.combined, _nominal_loop(problem, family, g, dense),
                                        title=f"({letter}) {label}", loop_label="L0(jω) = G P0 H", legend=False)
        fig.legend(handles=handles, loc="outside lower center", ncol=min(6, len(handles)), fontsize=10)
        fig.suptitle(f"{problem.name}: QFT bounds B(ω) and nominal loop (paper Fig. 7)", fontsize=14)
        figs["fig7_bounds"] = fig
    else:
        loop = _nominal_loop(problem, family, design.controller, dense)
        fig, ax = plots.new_figure(size=(10, 7))
        plots.plot_bounds(ax[0, 0], bounds.combined, loop,
                          title=f"{problem.name}: intersected bounds and the nominal loop of {design.name}")
        figs["bounds"] = fig
        fig, axes = _grid_of(len(problem.specs))
        for ax, spec in zip(axes, problem.specs):
            plots.plot_bounds(ax, bounds.by_spec[spec.label], loop, title=f"bounds of {spec.label}")
        figs["bounds_by_spec"] = fig

    tracking = [s for s in problem.specs if s.kind == "tracking"]
    if tracking:
        progress("closed-loop tracking magnitudes")
        spec = tracking[0]
        wt = closed_loop_frequencies(problem)
        wt = wt[(wt >= spec.min_frequency) & (wt <= spec.max_frequency)] if sp.applies(spec, wt).sum() > 1 else wt
        up, lo = sp.tracking_bounds(spec, wt, problem.constants)
        prefilters = [(label, _tf(problem, text, "prefilter")) for label, text in PAPER_PREFILTERS] if paper else []
        prefilters.append((f"F(s) = {_describe(design.prefilter)} ({design.name})", design.prefilter))
        fig, axes = plots.new_figure(1, len(prefilters), size=(6.5, 5.5))
        for ax, letter, (label, f) in zip(axes.flat, "abc", prefilters):
            T = plots.closed_loop_values("tracking", family, g_run, sm.Running(f, problem.prefilter.sampling), wt)
            plots.plot_tracking(ax, wt, T, up, lo, f"({letter}) {label}" if paper else f"{problem.name}: |T| with {label}")
        if paper:
            fig.suptitle(f"{problem.name}: closed-loop frequency responses with G of {design.name} (paper Fig. 8)",
                         fontsize=14)
        figs["fig8_tracking" if paper else "tracking"] = fig

    progress("certifying the design for the worst points")
    check = fam.build(problem, problem.grid.check_parameter_points)
    report = certify(problem, design, family=check)
    ws = closed_loop_frequencies(problem, tuple(r.at["frequency"] for r in report.specs))
    fig, axes = _grid_of(len(problem.specs))
    for ax, spec, result in zip(axes, problem.specs, report.specs):
        plots.plot_spec(ax, spec, family, g_run, f_run, ws, _worst(spec, result, check, design))
    fig.suptitle(f"{problem.name}: closed-loop spec functions of {design.name} over {family.size} plants "
                 f"(worst points over {check.size})", fontsize=14)
    figs["spec_functions"] = fig
    return figs, bounds


STEP_SAMPLES = 1500  # time samples of a step-envelope figure, up to STEP_SPAN settling times
STEP_SPAN = 3.0


def step_envelopes(problem: Problem, designs: list[Design], family: fam.PlantFamily | None = None):
    """Step responses of F G P/(1 + G P H) over ``family`` (default: the design family) inside the envelope of each
    step spec, one panel per design and spec, each titled with the time inside the envelope (the worst plant's
    fraction of the samples, and the mean over the plants). None when the problem has no step spec or samples its
    controller (the certificate checks a sampled loop at its instants; this figure is of continuous loops)."""
    from ..qft import envelopes as env
    from . import plots

    specs = [s for s in problem.specs if s.step is not None]
    if not specs or problem.sampling is not None:
        return None
    family = family or fam.build(problem)
    fig, axes = plots.new_figure(len(specs), len(designs), size=(6.5, 4.5))
    for i, spec in enumerate(specs):
        t = np.linspace(0.0, STEP_SPAN * spec.step.settling_time, STEP_SAMPLES)
        lo, hi = spec.step.envelope(t)
        for ax, design in zip(axes[i], designs):
            y = env.family_steps(family, design, t)
            inside = (y >= lo[None] - 1e-6) & (y <= hi[None] + 1e-6)
            frac = inside.mean(axis=1)
            ax.plot(t, y.T, color="tab:blue", lw=0.5, alpha=0.3)
            ax.fill_between(t, np.where(np.isfinite(lo), lo, -1.0), hi, color="tab:green", alpha=0.12,
                            label="envelope (overshoot, rise, settling band)")
            ax.plot(t, hi, "r--", lw=1.2)
            ax.plot(t, np.where(np.isfinite(lo), lo, np.nan), "r--", lw=1.2)
            ax.plot([], [], color="tab:blue", label=f"y(t) of the {family.size} plants")
            ax.set_xlim(0, t[-1])
            ax.set_ylim(min(-0.05, np.nanmin(y) - 0.05), max(1.2, 1 + spec.step.overshoot / 100 + 0.1, np.nanmax(y) + 0.05))
            ax.set_xlabel("time (s)")
            ax.set_ylabel("unit step response (1)")
            ax.set_title(f"{design.name}: {spec.label}\ninside the envelope {100 * frac.min():.1f} % of the time "
                         f"(worst plant), {100 * frac.mean():.1f} % (mean)", fontsize=10)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8, loc="lower right")
    return fig
