"""The *Specify* panel's callbacks (``notebooks/05_interactive.ipynb``): problem fields as sliders, a solve from the
nearest stored design, and the trade-off plane.

:class:`Specifier` changes problem fields (constant spec bounds, ``max_hf_gain``, a first-order sensor's time
constant, parameter ranges) through :meth:`qftopt.problem.model.Problem.replace_fields`, solves from the nearest
stored design and places each design on the trade-off plane: its objective against the worst of one closed-loop
function over the vertices of its own problem variant (``versus``, as ``qftopt pareto --versus`` writes it), by
the vertex check of :mod:`qftopt.studies.interactive`. No widget is imported here (:mod:`qftopt.studies.panels`).
"""

from __future__ import annotations

import json
import math
import re
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ProblemError
from ..lti.design import Design
from ..problem import paths
from ..problem.model import Problem
from ..qft import dense
from ..synth.structure import Layout
from .interactive import vertex_report, vertices


@dataclass(frozen=True)
class Field:
    """A problem field as a slider: ``value`` in [lo, hi]; its TOML value is the number, or ``template`` with it."""

    path: str
    label: str
    value: float
    lo: float
    hi: float
    log: bool = True
    template: str | None = None

    def toml(self, v: float):
        return self.template.format(f"{v:.6g}") if self.template else float(v)


LAG = re.compile(r"\s*1\s*/\s*\(\s*([0-9.eE+-]+)\s*\*\s*s\s*\+\s*1\s*\)\s*")


def fields(problem: Problem) -> list[Field]:
    """The fields a Specify panel offers: constant spec bounds, ``max_hf_gain``, a first-order sensor's time
    constant and the parameter ranges."""
    out = []
    for i, s in enumerate(problem.specs):
        b = s.bound_value()
        if b is not None:
            out.append(Field(f"specs[{i}].bound", f"{s.label}: bound", b, b / 2, 2 * b))
    for block, st in (("controller", problem.controller), ("prefilter", problem.prefilter)):
        if st.max_hf_gain is not None:
            v = st.max_hf_gain
            out.append(Field(f"{block}.max_hf_gain", f"[{block}] max_hf_gain", v, v / 10, 10 * v))
    m = LAG.fullmatch(str(problem.source.get("sensor", {}).get("tf", "")))
    if m:
        tau = float(m.group(1))
        out.append(Field("sensor.tf", "sensor lag H = 1/(T s + 1): T (s)", tau, tau / 10, 10 * tau,
                         template="1/({}*s + 1)"))
    for p in problem.parameters:
        if p.max > p.min:
            log = p.spacing == "log"
            out.append(Field(f"parameters.{p.name}.max", f"{p.name}: max", p.max, p.min + 1e-3 * (p.max - p.min),
                             4 * p.max, log))
            out.append(Field(f"parameters.{p.name}.min", f"{p.name}: min", p.min, p.min / 4 if p.min > 0 else
                             p.min - (p.max - p.min), p.max - 1e-3 * (p.max - p.min), log and p.min > 0))
    return out


@dataclass
class Stored:
    """A certified design and the fields of the problem variant it was solved for."""

    label: str
    fields: dict
    design: Design
    kind: str = "variant"  # "variant" (the fields change the base problem), "front" or "new"
    point: tuple[float, float] | None = None  # (versus value, objective dB) once placed


def stored_designs(folder: str | Path) -> list[Stored]:
    """The certified designs of a folder of stored variants (JSON with ``fields``, as
    :mod:`qftopt.studies.variants` writes) and front points (``front_*.json``, with ``path`` and ``eps``)."""
    from ..lti import design as dz

    out = []
    for f in sorted(Path(folder).glob("*.json")):
        data = json.loads(f.read_text(encoding="utf-8"))
        if "controller" not in data:  # a variant the solve returned no design for
            continue
        if "fields" in data:
            label = ", ".join(f"{k} = {v}" for k, v in data["fields"].items()) or "the file"
            out.append(Stored(label, dict(data["fields"]), dz.load(f)))
        elif "eps" in data:
            out.append(Stored(f"front: {data['path']} = {data['eps']:.3g}", {data["path"]: data["eps"]}, dz.load(f),
                              "front"))
    return out


def _distance(problem: Problem, a: Mapping, b: Mapping) -> float:
    """Sum over the fields either changes of |log(a/b)| (1 for values that are not both positive numbers)."""
    total = 0.0
    for path in set(a) | set(b):
        base = _get(problem, path)
        va, vb = a.get(path, base), b.get(path, base)
        m = [LAG.fullmatch(v) if isinstance(v, str) else None for v in (va, vb)]
        va, vb = (float(mm.group(1)) if mm else v for mm, v in zip(m, (va, vb)))
        if isinstance(va, (int, float)) and isinstance(vb, (int, float)) and va > 0 and vb > 0:
            total += abs(math.log(va / vb))
        else:
            total += 0.0 if va == vb else 1.0
    return total


def _get(problem: Problem, path: str):
    try:
        return paths.get_path(problem.source, path)
    except ProblemError:  # a field the file does not set (e.g. a removed max_hf_gain)
        return None


@dataclass
class Outcome:
    """What a Solve did: the status, the fields, the start it warm-started from, the new point (if certified)."""

    status: str
    fields: dict
    start: str
    stored: Stored | None
    binding: list = field(default_factory=list)
    seconds: float = 0.0


