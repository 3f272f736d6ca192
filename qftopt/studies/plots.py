"""Figures of a QFT design: templates, bounds with the nominal loop, closed-loop magnitudes.

Figures are :class:`matplotlib.figure.Figure` objects on an Agg canvas, built
without pyplot, so they are independent of any global state and of a display;
the ``plot_*`` functions draw on a given Axes and ``save`` writes a figure. Magnitudes are shown in dB, phases in degrees, frequencies in rad/s.
"""

from __future__ import annotations

import io
import textwrap
import warnings
from collections.abc import Sequence
from pathlib import Path

import control
import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.text import Text

from ..lti.tf import TF
from ..problem.model import SPEC_KINDS
from ..qft import specs as sp
from ..qft.bounds import Bound, Templates, templates
from ..qft.family import PlantFamily

MARKERS = ("o", "s", "^", "D", "v", "P", "X", "<", ">", "h")
BOUND_MAG_GRID = np.arange(-160.0, 200.0, 0.1)  # dB, the grid the bound edges are contoured on
SIDE_DB = 2.5  # dB: a bound's forbidden side is shaded this deep along its edge
MIN_ISLAND_DB = 2.0  # dB: a forbidden island thinner than this is drawn this tall (and the legend says so)
EDGE_DB = 0.5  # dB: see _bound_field
SHADE_DB = 0.01  # tracking figures shade frequencies where a plant leaves [T_L, T_U] by more than this


def db(x):
    """20 log10 |x| (dB), -inf at 0 without a warning."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return 20.0 * np.log10(np.abs(x))


def frequency_colors(n: int):
    """``n`` distinct colours, one per frequency (templates and bounds at the same frequencies share them)."""
    cmap = matplotlib.colormaps["tab10" if n <= 10 else "viridis"]
    return [cmap(i if n <= 10 else i / max(1, n - 1)) for i in range(n)]


def new_figure(rows: int = 1, cols: int = 1, size=(8.0, 6.0)):
    """A figure with a rows x cols grid of axes (array of Axes) on an Agg canvas."""
    fig = Figure(figsize=(size[0] * cols, size[1] * rows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False)
    return fig, axes


def set_title(ax, title: str, width: int = 80) -> None:
    """A title from the axes' left edge, wrapped: a centred long title runs off the figure's left side."""
    ax.set_title("\n".join(textwrap.wrap(title, width)), loc="left")


def save(fig: Figure, path: str | Path, dpi: int = 100) -> Path:
    """Write ``fig``; PNGs are stored with a 256-colour palette (a third of the size, same look)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() != ".png":
        fig.savefig(path, dpi=dpi)
        return path
    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, dpi=dpi, format="png")
    buf.seek(0)
    with Image.open(buf) as img:
        img.convert("RGB").quantize(256, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)
    return path


LABEL_OFFSETS = [(dx * r, dy * r) for r in (14, 28, 44, 64) for dx, dy in
                 ((1, -1), (1, 1), (-1, 1), (-1, -1), (1, 0), (0, 1), (-1, 0), (0, -1))]  # points, nearest first


