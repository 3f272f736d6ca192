"""Figures render, are non-trivial, and every visible axes has labels with units, a title and a legend."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.collections import LineCollection

from qftopt import cli
from qftopt.lti import design as dz
from qftopt.problem import loader as pb
from qftopt.studies import plots
from qftopt.studies.figures import build_figures

ROOT = Path(__file__).resolve().parents[1]
EX2 = str(ROOT / "problems" / "qft_toolbox_ex2.toml")
PUMP = str(ROOT / "problems" / "pump_actuator.toml")


@pytest.fixture(scope="module")
def ex2_figures():
    problem = pb.load(EX2)
    figs, bounds = build_figures(problem, dz.resolve(problem, "reference"), np.array([1.0, 10.0, 100.0]),
                                          paper=False, progress=lambda m: None)
    return problem, figs, bounds


def blank_png_size(path: Path, tmp: Path) -> int:
    """Bytes of an empty figure with the pixel size of the PNG at ``path`` (a baseline for "non-trivial")."""
    from PIL import Image

    with Image.open(path) as img:
        w, h = img.size
    fig, _ = plots.new_figure(size=(w / 100, h / 100))
    return plots.save(fig, tmp / "blank.png", dpi=100).stat().st_size


def check_axes(fig) -> None:
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert axes
    has_fig_legend = bool(fig.legends)
    for ax in axes:
        assert ax.get_title() or ax.get_title(loc="left"), "every panel has a title"
        xl, yl = ax.get_xlabel(), ax.get_ylabel()
        assert "(" in xl and ")" in xl and "(" in yl and ")" in yl, f"labels carry units: {xl!r}, {yl!r}"
        assert any(unit in xl for unit in ("deg", "rad/s")), xl
        assert "dB" in yl, yl
        assert ax.get_legend() is not None or has_fig_legend, f"{ax.get_title()} has a legend"
        legend = ax.get_legend() or fig.legends[0]
        assert len(legend.get_texts()) >= 2


def test_every_figure_is_labelled(ex2_figures):
    _, figs, _ = ex2_figures
    assert set(figs) == {"templates", "bounds", "bounds_by_spec", "tracking", "spec_functions"}
    for fig in figs.values():
        check_axes(fig)


def test_templates_show_every_plant_and_the_nominal(ex2_figures):
    _, figs, _ = ex2_figures
    ax = figs["templates"].axes[0]
    n_plants = 7 * 7  # parameter_points = 7 for k and a
    offsets = sum(len(c.get_offsets()) for c in ax.collections if hasattr(c, "get_offsets"))
    assert offsets >= 3 * n_plants  # every plant at each of the 3 frequencies
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("nominal" in t for t in labels) and any(t.startswith("P ") for t in labels)


def test_bounds_figure_marks_the_critical_point_and_the_loop(ex2_figures):
    _, figs, bounds = ex2_figures
    ax = figs["bounds"].axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("critical point" in t for t in labels)
    assert sum(t.startswith("B(ω") for t in labels) == bounds.w.size
    assert ax.get_xlim() == (-360.0, 0.0)
    xy = [ln.get_xydata() for ln in ax.get_lines()]
    assert any(np.allclose(d, [[-180.0, 0.0]]) for d in xy if len(d) == 1)


def test_spec_functions_mark_the_certifiers_worst_point(ex2_figures):
    problem, figs, _ = ex2_figures
    fig = figs["spec_functions"]
    assert len([ax for ax in fig.axes if ax.get_visible()]) == len(problem.specs)
    for ax in fig.axes[: len(problem.specs)]:
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        assert any(t.startswith("worst:") for t in labels)
        assert any(isinstance(c, LineCollection) and len(c.get_segments()) == 49 for c in ax.collections)


def test_files_written_and_non_trivial(ex2_figures, tmp_path):
    _, figs, _ = ex2_figures
    for name, fig in figs.items():
        for fmt in ("png", "svg"):
            path = plots.save(fig, tmp_path / f"{name}.{fmt}")
            assert path.stat().st_size > (20_000 if fmt == "svg" else 2 * blank_png_size(path, tmp_path)), path


def test_cli_writes_the_paper_figures_for_the_founding_problem(tmp_path, capsys):
    code = cli.main(["plot", PUMP, "--design", "reference", "--paper", "--out", str(tmp_path),
                     "--frequencies", "2", "--dpi", "60"])
    assert code == 0
    out = capsys.readouterr()
    names = {"fig6_templates", "fig7_bounds", "fig8_tracking", "spec_functions"}
    for name in names:
        path = tmp_path / f"{name}.png"
        assert path.exists() and path.stat().st_size > 2 * blank_png_size(path, tmp_path)
        assert str(path) in out.out
    assert "bounds:" in out.out and "1948 plants" in out.out
    assert "qftopt plot:" in out.err  # progress lines


@pytest.mark.parametrize("argv, field", [
    (["--frequencies", "1,x"], "--frequencies"),
    (["--frequencies", "-1"], "--frequencies"),
    (["--phase-step", "7"], "--phase-step"),
    (["--design", "no_such_design.json"], "no_such_design.json"),
])
def test_bad_input_is_one_line_and_exit_2(argv, field, tmp_path, capsys):
    assert cli.main(["plot", EX2, "--out", str(tmp_path), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0]


SERVO = str(ROOT / "problems" / "two_mass_servo.toml")


@pytest.fixture(scope="module")
def servo_figures():
    problem = pb.load(SERVO)
    w = np.array([10.0, 50.0, 100.0, 140.0, 180.0, 300.0, 600.0])
    figs, _ = build_figures(problem, dz.resolve(problem, "reference"), w, paper=False, progress=lambda m: None)
    return figs


def test_templates_are_coloured_as_the_bounds_and_their_labels_do_not_collide(servo_figures):
    from matplotlib.colors import to_hex

    tpl, bnd = servo_figures["templates"].axes[0], servo_figures["bounds"].axes[0]
    tpl_colours = {t.get_text().removeprefix("ω = "): to_hex(h.get_color()) for t, h in
                   zip(tpl.get_legend().get_texts(), tpl.get_legend().legend_handles) if t.get_text().startswith("ω")}
    bnd_colours = {t.get_text().removeprefix("B(ω = ").removesuffix(")"): to_hex(h.get_edgecolor()) for t, h in
                   zip(bnd.get_legend().get_texts(), bnd.get_legend().legend_handles) if t.get_text().startswith("B(")}
    assert len(tpl_colours) == 7 and tpl_colours == bnd_colours
    assert len(set(tpl_colours.values())) == 7
    # every template's plants are drawn in its frequency's colour: 22 plants (21 stiffnesses and the nominal)
    scatter = [c for c in tpl.collections if len(c.get_offsets()) == 22]
    assert {to_hex(c.get_facecolor()[0]) for c in scatter} == set(tpl_colours.values())
    renderer = servo_figures["templates"].canvas.get_renderer()
    from matplotlib.text import Text

    labels = [Text.get_window_extent(t, renderer) for t in tpl.texts if t.get_text().endswith("rad/s")]
    assert len(labels) == 7
    assert not any(a.overlaps(b) for i, a in enumerate(labels) for b in labels[i + 1:])


def test_bounds_are_curves_or_regions_not_dots(servo_figures):
    step, dots = 5.0, []
    for ax in servo_figures["bounds_by_spec"].axes + servo_figures["bounds"].axes:
        for c in ax.collections:
            for path in c.get_paths():  # a contour level is one path of many polygons
                for poly in path.to_polygons(closed_only=False):
                    width, height = np.ptp(poly[:, 0]), np.ptp(poly[:, 1])
                    if len(poly) > 1 and width < 0.9 * step and height < 0.9 * plots.MIN_ISLAND_DB:
                        dots.append((ax.get_title(), width, height))
    assert not dots, dots[:3]
