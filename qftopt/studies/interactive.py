"""Interactive loop shaping and specification as plain callbacks (``notebooks/05_interactive.ipynb``).

:class:`Shaper` (the *Shape* panel) computes once per problem what does not depend on the controller: the QFT
bounds at the figure frequencies and the plant responses of the family's vertices (every parameter at its
minimum or maximum, and each model's nominal point) on the check grid. A move of the structure's own
parameters (Bode gain, corner frequencies, dampings, as :class:`qftopt.synth.structure.Layout` names them)
gives a design; :meth:`Shaper.evaluate` certifies it over the vertices with the certificate's own code
(:func:`qftopt.verify.sampled.certify`: grid scan, refinement between grid frequencies and closed-loop poles, on
the stored responses, without the box search) and :meth:`Shaper.render` redraws its nominal loop on the
Nichols chart of the bounds. The full certificate, the interval proof and the NLP polish run on request.

The *Specify* panel's callbacks are in :mod:`qftopt.studies.specify`.

No widget is imported here; :mod:`qftopt.studies.panels` builds the ipywidgets panels on these callbacks.
"""

from __future__ import annotations

import io
import math
import re
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from ..lti.design import Design
from ..problem.model import Problem
from ..qft import bounds as qft
from ..qft import dense
from ..qft import family as fam
from ..synth.structure import Layout
from ..verify.sampled import Report, certify

SPAN = 30.0  # a corner-frequency slider spans the current value times / divided by this (inside the search box)
GAIN_SPAN = 100.0  # the Bode-gain slider's span, times / divided by
LOOP_POINTS = 800  # frequencies of the drawn nominal loop


def vertices(problem: Problem) -> fam.PlantFamily:
    """Each model's nominal plant and every corner of its parameter box (:func:`qftopt.qft.family.build` at 2)."""
    return fam.build(problem, 2)


def vertex_report(problem: Problem, design: Design, store: dense.Responses | None = None) -> Report:
    """The certificate of ``design`` over the vertex family on the check grid, without the box search."""
    family = vertices(problem) if store is None else store.family
    return certify(problem, design, family=family, box=False, store=store)


@dataclass(frozen=True)
class Slider:
    """One structure variable in engineering units: ``value`` in [lo, hi], on a log scale when ``log``."""

    name: str  # the Layout's variable name, e.g. "G.zero[0]"
    label: str
    value: float
    lo: float
    hi: float
    log: bool


@dataclass
class Snapshot:
    """One evaluated design: its vertex certificate, its nominal loop and where L0(jw_k) meets the bounds."""

    design: Design
    report: Report  # over the vertex family (``report.n_plants`` plants), no box search
    w: np.ndarray  # (LOOP_POINTS,) rad/s
    L0: np.ndarray  # (LOOP_POINTS,) complex, G P0 H
    bound_w: np.ndarray  # (n_bound_freq,) rad/s, the bounds' frequencies
    at_bounds: np.ndarray  # (n_bound_freq,) complex, L0 at the bound frequencies
    allowed: np.ndarray  # (n_bound_freq,) bool, L0(jw_k) outside the forbidden region of B(w_k)
    seconds: float

    def lines(self) -> list[str]:
        """The per-spec margins and the vertices' closed-loop stability as text."""
        r = self.report
        out = []
        for s in r.specs:
            where = f"{s.at['plant']} at {s.at['frequency']:.4g} rad/s"
            value = f"{s.worst:+.4g} dB excess" if s.kind == "tracking" else f"{s.worst:.4g} / {s.bound:.4g}"
            out.append(f"{s.name}: {value}, margin {s.margin_db:+.2f} dB, {'ok' if s.ok else 'VIOLATED'} ({where})")
        state = "stable" if r.stable else f"{r.unstable_plants} UNSTABLE"
        out.append(f"closed loops of the {r.n_plants} vertex plants: {state} (max Re p = "
                   f"{r.max_closed_loop_real_part:.4g})")
        inside = [f"{abs(w):g}" for w, ok in zip(self.bound_w, self.allowed) if not ok]
        out.append("L0(jw) outside every bound" if not inside else f"L0(jw) inside the bound at {', '.join(inside)} rad/s")
        return out