def place_labels(ax, xy, texts, avoid=None, fontsize: float = 9, **style) -> list:
    """Annotate each point ``xy[i]`` with ``texts[i]`` at the first offset whose text box overlaps neither a
    label placed before nor a point of ``avoid`` ((n, 2) data coordinates) and stays inside the axes.

    Greedy, in the order given; a label that fits nowhere takes the offset where it overlaps least. Call it
    last (after the limits, scales and legend are set): the boxes are measured in display coordinates.
    """
    fig = ax.figure
    fig.draw_without_rendering()  # settle the (constrained) layout: the boxes are measured in display coordinates
    renderer = fig.canvas.get_renderer()
    frame = ax.get_window_extent(renderer)
    pts = ax.transData.transform(np.asarray(avoid, float).reshape(-1, 2)) if avoid is not None else np.zeros((0, 2))
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    placed, out = [], []
    scale = fig.dpi / 72.0
    for (x, y), text in zip(xy, texts):
        best = None
        for dx, dy in LABEL_OFFSETS:
            ann = ax.annotate(text, (x, y), xytext=(dx, dy), textcoords="offset points", fontsize=fontsize,
                              ha="left" if dx > 0 else "right" if dx < 0 else "center",
                              va="bottom" if dy > 0 else "top" if dy < 0 else "center",
                              arrowprops={"arrowstyle": "-", "color": "0.35", "lw": 0.7}, **style)
            ann.set_in_layout(False)
            ann.update_positions(renderer)
            box = Text.get_window_extent(ann, renderer).expanded(1.05, 1.15)  # the text, not its arrow
            inside = (box.x0 >= frame.x0 and box.x1 <= frame.x1 and box.y0 >= frame.y0 and box.y1 <= frame.y1)
            hits = sum(box.overlaps(b) for b in placed) * 100 + int(np.sum(
                (pts[:, 0] > box.x0) & (pts[:, 0] < box.x1) & (pts[:, 1] > box.y0) & (pts[:, 1] < box.y1)))
            cost = hits + (0 if inside else 10_000) + np.hypot(dx, dy) * scale * 1e-3
            if best is None or cost < best[0]:
                if best is not None:
                    best[1].remove()
                best = (cost, ann, box)
            else:
                ann.remove()
            if hits == 0 and inside:
                break
        placed.append(best[2])
        out.append(best[1])
    return out


def nichols_axes(ax, xlim=(-360.0, 0.0), ylim=(-40.0, 40.0), grid: bool = True) -> None:
    """Label ``ax`` as a Nichols chart and draw the closed-loop grid of :func:`control.nichols_grid`."""
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    if grid:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for line in control.nichols_grid(ax=ax, line_style=":")[0]:
                line.set_color("0.75")
        ax.set_xlim(*xlim)
        ax.set_ylim(*ylim)
    ax.set_xlabel("open-loop phase (deg)")
    ax.set_ylabel("open-loop magnitude (dB)")
    span = xlim[1] - xlim[0]
    ax.set_xticks(np.arange(np.ceil(xlim[0] / 45) * 45, xlim[1] + 1, 45 if span <= 400 else 90))


