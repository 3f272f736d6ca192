"""The exchange loop's dense screen: the unwrapped phase, and screens of a region (the focused screen).

Values are checked against NumPy formulas typed here: numpy.unwrap for the phase, |1/(1 + G P H)| and
|G P H/(1 + G P H)| against the spec bounds for the magnitude specs.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ROOT

from qftopt.problem import loader as pb
from qftopt.qft import family as fam
from qftopt.synth.screen import Region, Screen
from qftopt.synth.start import reference_point
from qftopt.synth.structure import Layout


@pytest.fixture(scope="module")
def ex2():
    problem = pb.load(ROOT / "problems" / "qft_toolbox_ex2.toml")
    layout = Layout.of(problem.controller, problem.prefilter)
    screen = Screen(problem, fam.build(problem, problem.grid.check_parameter_points), np.asarray(problem.grid.check))
    return problem, layout, screen, reference_point(problem, layout)


def _brute_force(problem, layout, screen, x, kind: str) -> np.ndarray:
    """(n_plants, n_freq) relative excess |f|/|bound| - 1 of the stability or sensitivity spec, in plain NumPy."""
    spec = next(s for s in problem.specs if s.kind == kind)
    L = layout.controller.evaluate(x, 1j * screen.w)[None, :] * screen.P * screen.H[None, :]
    f = np.abs(L / (1 + L)) if kind == "stability" else np.abs(1 / (1 + L))
    return f / float(spec.bound.value) - 1.0


def test_phase_is_numpy_unwrap(ex2):
    _, _, screen, _ = ex2
    assert np.allclose(screen.phase_ph, np.unwrap(np.angle(screen.P * screen.H), axis=1), rtol=0, atol=1e-12)


@pytest.mark.parametrize("kind", ["stability", "sensitivity"])
def test_full_and_region_screens_match_a_brute_force_evaluation(ex2, kind):
    problem, layout, screen, x = ex2
    k = next(i for i, s in enumerate(problem.specs) if s.kind == kind)
    ref = _brute_force(problem, layout, screen, x, kind)
    full = screen.excess(layout, x)[k]
    assert np.allclose(full.max, ref.max(axis=1), rtol=1e-12, atol=1e-12)
    assert np.array_equal(full.arg, np.argmax(ref, axis=1))
    rows = np.array([0, 5, 17, 80, 168])
    cols = np.arange(100, 2500, 7)
    part = screen.excess(layout, x, Region(rows, cols))[k]
    sub = ref[rows][:, cols]
    assert np.allclose(part.max[rows], sub.max(axis=1), rtol=1e-12, atol=1e-12)
    assert np.array_equal(part.arg[rows], cols[np.argmax(sub, axis=1)])  # indices into the screen's grid
    others = np.setdiff1d(np.arange(screen.family.size), rows)
    assert np.all(part.max[others] == -np.inf)


def test_focus_keeps_each_specs_worst_plants_and_their_worst_frequencies(ex2):
    _, layout, screen, x = ex2
    worst = screen.excess(layout, x) + [screen.nyquist_excess(layout, x)]
    region = screen.focus(worst, rows=4, decades=0.05)
    assert np.all(np.diff(region.rows) > 0) and np.all(np.diff(region.columns) > 0)
    assert set(screen.family.nominal_rows) <= set(region.rows)
    assert region.columns.size < screen.w.size / 2
    for e in worst:
        top = np.argsort(e.max)[::-1][:4]
        assert set(top[np.isfinite(e.max[top])]) <= set(region.rows)
        for j in e.arg[top[np.isfinite(e.max[top])]]:
            near = np.abs(np.log10(screen.w / screen.w[j])) <= 0.05
            assert set(np.nonzero(near)[0]) <= set(region.columns)
    # a region screen of the same design finds the same worst values as the full screen
    again = screen.excess(layout, x, region) + [screen.nyquist_excess(layout, x, region)]
    for e, f in zip(worst, again):
        assert f.worst == pytest.approx(e.worst, abs=1e-12)


def test_the_exchange_loop_screens_in_focus_between_full_screens_and_converges_on_a_full_one(ex2, monkeypatch):
    from qftopt.synth import exchange

    problem, layout, screen, x0 = ex2
    monkeypatch.setattr(exchange, "FULL_EVERY", 100)  # every round after the first focused, unless it may end the loop
    result = exchange.run(problem, layout, screen, x0)
    screen.truncate(screen.family.size - (result.added.size if result.added is not None else 0))
    assert any(r.focused for r in result.rounds) and not result.rounds[0].focused
    assert result.status == "screened" and not result.rounds[-1].focused
    x = result.x[: layout.size]
    for kind in ("stability", "sensitivity"):
        assert _brute_force(problem, layout, screen, x, kind).max() <= 1e-9


def test_appended_plants_go_into_spare_rows_and_views_made_before_keep_their_values(ex2):
    """The plants the exchange loop appends are written below the stored rows (no copy of the whole store, which the
    certificate's view would keep alive twice); their responses and phases are those of the same plants already in
    the family (numpy.unwrap for the phase), a truncation and a new append leave a view made before unchanged, and an
    append larger than the spare rows still gives the right values."""
    from qftopt.qft import dense
    from qftopt.synth.frequencies import subset

    problem, _, _, _ = ex2
    screen = Screen(problem, fam.build(problem, problem.grid.check_parameter_points), np.asarray(problem.grid.check))
    size = screen.family.size
    view = screen.check_grid(screen.w[::2], size)
    kept = view.block(np.arange(size))[0].copy()
    P0 = screen.P
    for rows in (np.array([3, 7, 9]), np.array([11, 2])):
        screen.truncate(size)
        got = screen.add_plants(subset(screen.family, rows))
        assert np.array_equal(got, np.arange(size, size + rows.size))
        assert np.shares_memory(screen.P, P0)  # in place
        assert np.array_equal(screen.P[got], screen.P[rows])
        assert np.allclose(screen.phase_ph[got], np.unwrap(np.angle(screen.P[rows] * screen.H), axis=1), atol=1e-12)
    assert np.array_equal(view.block(np.arange(size))[0], kept)
    many = np.arange(dense.SPARE_ROWS + 5) % size
    got = screen.add_plants(subset(screen.family, many))
    assert np.array_equal(screen.P[got], screen.P[many])
    assert np.array_equal(view.block(np.arange(size))[0], kept)


def test_nyquist_excess_matches_the_condition_evaluated_directly(ex2):
    """log |G P H|^2 against A softplus(beta (phase + pi - v0)) - g0, typed here from the complex product, at every
    point where log |L|^2 exceeds -g0 (the others cannot fail), on the whole screen and on a region."""
    from qftopt.synth import nyquist as ny

    _, layout, screen, x = ex2
    L = layout.controller.evaluate(x, 1j * screen.w)[None, :] * screen.P * screen.H[None, :]
    log_l2 = np.log(np.abs(L) ** 2)
    v = screen.phase_ph + np.broadcast_to(layout.controller.phase(x, screen.w), screen.w.shape)[None, :] + np.pi
    ref = np.where(log_l2 > -ny.G0, log_l2 - (ny.A * np.logaddexp(0.0, ny.BETA * (v - ny.V0)) - ny.G0), -np.inf)
    got = screen.nyquist_excess(layout, x)
    assert np.allclose(got.max, ref.max(axis=1), rtol=0, atol=1e-9)
    rows, cols = np.array([0, 3, 40]), np.arange(200, 1800, 3)
    part = screen.nyquist_excess(layout, x, Region(rows, cols))
    assert np.allclose(part.max[rows], ref[rows][:, cols].max(axis=1), rtol=0, atol=1e-9)