class Shaper:
    """The Shape panel's state: bounds and vertex responses of ``problem``, computed once.

    Parameters
    ----------
    problem : the problem.
    design : the starting design (default: the problem's ``[reference]``); its structure must be the problem's.
    frequencies : rad/s of the bounds (default: :func:`qftopt.studies.figures.figure_frequencies`).
    phase_step : degrees of the bounds' phase grid.
    progress : ``callable(str)`` for the one-time computation, or None.
    """

    def __init__(self, problem: Problem, design: Design | None = None, frequencies=None,
                 phase_step: float = qft.DEFAULT_PHASE_STEP, progress: Callable[[str], None] | None = None):
        from ..lti.design import reference
        from .figures import figure_frequencies

        say = progress or (lambda msg: None)
        t0 = time.perf_counter()
        self.problem = problem
        self.layout = Layout.of(problem.controller, problem.prefilter)
        self.design = design or reference(problem)
        self.x = self.vector(self.design)
        w = figure_frequencies(problem, None) if frequencies is None else np.asarray(frequencies, float)
        family = fam.build(problem)
        say(f"bounds of {family.size} plants at {w.size} frequencies")
        self.bounds = qft.compute_bounds(problem, family, w, phase_step=phase_step)
        self.family = vertices(problem)
        say(f"responses of the {self.family.size} vertex plants at {len(problem.grid.check)} check frequencies")
        self.store = dense.Responses.of(self.family, np.asarray(problem.grid.check, dtype=float))
        self.w = np.geomspace(w.min() / 10, w.max() * 10, LOOP_POINTS)
        self._p0h = (_nominal_response(family, self.w, family.nominal) * problem.sensor_response(self.w))
        self._p0h_k = (_nominal_response(family, self.bounds.w, family.nominal) * problem.sensor_response(self.bounds.w))
        self._figure = None
        self.setup_seconds = time.perf_counter() - t0

    def vector(self, design: Design) -> np.ndarray:
        """The Layout vector of ``design`` (ProblemError if its structure is not the problem's)."""
        return np.concatenate([self.layout.controller.from_tf(design.controller, "controller"),
                               self.layout.prefilter.from_tf(design.prefilter, "prefilter")])

    def sliders(self, x: np.ndarray | None = None) -> list[Slider]:
        """One slider per structure variable, centred on ``x`` (default: the current design)."""
        x = self.x if x is None else x
        lo, hi = self.layout.bounds()
        out = []
        for i, (name, v) in enumerate(zip(self.layout.names(), self.layout.natural(x))):
            if name.endswith("damping"):
                out.append(Slider(name, _label(name), v, float(lo[i]), float(hi[i]), False))
                continue
            span = GAIN_SPAN if name.endswith("log_gain") else SPAN
            out.append(Slider(name, _label(name), v, max(float(np.exp(lo[i])), v / span),
                              min(float(np.exp(hi[i])), v * span), True))
        return out

    def design_at(self, values: Mapping[str, float]) -> Design:
        """The design with the variables ``values`` (name -> engineering units); the others as now."""
        x = self.x.copy()
        names = self.layout.names()
        for name, v in values.items():
            i = names.index(name)
            x[i] = float(v) if name.endswith("damping") else math.log(float(v))
        x = self.layout.clip(x)
        self.x = x
        self.design = Design(self.layout.controller.to_tf(x), self.layout.prefilter.to_tf(x), name="shaped")
        return self.design

    def evaluate(self, design: Design | None = None) -> Snapshot:
        """The vertex certificate and the nominal loop of ``design`` (default: the current one)."""
        t0 = time.perf_counter()
        design = design or self.design
        report = vertex_report(self.problem, design, self.store)
        L0 = design.controller.freqresp(self.w) * self._p0h
        Lk = design.controller.freqresp(self.bounds.w) * self._p0h_k
        ph = np.degrees(np.angle(Lk))
        with np.errstate(divide="ignore"):
            mag = 20 * np.log10(np.abs(Lk))
        allowed = np.array([bool(b.allows(p, m)) for b, p, m in zip(self.bounds.combined, ph, mag)])
        return Snapshot(design, report, self.w, L0, self.bounds.w, Lk, allowed, time.perf_counter() - t0)

    def render(self, snap: Snapshot, dpi: int = 80) -> bytes:
        """The Nichols chart of the bounds with ``snap``'s nominal loop, as PNG bytes.

        The bounds are drawn once; a call redraws only the loop and its markers over the stored background.
        """
        from PIL import Image

        from . import plots

        if self._figure is None:
            self._figure = _chart(self.problem, self.bounds, dpi)
        fig, ax, line, marks, bg = self._figure
        line.set_data(*plots.nichols_curve(snap.L0))
        ph = np.mod(np.degrees(np.angle(snap.at_bounds)), 360.0) - 360.0
        marks.set_offsets(np.column_stack([ph, plots.db(snap.at_bounds)]))
        marks.set_edgecolors(["k" if ok else "r" for ok in snap.allowed])
        marks.set_linewidths([0.8 if ok else 2.5 for ok in snap.allowed])
        marks.set_sizes([55 if ok else 140 for ok in snap.allowed])
        canvas = fig.canvas
        if bg is None:
            canvas.draw()
            bg = canvas.copy_from_bbox(fig.bbox)
            self._figure = (fig, ax, line, marks, bg)
        canvas.restore_region(bg)
        ax.draw_artist(line)
        ax.draw_artist(marks)
        buf = io.BytesIO()
        Image.frombuffer("RGBA", canvas.get_width_height(), canvas.buffer_rgba()).convert("RGB").save(
            buf, format="png", compress_level=1)
        return buf.getvalue()

    def check(self, design: Design | None = None) -> Report:
        """The full sampled certificate (``qftopt check``): check family, box search, poles, and for a tracking spec
        in spread mode the note of the controller's dense spread."""
        from ..synth.solve import spread_note

        design = design or self.design
        report = certify(self.problem, design)
        if any(s.mode == "spread" for s in self.problem.specs):
            family = fam.build(self.problem, self.problem.grid.check_parameter_points)
            spread_note(self.problem, design, dense.Responses.of(family, self.problem.grid.check), report)
        return report

    def prove(self, design: Design | None = None, time_limit: float = 60.0):
        """The interval proof (``qftopt check --rigorous``) within ``time_limit`` seconds."""
        from ..verify import rigorous

        return rigorous.prove(self.problem, design or self.design, time_limit)

    def polish(self, design: Design | None = None, progress=None, jobs: int = 1):
        """One NLP start from ``design`` (``qftopt.solve(problem, starts=1, initial=design)``); a certified result
        becomes the current design."""
        from ..synth import solve

        sol = solve(self.problem, starts=1, jobs=jobs, initial=design or self.design, progress=progress)
        if sol.ok:
            self.design, self.x = sol.design, self.vector(sol.design)
        return sol