def nichols_curve(L: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(phase in [-360, 0) deg, magnitude dB) of a frequency response, nan-broken where the phase wraps."""
    phase = np.mod(np.degrees(np.unwrap(np.angle(L))), 360.0) - 360.0
    mag = db(L)
    cut = np.nonzero(np.abs(np.diff(phase)) > 180.0)[0] + 1
    return np.insert(phase, cut, np.nan), np.insert(mag, cut, np.nan)


def plot_templates(ax, tpl: Templates, title: str = "Plant templates", family: PlantFamily | None = None) -> None:
    """Every plant of every template: colour per frequency (as the bounds at the same frequencies), marker per
    operating-mode model, the nominal plant starred; each template labelled with its ω where no other label or
    plant is.

    Parameters
    ----------
    family : the family ``tpl`` was made of; when given, the template of a model with one uncertain parameter is
        also drawn as the arc it is between the grid plants (the parameter swept at ARC_POINTS values).
    """
    colors = frequency_colors(tpl.w.size)
    models = np.unique(tpl.model)
    for k in models:
        rows = np.nonzero(tpl.model == k)[0]
        arc = _arc(family, int(k), tpl.w)
        for j, c in enumerate(colors):
            if arc is not None:
                ax.plot(*arc[j], "-", color=c, lw=1.1, alpha=0.7)
            ax.scatter(tpl.phase[rows, j], tpl.mag_db[rows, j], s=16, color=c, marker=MARKERS[k % len(MARKERS)],
                       linewidths=0, alpha=0.85, zorder=3)
    handles = [Line2D([], [], ls="", marker="s", ms=7, color=c, label=f"ω = {wj:g} rad/s") for wj, c in zip(tpl.w, colors)]
    swept = [p.name for p in family.problem.parameters if p.max > p.min] if family is not None else []
    if any(_arc(family, int(k), tpl.w[:1]) is not None for k in models):
        handles.append(Line2D([], [], color="0.35", lw=1.1, label=f"between the grid plants ({', '.join(swept)} swept)"))
    handles += [Line2D([], [], ls="", marker=MARKERS[k % len(MARKERS)], color="0.35",
                       label=f"{tpl.model_names[k]} ({int(np.sum(tpl.model == k))} plants)") for k in models]
    handles += ax.plot(tpl.phase[tpl.nominal], tpl.mag_db[tpl.nominal], "*", ms=13, mfc="k", mec="w", zorder=5,
                       ls="", label=f"nominal plant ({tpl.model_names[tpl.model[tpl.nominal]]})")
    xlim = (np.floor((np.nanmin(tpl.phase) - 15.0) / 45) * 45, np.ceil((np.nanmax(tpl.phase) + 15.0) / 45) * 45)
    finite = tpl.mag_db[np.isfinite(tpl.mag_db)]
    ylim = (finite.min() - 6.0, finite.max() + 8.0)
    nichols_axes(ax, xlim, ylim, grid=True)
    ax.set_xlabel("plant phase ∠P(jω) (deg)")
    ax.set_ylabel("plant magnitude |P(jω)| (dB)")
    ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), framealpha=0.9)
    set_title(ax, title)
    at = [(tpl.phase[tpl.nominal, j], tpl.mag_db[tpl.nominal, j]) for j in range(tpl.w.size)]
    place_labels(ax, at, [f"{wj:g} rad/s" for wj in tpl.w], avoid=np.column_stack([tpl.phase.ravel(),
                 tpl.mag_db.ravel()]), fontweight="bold")


ARC_POINTS = 400  # plants along a one-parameter template's arc


def _arc(family: PlantFamily | None, model: int, w: np.ndarray) -> list | None:
    """Per frequency, (phase, dB) of the model's template over its one uncertain parameter swept densely (the arc
    between the grid plants), nan-broken where the phase jumps; None without a family or for several parameters."""
    if family is None:
        return None
    prob = family.problem
    free = [p for p in prob.parameters if p.name in prob.plants[model].parameters and p.max > p.min]
    if len(free) != 1:
        return None
    p = free[0]
    sweep = np.geomspace(p.min, p.max, ARC_POINTS) if p.spacing == "log" else np.linspace(p.min, p.max, ARC_POINTS)
    nominal = family.nominal_rows[model]
    values = {name: np.r_[v[nominal], np.full(ARC_POINTS, v[nominal])] for name, v in family.values.items()}
    values[p.name][1:] = sweep
    dense = PlantFamily(prob, np.full(ARC_POINTS + 1, model), values, 0)
    tpl = templates(dense, w)
    out = []
    for j in range(w.size):
        ph, mag = tpl.phase[1:, j], tpl.mag_db[1:, j]
        cut = np.nonzero(np.abs(np.diff(ph)) > 90.0)[0] + 1
        out.append((np.insert(ph, cut, np.nan), np.insert(mag, cut, np.nan)))
    return out


def _bound_field(bound: Bound, y: np.ndarray) -> np.ndarray:
    """Signed distance (dB) to the nearest edge, positive inside a forbidden interval; (n_phase, n_y).

    For drawing: an island thinner than MIN_ISLAND_DB is widened to it about its centre (else it is a dot), and
    the field is clipped below at -EDGE_DB, so that between two phase samples an edge is interpolated where it
    moves by less than about 2 EDGE_DB and steps half-way where it jumps (a bound is known at its phases only).
    """
    lo, hi = bound.lower, bound.upper
    with np.errstate(invalid="ignore"):
        thin = np.isfinite(lo) & np.isfinite(hi) & (hi - lo < MIN_ISLAND_DB)
    mid = 0.5 * (lo + hi)
    lo = np.where(thin, mid - 0.5 * MIN_ISLAND_DB, lo)[:, None, :]
    hi = np.where(thin, mid + 0.5 * MIN_ISLAND_DB, hi)[:, None, :]
    yy = y[None, :, None]
    with np.errstate(invalid="ignore"):
        d = np.minimum(yy - lo, hi - yy)
    d = np.where(np.isnan(d), -np.inf, d).max(axis=-1)
    return np.clip(d, -EDGE_DB, 50.0)


def plot_bounds(ax, bounds: Sequence[Bound], loop: tuple[np.ndarray, np.ndarray] | None = None,
                title: str = "QFT bounds", ylim: tuple[float, float] | None = None,
                loop_label: str = "nominal loop L0(jω)", legend: bool = True) -> list:
    """Bounds (colour per frequency) with the nominal loop and the critical point.

    Each bound is drawn as its edge, with the forbidden side shaded SIDE_DB deep: an open bound is a curve that L0
    must stay above (or below), a closed bound a ring that it must stay out of.

    Parameters
    ----------
    bounds : one :class:`Bound` per frequency.
    loop : (w, L0(jw)) on a dense grid, or None; L0(jw_k) at every bound frequency is marked.

    Returns
    -------
    The legend handles (for a shared figure legend when ``legend`` is False).
    """
    colors = frequency_colors(len(bounds))
    y = BOUND_MAG_GRID
    finite = np.concatenate([np.r_[b.lower[np.isfinite(b.lower)], b.upper[np.isfinite(b.upper)]] for b in bounds])
    handles = []
    with np.errstate(invalid="ignore"):
        thin = sum(int(np.sum(np.isfinite(b.lower) & np.isfinite(b.upper) & (b.upper - b.lower < MIN_ISLAND_DB)))
                   for b in bounds)
    for b, c in zip(bounds, colors):
        if not b.is_empty:
            field = _bound_field(b, y)
            if np.nanmax(field) > 0 > np.nanmin(field):
                ax.contourf(b.phase, y, field.T, levels=[0.0, SIDE_DB], colors=[c], alpha=0.22)
                ax.contour(b.phase, y, field.T, levels=[0.0], colors=[c], linewidths=1.6)
        handles.append(Patch(facecolor=matplotlib.colors.to_rgba(c, 0.22), edgecolor=c, lw=1.6,
                             label=f"B(ω = {b.w:g} rad/s)"))
    if loop is not None:
        w, L0 = loop
        ax.plot(*nichols_curve(L0), "k-", lw=1.4, zorder=4)
        handles.append(Line2D([], [], color="k", lw=1.4, label=loop_label))
        at = np.abs(np.log(w)[None, :] - np.log([b.w for b in bounds])[:, None]).argmin(axis=1)
        ph, mag = np.mod(np.degrees(np.unwrap(np.angle(L0))), 360.0) - 360.0, db(L0)
        for c, i in zip(colors, at):
            ax.plot(ph[i], mag[i], "o", ms=7, mfc=c, mec="k", zorder=6)
        handles.append(Line2D([], [], ls="", marker="o", mfc="w", mec="k", label="L0(jω) at the bound's ω"))
        finite = np.concatenate([finite, mag[at][np.isfinite(mag[at])]])
    if thin:
        handles.append(Patch(facecolor="0.8", edgecolor="0.4", label=f"islands thinner than {MIN_ISLAND_DB:g} dB "
                             f"({thin} phase samples) drawn {MIN_ISLAND_DB:g} dB tall"))
    ax.plot(-180.0, 0.0, "r+", ms=14, mew=2.5, zorder=7)
    handles.append(Line2D([], [], ls="", marker="+", color="r", ms=12, mew=2.5, label="critical point (-180°, 0 dB)"))
    if ylim is None:
        lo = np.min(finite) if finite.size else -40.0
        hi = np.max(finite) if finite.size else 40.0
        ylim = (max(-120.0, min(lo, -20.0) - 8.0), min(140.0, max(hi, 20.0) + 8.0))
    nichols_axes(ax, (-360.0, 0.0), ylim)
    if legend:
        ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), framealpha=0.9)
    set_title(ax, title)
    return handles


def _lines(ax, w, mags_db, color="0.55", lw=0.5, alpha=0.35):
    segs = np.stack([np.broadcast_to(w, mags_db.shape), mags_db], axis=-1)
    ax.add_collection(LineCollection(list(segs), colors=color, linewidths=lw, alpha=alpha))


def _freq_axes(ax, w, ylabel: str, title: str, ylim=None) -> None:
    ax.set_xscale("log")
    ax.set_xlim(w[0], w[-1])
    if ylim is not None:
        ax.set_ylim(*ylim)
    ax.grid(True, which="both", color="0.9")
    ax.set_xlabel("frequency ω (rad/s)")
    ax.set_ylabel(ylabel)
    set_title(ax, title)


def plot_tracking(ax, w, T: np.ndarray, upper: np.ndarray, lower: np.ndarray, title: str) -> None:
    """|T(jw)| of every plant (rows of ``T``) between the tracking models |T_U| and |T_L|."""
    mags = db(T)
    _lines(ax, w, mags, color="tab:blue", alpha=0.25)
    ax.plot(w, db(upper), "r--", lw=2.0, label="upper model |T_U|")
    ax.plot(w, db(lower), "m-.", lw=2.0, label="lower model |T_L|")
    inside = (mags <= db(upper) + SHADE_DB) & (mags >= db(lower) - SHADE_DB)
    out = ~inside.all(axis=0)
    if out.any():
        ax.fill_between(w, -1e3, 1e3, where=out, color="r", alpha=0.07, step="mid",
                        label=f"some plant outside by > {SHADE_DB:g} dB")
    ax.plot([], [], color="tab:blue", lw=1, label=f"|T(jω)| of the {T.shape[0]} plants")
    lo = max(np.nanmin(db(lower)), np.nanmin(mags), -80.0)
    _freq_axes(ax, w, "closed-loop magnitude |T| (dB)", title, (lo - 5.0, max(5.0, np.nanmax(mags) + 3.0)))
    ax.legend(fontsize=8, loc="lower left", framealpha=0.9)


def closed_loop_values(kind: str, family: PlantFamily, controller: TF, prefilter: TF, w: np.ndarray,
                       rows: np.ndarray | None = None) -> np.ndarray:
    """The spec's closed-loop function for every plant row, (n_rows, n_freq) complex."""
    prob = family.problem
    H = prob.sensor_response(w)
    with np.errstate(all="ignore"):
        loop = sp.Loop(P=family.response(w, "tf", rows), G=controller.freqresp(w), F=prefilter.freqresp(w), H=H,
                       Pd=family.response(w, "disturbance", rows) if kind == "disturbance" else None)
        return sp.closed_loop(kind, loop)


