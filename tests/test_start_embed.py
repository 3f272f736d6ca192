"""Warm starts from a smaller structure: the design embedded with cancelling zero-pole pairs is the same controller."""

from __future__ import annotations

import numpy as np

from qftopt.lti.design import Design
from qftopt.lti.tf import TF
from qftopt.problem.model import Structure
from qftopt.synth.start import design_point, embed
from qftopt.synth.structure import Layout

W = np.geomspace(1e-3, 1e4, 300)


def typed(w, k, zeros, poles):
    """k prod(jw - z)/prod(jw - p), typed here."""
    s = 1j * w
    return k * np.prod([s - z for z in zeros], axis=0) / np.prod([s - p for p in poles], axis=0)


def test_embedded_design_has_the_same_response_and_lies_in_the_box():
    small = TF(np.array([-2.0]), np.array([0.0, -30.0, -5 + 4j, -5 - 4j]), 7.0)
    rich = Structure(integrators=1, real_zeros=2, real_poles=2, complex_zeros=1, complex_poles=2, box=(0.01, 1e4))
    layout = Layout.of(rich, Structure())
    x = embed(layout.controller, small)
    assert x is not None
    lo, hi = layout.controller.bounds()
    assert np.all(x >= lo) and np.all(x <= hi)
    got = layout.controller.evaluate(x, 1j * W)
    want = typed(W, 7.0, [-2.0], [0.0, -30.0, -5 + 4j, -5 - 4j])
    np.testing.assert_allclose(got, want, rtol=1e-9)


def test_design_point_takes_a_smaller_prefilter_and_controller():
    g = TF(np.array([-1.0]), np.array([0.0, -10.0]), 3.0)
    f = TF(np.zeros(0), np.array([-2.0]), 2.0)  # dc gain 1
    layout = Layout.of(Structure(integrators=1, real_zeros=2, real_poles=2),
                       Structure(real_zeros=1, real_poles=2, dc_gain=1.0))
    x = design_point(layout, Design(g, f))
    assert x is not None
    np.testing.assert_allclose(layout.controller.evaluate(x, 1j * W), typed(W, 3.0, [-1.0], [0.0, -10.0]), rtol=1e-9)
    np.testing.assert_allclose(layout.prefilter.evaluate(x, 1j * W), typed(W, 2.0, [], [-2.0]), rtol=1e-9)


def test_structures_that_do_not_contain_the_design_give_none():
    g = TF(np.array([-1.0]), np.array([0.0, -10.0]), 3.0)
    block = Layout.of(Structure(integrators=1, real_zeros=1, real_poles=2), Structure()).controller
    assert embed(block, g) is None  # an extra pole with no zero to cancel it
    block = Layout.of(Structure(integrators=0, real_zeros=2, real_poles=2), Structure()).controller
    assert embed(block, g) is None  # the integrator differs
    unstable = TF(np.array([-1.0]), np.array([0.0, 10.0]), 3.0)
    block = Layout.of(Structure(integrators=1, real_zeros=2, real_poles=2), Structure()).controller
    assert embed(block, unstable) is None
