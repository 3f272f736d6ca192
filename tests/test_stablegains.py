"""The global stage's unstable gains of no shapes: a reduced structure's stage where no shape clears the bounds
tests none (two_mass_servo's cold solve raised ``max() arg is an empty sequence`` there)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from qftopt.problem import loader as pb
from qftopt.qft import family as fam
from qftopt.synth import nyquist
from qftopt.synth.stablegains import unstable_gains
from qftopt.synth.structure import Layout


def test_no_shapes_have_no_unstable_gains():
    problem = pb.load(Path(__file__).resolve().parents[1] / "problems" / "unstable_family.toml")
    layout = Layout.of(problem.controller, problem.prefilter)
    family = fam.build(problem, problem.grid.parameter_points)
    # the segment pole test (no crossing rule: an open-loop unstable plant) is the path that failed
    assert not nyquist.applies(family, problem.controller.integrators, float(problem.grid.check[0]))
    lo, hi = unstable_gains(problem, layout, family, np.zeros((0, layout.controller.size)))
    assert lo.shape[0] == 0 and hi.shape[0] == 0
    one = unstable_gains(problem, layout, family, np.zeros((1, layout.controller.size)))
    assert one[0].shape[0] == 1  # and one shape still gets its row
