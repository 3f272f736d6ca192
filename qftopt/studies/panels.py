"""The ipywidgets panels of ``notebooks/05_interactive.ipynb`` over the callbacks of :mod:`qftopt.studies.interactive`
and :mod:`qftopt.studies.specify`.

ipywidgets (the ``notebook`` extra) is imported by the functions that build a panel, never by ``import qftopt``.
A panel's widgets are returned in a dict as well, so that a script or a headless run moves a slider
(``panel["sliders"][name].value = v``) or clicks a button (``panel["buttons"]["check"].click()``) and reads
the result (``panel["state"]``).
"""

from __future__ import annotations

import html
import io
from collections.abc import Sequence

import numpy as np

from .interactive import Shaper, Slider
from .specify import Field, Specifier

WIDTH = "520px"


def png(fig, dpi: int = 80) -> bytes:
    """A matplotlib figure as PNG bytes."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def _slider(widgets, s: Slider | Field):
    common = {"description": s.label, "continuous_update": False, "readout_format": ".4g",
              "style": {"description_width": "initial"}, "layout": widgets.Layout(width=WIDTH)}
    if s.log:
        lo, hi = np.log10(s.lo), np.log10(s.hi)
        return widgets.FloatLogSlider(value=s.value, base=10, min=lo, max=hi, step=(hi - lo) / 400, **common)
    return widgets.FloatSlider(value=s.value, min=s.lo, max=s.hi, step=(s.hi - s.lo) / 400, **common)


def _table(lines: Sequence[str]) -> str:
    rows = "".join(f"<li style='color:{'#b00' if 'VIOLATED' in ln or 'UNSTABLE' in ln or 'inside' in ln else '#000'}'>"
                   f"{html.escape(ln)}</li>" for ln in lines)
    return f"<ul style='font-family:monospace;font-size:12px'>{rows}</ul>"


def shape_panel(shaper: Shaper, prove_seconds: float = 30.0) -> dict:
    """Sliders of the structure's parameters, the Nichols chart, the vertex margins and the buttons Check, Prove
    and Polish. Returns ``{"widget", "sliders", "buttons", "output", "state"}``; ``state["snapshot"]`` is the
    last :class:`qftopt.studies.interactive.Snapshot`, ``state["report"]``/``["proof"]``/``["polish"]`` the last
    results of the buttons."""
    import ipywidgets as widgets

    sliders = {s.name: _slider(widgets, s) for s in shaper.sliders()}
    image = widgets.Image(format="png")
    margins = widgets.HTML()
    output = widgets.Output()
    state: dict = {"busy": False}

    def redraw(change=None):
        if state["busy"]:
            return
        shaper.design_at({name: w.value for name, w in sliders.items()})
        snap = shaper.evaluate()
        image.value = shaper.render(snap)
        margins.value = _table([f"G(s) = {snap.design.controller.describe()}",
                                f"F(s) = {snap.design.prefilter.describe()}", *snap.lines(),
                                f"evaluated in {snap.seconds:.2f} s"])
        state["snapshot"] = snap

    def on_check(_):
        from .reports import format_report

        with output:
            report = shaper.check()
            state["report"] = report
            print(format_report(report, "the sampled certificate (qftopt check)"))

    def on_prove(_):
        from ..verify.rigorous import format_rigorous

        with output:
            proof = shaper.prove(time_limit=prove_seconds)
            state["proof"] = proof
            print(format_rigorous(proof, f"the interval proof ({prove_seconds:g} s)"))

    def on_polish(_):
        with output:
            sol = shaper.polish(progress=print)
            state["polish"] = sol
            print(f"polish: {sol.status}" + ("" if sol.ok else f"; binding {sol.binding}"))
            if sol.ok:
                state["busy"] = True
                for s in shaper.sliders():
                    w = sliders[s.name]
                    if s.log:
                        w.min, w.max = min(w.min, np.log10(s.value)), max(w.max, np.log10(s.value))
                    w.value = s.value
                state["busy"] = False
                redraw()

    buttons = {"check": widgets.Button(description="Check (sampled)"), "prove": widgets.Button(description="Prove"),
               "polish": widgets.Button(description="Polish (NLP)")}
    for name, fn in (("check", on_check), ("prove", on_prove), ("polish", on_polish)):
        buttons[name].on_click(fn)
    for w in sliders.values():
        w.observe(redraw, names="value")
    redraw()
    controls = widgets.VBox([widgets.HTML("<b>controller</b>"), *[w for n, w in sliders.items() if n.startswith("G.")],
                             widgets.HTML("<b>prefilter</b>"), *[w for n, w in sliders.items() if n.startswith("F.")],
                             widgets.HBox(list(buttons.values())), margins])
    box = widgets.VBox([widgets.HBox([image, controls]), output])
    return {"widget": box, "sliders": sliders, "buttons": buttons, "output": output, "state": state}


def specify_panel(specifier: Specifier, paths: Sequence[str] | None = None) -> dict:
    """Sliders of problem fields (``paths``, default every one of :func:`qftopt.studies.specify.fields`), the
    button Solve and the trade-off plane. Returns ``{"widget", "sliders", "buttons", "output", "state"}``;
    ``state["outcome"]`` is the last :class:`qftopt.studies.specify.Outcome`."""
    import ipywidgets as widgets

    offered = {f.path: f for f in specifier.fields()}
    chosen = [offered[p] for p in paths] if paths is not None else list(offered.values())
    sliders = {f.path: _slider(widgets, f) for f in chosen}
    image = widgets.Image(format="png", value=png(specifier.figure()))
    output = widgets.Output()
    state: dict = {}

    def changed() -> dict:
        return {f.path: f.toml(sliders[f.path].value) for f in chosen
                if not np.isclose(sliders[f.path].value, f.value, rtol=1e-9, atol=0.0)}

    def on_solve(_):
        with output:
            fields = changed()
            start = specifier.nearest(fields)
            print(f"solving {fields or 'the file'} from the stored design {start.label if start else 'none'!r}")
            outcome = specifier.solve(fields, progress=print)
            state["outcome"] = outcome
            where = (f": worst {specifier.versus} {outcome.stored.point[0]:.4g}, objective "
                     f"{outcome.stored.point[1]:.2f} dB" if outcome.stored else f"; binding {outcome.binding}")
            print(f"{outcome.status} in {outcome.seconds:.0f} s{where}")
            image.value = png(specifier.figure(outcome.stored))

    button = widgets.Button(description="Solve")
    button.on_click(on_solve)
    box = widgets.VBox([widgets.HBox([image, widgets.VBox([*sliders.values(), button])]), output])
    return {"widget": box, "sliders": sliders, "buttons": {"solve": button}, "output": output, "state": state}
