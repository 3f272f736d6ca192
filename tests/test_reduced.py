"""The reduced structures' solve (:mod:`qftopt.synth.reduced`): its design is one more start of the richer one.

On the ridge problem of test_incumbent (a PI controller), the structure with one more real zero and real pole is
reduced back to the PI; the reduced solve's design passes the sampled certificate, carries its margin, and the
start it gives the richer structure is the same controller: the response of the embedded vector's controller
equals the PI's at frequencies across the band (a direct evaluation of both transfer functions).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from test_incumbent import RIDGE

from qftopt.problem import loader as pb
from qftopt.synth import reduced
from qftopt.synth import solve as solve_fn
from qftopt.synth.structure import Layout
from qftopt.verify.sampled import certify


def test_the_reduced_solve_design_starts_the_richer_structure_as_the_same_controller(tmp_path):
    path = tmp_path / "ridge.toml"
    path.write_text(RIDGE)
    problem = pb.load(path)
    st = problem.controller
    rich = dataclasses.replace(problem, controller=dataclasses.replace(st, real_zeros=2, real_poles=1))
    smaller = reduced.reductions(rich)
    assert [(p.controller.real_zeros, p.controller.real_poles) for p in smaller] == [(1, 0)]
    seen = []

    def recorded(*args, **kwargs):
        seen.append(solve_fn(*args, **kwargs))
        return seen[-1]

    layout = Layout.of(rich.controller, rich.prefilter)
    x, margin = reduced.reduced_start(rich, layout, recorded, starts=1, seed=0, jobs=1)
    (sol,) = seen
    assert sol.ok and certify(smaller[0], sol.design).ok
    assert margin == sol.margin  # the margin its design was solved at
    w = np.geomspace(0.01, 1000, 50)
    g = layout.controller.to_tf(x[: layout.size])
    assert g.zeros.size == 2 and g.poles.size == 2
    assert np.allclose(g.freqresp(w), sol.design.controller.freqresp(w), rtol=1e-9, atol=0)