class Specifier:
    """The Specify panel's state: the base problem, the stored designs and the trade-off plane's axes.

    Parameters
    ----------
    problem : the base problem.
    stored : certified designs to warm-start from and to draw (:func:`stored_designs`); solves add to them.
    versus : the plane's x axis, ``KIND:WMAX`` or ``specs[i]`` (as ``qftopt pareto --versus``); default
        ``disturbance:W`` with W ten times the lowest design frequency when the problem has disturbance paths,
        else ``sensitivity``.
    """

    def __init__(self, problem: Problem, stored: Sequence[Stored] = (), versus: str | None = None):
        from .pareto import versus_problem

        self.problem = problem
        self.stored = list(stored)
        if versus is None:
            has_pd = all(m.disturbance is not None for m in problem.plants)
            versus = f"disturbance:{10 * min(problem.grid.design):g}" if has_pd else "sensitivity"
        self.versus = versus
        self.index = versus_problem(problem, versus)[1]
        self._stores: dict[str, tuple[Problem, dense.Responses]] = {}

    def fields(self) -> list[Field]:
        return fields(self.problem)

    def variant(self, fields: Mapping) -> Problem:
        return self.problem.replace_fields(dict(fields)) if fields else self.problem

    def nearest(self, fields: Mapping) -> Stored | None:
        """The stored variant (or new point) whose fields are nearest to ``fields``, with the problem's structure."""
        layout = Layout.of(self.problem.controller, self.problem.prefilter)
        best, key = None, math.inf
        for s in self.stored:
            if s.kind == "front":
                continue
            try:
                layout.controller.from_tf(s.design.controller, "controller")
                layout.prefilter.from_tf(s.design.prefilter, "prefilter")
            except ProblemError:  # another structure: not a start of this problem's NLP
                continue
            d = _distance(self.problem, fields, s.fields)
            if d < key:
                best, key = s, d
        return best

    def place(self, s: Stored) -> tuple[float, float]:
        """(worst of ``versus`` over the vertices of ``s``'s problem variant, objective dB) of a stored design."""
        from .pareto import objective_db, versus_problem

        if s.point is None:
            base = self.problem if s.kind == "front" else self.variant(s.fields)
            k = json.dumps(s.fields if s.kind != "front" else {}, sort_keys=True, default=str)
            if k not in self._stores:
                aug = versus_problem(base, self.versus)[0]
                fam_v = vertices(aug)
                self._stores[k] = (aug, dense.Responses.of(fam_v, np.asarray(aug.grid.check, float)))
            aug, store = self._stores[k]
            report = vertex_report(aug, s.design, store)
            obj = self.problem.objective
            freq = obj.frequency if obj.minimize == "gain_at" else None
            s.point = (float(report.specs[self.index].worst), objective_db(s.design, freq, obj.minimize))
        return s.point

    def solve(self, fields: Mapping, progress=None, jobs: int = 1) -> Outcome:
        """Solve the variant ``fields`` (path -> TOML value) with one NLP start from the nearest stored design."""
        from ..synth import solve

        t0 = time.perf_counter()
        problem = self.variant(fields)
        start = self.nearest(fields)
        sol = solve(problem, starts=1, jobs=jobs, initial=None if start is None else start.design, progress=progress)
        new = None
        if sol.ok:
            label = ", ".join(f"{k} = {v}" for k, v in fields.items()) or "the file"
            new = Stored(label, dict(fields), sol.design, "new")
            self.stored.append(new)
            self.place(new)
        return Outcome(sol.status, dict(fields), "none (the global stage)" if start is None else start.label, new,
                       sol.binding, time.perf_counter() - t0)

    def figure(self, highlight: Stored | None = None):
        """The trade-off plane: the stored front, the stored variants and the new points."""
        from . import plots
        from .pareto import versus_problem

        aug, k, _ = versus_problem(self.problem, self.versus)
        fig, axes = plots.new_figure(size=(9.0, 5.5))
        ax = axes[0, 0]
        kinds = {"front": ("o-", "tab:blue", "stored front"), "variant": ("s", "0.45", "stored variants"),
                 "new": ("*", "tab:red", "solved here")}
        texts, xy = [], []
        for kind, (style, colour, label) in kinds.items():
            pts = sorted((self.place(s), s) for s in self.stored if s.kind == kind)
            if pts:
                ax.plot([p[0][0] for p in pts], [p[0][1] for p in pts], style, color=colour, ms=11 if kind == "new"
                        else 7, label=f"{label} ({len(pts)})")
                if kind != "front":
                    texts += [s.label for _, s in pts]
                    xy += [p for p, _ in pts]
        if highlight is not None and highlight.point is not None:
            ax.plot(*highlight.point, "o", ms=18, mfc="none", mec="tab:red", mew=2, label="the last solve")
        obj = self.problem.objective
        ax.set_xscale("log")
        ax.set_xlabel(f"worst {aug.specs[k].label} over the vertex plants")
        ax.set_ylabel(f"|G(j{obj.frequency:g})| (dB)" if obj.minimize == "gain_at" else "k_hf = lim s^r G(s) (dB)")
        ax.set_title(f"{self.problem.name}: proved and verified designs on the trade-off plane (lower left is better)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
        ax.margins(0.25, 0.1)
        plots.place_labels(ax, xy, texts, avoid=[p for line in ax.get_lines() for p in line.get_xydata()], fontsize=8)
        return fig
