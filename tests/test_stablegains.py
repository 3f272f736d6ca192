"""The global stage's unstable gains for loops outside the crossing rule (two integrators, a resonance).

Independent route: the closed-loop poles by numpy.roots of den_G den_P + g num_G num_P, typed in the test, at
every gain of a 0.05 dB grid, for every shape and plant.
"""

from __future__ import annotations

import numpy as np

from qftopt.problem import loader as pb
from qftopt.qft import family as fam
from qftopt.synth import stablegains
from qftopt.synth.shapes import draw_shapes
from qftopt.synth.structure import Layout

RESONANT = """
name = "resonant double integrator"
[parameters]
k = { min = 0.5, max = 2.0, spacing = "log" }
wn = { min = 30.0, max = 60.0, spacing = "log" }
[[plants]]
name = "P"
tf = "k*wn**2 / (s**2*(s**2 + 0.02*wn*s + wn**2))"  # 1 % damping: a grid misses its crossings
[grid]
design = { min = 0.1, max = 200, points = 12 }
check = { min = 0.01, max = 1000, points = 400 }
parameter_points = 3
[[specs]]
kind = "stability"
bound = 1.3
[controller]
real_zeros = 2
real_poles = 3
box = [0.01, 1000]
"""


def _stable(num_g, den_g, num_p, den_p, gains, decay):
    """Whether den_G den_P + g num_G num_P has every root left of -decay, per gain g (array)."""
    a, b = np.polymul(den_g, den_p), np.polymul(num_g, num_p)
    char = a[None, :] + gains[:, None] * np.pad(b, (a.size - b.size, 0))[None, :]
    n = a.size - 1
    companion = np.zeros((gains.size, n, n))
    companion[:, 0, :] = -char[:, 1:] / char[:, :1]
    companion[:, 1:, :-1] = np.eye(n - 1)
    return np.max(np.linalg.eigvals(companion).real, axis=1) <= -decay


def test_unstable_gains_agree_with_the_closed_loop_poles_on_a_dense_gain_grid(write_problem):
    """Each gain the stage forbids puts a closed-loop pole of some plant right of -min_decay, and each gain it
    allows keeps every one left of it, except within 0.3 dB of a gain where the poles' verdict changes."""
    prob = pb.load(write_problem(RESONANT))
    layout = Layout.of(prob.controller, prob.prefilter)
    family = fam.build(prob, prob.grid.parameter_points)
    X = draw_shapes(layout.controller, (0.1, 200.0), 4, 0)
    lo, hi = stablegains.unstable_gains(prob, layout, family, X)
    g_db = np.arange(-120.0, 60.0, 0.05)
    params = [(k, wn) for k in np.geomspace(0.5, 2.0, 3) for wn in np.geomspace(30.0, 60.0, 3)]
    checked = 0
    for i, x in enumerate(X):
        tf = layout.controller.to_tf(x)
        num_g, den_g = np.real(np.poly(tf.zeros)) * tf.gain, np.real(np.poly(tf.poles))
        truth = np.all([_stable(num_g, den_g, np.array([k * wn**2]), np.array([1, 0.02 * wn, wn**2, 0, 0]),
                                10 ** (g_db / 20), prob.grid.min_decay) for k, wn in params], axis=0)
        forbidden = np.any((g_db[:, None] > np.nan_to_num(lo[i], nan=np.inf)[None, :])
                           & (g_db[:, None] < np.nan_to_num(hi[i], nan=-np.inf)[None, :]), axis=1)
        change = g_db[1:][truth[1:] != truth[:-1]]
        near = np.min(np.abs(g_db[:, None] - change[None, :]), axis=1, initial=np.inf) < 0.3
        wrong = (forbidden == truth) & ~near
        assert not np.any(wrong), (i, g_db[wrong][:5])
        checked += int(np.sum(~near))
    assert checked > 0.9 * X.shape[0] * g_db.size


def test_no_shapes_have_no_unstable_gains():
    """A reduced structure's stage where no shape clears the bounds tests none (two_mass_servo's cold solve raised
    ``max() arg is an empty sequence`` there before)."""
    from pathlib import Path

    from qftopt.synth import nyquist

    problem = pb.load(Path(__file__).resolve().parents[1] / "problems" / "unstable_family.toml")
    layout = Layout.of(problem.controller, problem.prefilter)
    family = fam.build(problem, problem.grid.parameter_points)
    # the segment pole test (no crossing rule: an open-loop unstable plant) is the path that failed
    assert not nyquist.applies(family, problem.controller.integrators, float(problem.grid.check[0]))
    lo, hi = stablegains.unstable_gains(problem, layout, family, np.zeros((0, layout.controller.size)))
    assert lo.shape[0] == 0 and hi.shape[0] == 0
    one = stablegains.unstable_gains(problem, layout, family, np.zeros((1, layout.controller.size)))
    assert one[0].shape[0] == 1  # and one shape still gets its row