def plot_spec(ax, spec, family: PlantFamily, controller: TF, prefilter: TF, w: np.ndarray, worst=None) -> None:
    """One spec's closed-loop function over the family against its bound; ``worst`` = (w, |f|, text) is marked."""
    prob = family.problem
    f = closed_loop_values(spec.kind, family, controller, prefilter, w)
    mags = db(f)
    on = sp.applies(spec, w)
    if spec.kind == "tracking":
        up, lo = sp.tracking_bounds(spec, w, prob.constants)
        _lines(ax, w, mags, color="tab:blue", alpha=0.2)
        ax.plot(w[on], db(up[on]), "r--", lw=2, label="bound |T_U|")
        ax.plot(w[on], db(lo[on]), "m-.", lw=2, label="bound |T_L|")
        ylim = (max(-80.0, np.nanmin(db(lo[on])) - 5.0), max(5.0, np.nanmax(mags) + 3.0))
    else:
        _lines(ax, w, mags, color="tab:blue", alpha=0.2)
        bnd = sp.bound_magnitude(spec, w, prob.constants) * np.ones_like(w)
        ax.plot(w, np.nanmax(mags, axis=0), color="navy", lw=1.5, label="worst over the family")
        ax.plot(w[on], db(bnd[on]), "r--", lw=2, label=f"bound {db(bnd[on][0]):.2f} dB" if spec.bound_value()
                else "bound |W(jω)|")
        top = max(np.nanmax(db(bnd[on])), np.nanmax(mags))
        ylim = (max(top - 80.0, np.nanpercentile(mags, 1) - 5.0), top + 6.0)
    ax.plot([], [], color="tab:blue", lw=1, label=f"|f(jω)| of the {f.shape[0]} plants")
    if worst is not None:
        ww, val, text, ok = worst
        ax.plot(ww, db(val), "*", ms=16, mfc="gold" if ok else "red", mec="k", zorder=6, label=text)
    label = sp_label(spec.kind)
    _freq_axes(ax, w, f"{label} (dB)", f"{spec.label}: {label}", ylim)
    ax.legend(fontsize=8, loc="lower left" if spec.kind in ("tracking", "stability") else "best", framealpha=0.9)


def sp_label(kind: str) -> str:
    return SPEC_KINDS[kind]
