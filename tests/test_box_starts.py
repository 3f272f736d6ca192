"""The box search's neighbour tables and interior plants, against scipy's k-d tree and the Latin hypercube's
definition."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from qftopt.verify import boxsearch as bx
from qftopt.verify import starts as st


def _points():
    grid = np.stack(np.meshgrid(*[np.linspace(0, 1, 3)] * 6, indexing="ij"), -1).reshape(-1, 6)
    rng = np.random.default_rng(5)
    return [grid, rng.uniform(size=(300, 3)), rng.uniform(size=(2, 1))]


@pytest.mark.parametrize("brute", [st.BRUTE, 0])  # NumPy's all pairs, and scipy's tree beyond BRUTE points
@pytest.mark.parametrize("case", range(3))
def test_spacing_and_neighbours_as_a_kd_tree_finds_them(monkeypatch, brute, case):
    monkeypatch.setattr(st, "BRUTE", brute)
    u = _points()[case]
    tree = cKDTree(u)
    d, _ = tree.query(u, k=2)
    assert st.spacing(u) == pytest.approx(float(np.median(d[:, 1])), rel=1e-12)
    radius = st.NEIGHBOUR * st.spacing(u)
    table = st.neighbours(u, radius)
    for i, near in enumerate(tree.query_ball_point(u, radius)):
        assert set(table[i].tolist()) == set(near)


def test_interior_plants_are_a_latin_hypercube():
    u = bx.latin_hypercube(5, 8, seed=0)
    assert u.shape == (8, 5)
    for j in range(5):  # one point in each eighth of every coordinate
        assert sorted(np.floor(u[:, j] * 8).astype(int).tolist()) == list(range(8))
    np.testing.assert_array_equal(u, bx.latin_hypercube(5, 8, seed=0))
    assert bx.latin_hypercube(0, 8, seed=0).shape == (8, 0)