def _nominal_response(family: fam.PlantFamily, w: np.ndarray, row: int) -> np.ndarray:
    """P(jw) of one row of ``family``, (n_freq,)."""
    return family.response(w, rows=np.array([row]))[0]


def _label(name: str) -> str:
    block, _, var = name.partition(".")
    m = re.fullmatch(r"(\w+)\[(\d+)\](?:\.(\w+))?", var)
    if var == "log_gain":
        return f"{block}: Bode gain"
    kind, j, part = m.group(1).replace("_", " "), int(m.group(2)) + 1, m.group(3)
    unit = "" if part == "damping" else " (rad/s)"
    return f"{block}: {kind} {j}{' ' + part if part else ''}{unit}"


def _chart(problem: Problem, bounds: qft.BoundSet, dpi: int):
    """The static Nichols chart and the loop's (animated) artists; the background is taken on first draw."""
    from . import plots

    fig, axes = plots.new_figure(size=(8.5, 7.5))
    fig.set_dpi(dpi)
    ax = axes[0, 0]
    handles = plots.plot_bounds(ax, bounds.combined, None, title=f"{problem.name}: bounds and the nominal loop",
                                legend=False)
    (line,) = ax.plot([], [], "k-", lw=1.6, animated=True)
    n = len(bounds.combined)
    marks = ax.scatter(np.full(n, np.nan), np.full(n, np.nan), s=55, c=plots.frequency_colors(n), zorder=6,
                       animated=True)
    from matplotlib.lines import Line2D

    handles += [Line2D([], [], color="k", lw=1.6, label="nominal loop L0 = G P0 H"),
                Line2D([], [], ls="", marker="o", mfc="w", mec="r", mew=2.5, label="L0(jω_k) inside B(ω_k)")]
    ax.legend(handles=handles, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3, framealpha=0.9)
    return fig, ax, line, marks, None
