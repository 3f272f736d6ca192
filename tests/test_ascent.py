"""The box search's lockstep ascent against maxima derived by hand."""

from __future__ import annotations

import numpy as np
import pytest

from qftopt.verify.ascent import ascend


def quadratic(z: np.ndarray) -> np.ndarray:
    """-(x - 0.3)^2 - 2 (y - 0.8)^2 + (x - 0.3)(y - 0.8): concave (Hessian [[-2, 1], [1, -4]]), peak 0 at (0.3, 0.8)."""
    x, y = z[:, 0] - 0.3, z[:, 1] - 0.8
    return -(x**2) - 2 * y**2 + x * y


def test_interior_maximum_from_many_starts():
    rng = np.random.default_rng(0)
    z0 = rng.uniform(0, 1, (25, 2))
    lb, ub = np.zeros((25, 2)), np.ones((25, 2))
    z, v = ascend(quadratic, z0, lb, ub)
    np.testing.assert_allclose(z, np.tile([0.3, 0.8], (25, 1)), atol=1e-6)
    assert np.all(v >= quadratic(z0)) and np.all(np.abs(v) < 1e-11)


def test_maximum_on_a_bound_and_on_a_held_coordinate():
    # on [0, 0.5] x [0, 0.6] the peak is cut off: y = 0.6 binds, then x maximises -(x-0.3)^2 + (x-0.3)(-0.2):
    # x = 0.3 - 0.1 = 0.2. With x held at 0.9: y maximises -2 (y-0.8)^2 + 0.6 (y-0.8), y = 0.8 + 0.15 = 0.95,
    # inside [0, 1].
    z0 = np.array([[0.05, 0.05], [0.9, 0.1]])
    lb = np.array([[0.0, 0.0], [0.9, 0.0]])
    ub = np.array([[0.5, 0.6], [0.9, 1.0]])
    z, v = ascend(quadratic, z0, lb, ub)
    np.testing.assert_allclose(z, [[0.2, 0.6], [0.9, 0.95]], atol=1e-7)
    np.testing.assert_allclose(v, quadratic(np.array([[0.2, 0.6], [0.9, 0.95]])), rtol=1e-9)


def test_a_curved_valley_and_a_start_at_a_maximum():
    # minus Rosenbrock's function: the maximum 0 at (1, 1) at the end of a curved, flat-bottomed valley
    f = lambda z: -((1 - z[:, 0]) ** 2 + 100 * (z[:, 1] - z[:, 0] ** 2) ** 2)
    z0 = np.array([[-1.2, 1.0], [1.0, 1.0], [0.0, 0.0]])
    lb, ub = np.full((3, 2), -2.0), np.full((3, 2), 2.0)
    z, v = ascend(f, z0, lb, ub)
    np.testing.assert_allclose(z, np.ones((3, 2)), atol=1e-4)
    assert v[1] == 0.0 and np.all(v > -1e-8)


@pytest.mark.parametrize("n", [1, 4, 7])
def test_dimensions_up_to_the_pumps(n):
    # a separable concave function with its peak at c (inside) in n dimensions
    c = np.linspace(0.2, 0.7, n)
    f = lambda z: -np.sum((z - c) ** 2 * (1 + np.arange(n)), axis=1)
    z, _ = ascend(f, np.zeros((3, n)) + [[0.0], [0.5], [1.0]], np.zeros((3, n)), np.ones((3, n)))
    np.testing.assert_allclose(z, np.tile(c, (3, 1)), atol=1e-6)
