"""A sampled search that a band edge cannot fool (issue 16, item 3).

Expected values come from brute-force NumPy scans of formulas typed here; the code under test only gets
the problem and the design.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from qftopt.lti import design as dz
from qftopt.lti.tf import TF
from qftopt.problem import loader as pb
from qftopt.verify import sampled as verify
from qftopt.verify import starts

# ---------------------------------------------------------------- issue 16's case: ex2's tracking to 15 rad/s
# QFT Toolbox example 2, P = k a / (s (s + a)), k and a in [1, 10]; tracking between T_L and T_U up to 15 rad/s.
# The design is the one the old search certified: G = 14.831 (s/3.7675+1)/(s/907.14+1)^2, F a damped pair.
G_NUM, G_DEN = [3239228.718783954, 12203388.68515753], [1.0, 1814.2139513550894, 822843.0653228617]
F_NUM, F_DEN = [25.492037529660962], [1.0, 10.054708881336039, 25.492037529660962]
BAND15 = {
    "name": "ex2_band15",
    "parameters": {"k": {"min": 1.0, "max": 10.0, "nominal": 1.0}, "a": {"min": 1.0, "max": 10.0, "nominal": 1.0}},
    "plants": [{"name": "motor", "tf": "k*a / (s*(s + a))"}],
    "grid": {"design": [0.1, 0.5, 1, 2, 15, 100], "check": {"min": 0.01, "max": 10000, "points": 3000},
             "parameter_points": 11},
    "specs": [{"kind": "stability", "name": "margins", "bound": 1.2},
              {"kind": "tracking", "name": "tracking", "upper": "0.6584*(s + 30) / (s**2 + 4*s + 19.752)",
               "lower": "120 / (s**3 + 17*s**2 + 82*s + 120)", "max_frequency": 15}],
    "controller": {"real_zeros": 1, "real_poles": 2},
    "prefilter": {"complex_poles": 1},
}


def tracking_excess_db(k, a, w):
    """max(20 log10 |T|/|T_U|, 20 log10 |T_L|/|T|) of the design above, broadcasting k, a, w."""
    s = 1j * w
    p = k * a / (s * (s + a))
    g = np.polyval(G_NUM, s) / np.polyval(G_DEN, s)
    f = np.polyval(F_NUM, s) / np.polyval(F_DEN, s)
    t = np.abs(f * g * p / (1 + g * p))
    up = np.abs(0.6584 * (s + 30) / (s**2 + 4 * s + 19.752))
    lo = np.abs(120 / (s**3 + 17 * s**2 + 82 * s + 120))
    return np.maximum(20 * np.log10(t / up), 20 * np.log10(lo / t))


def test_the_band_edge_violation_of_issue_16_is_found():
    # brute force: the whole box on a coarse grid up to the band edge, then the face k = 10 at w = 15 finely
    k, a = np.meshgrid(np.linspace(1, 10, 91), np.linspace(1, 10, 91), indexing="ij")
    w = np.geomspace(0.01, 15, 600)
    coarse = tracking_excess_db(k[..., None], a[..., None], w[None, None, :])
    i, j, m = np.unravel_index(np.argmax(coarse), coarse.shape)
    assert (k[i, j], w[m]) == (10.0, 15.0)  # the worst of the box sits on the face k = max at the band edge
    a_fine = np.linspace(1, 10, 900001)
    face = tracking_excess_db(10.0, a_fine, 15.0)
    true_worst, a_star = float(face.max()), float(a_fine[np.argmax(face)])
    assert true_worst > 0 and 1.0 < a_star < 1.9  # violated between the grid values 1 and 1.9 of a
    grid = tracking_excess_db(np.linspace(1, 10, 11)[:, None, None], np.linspace(1, 10, 11)[None, :, None],
                              np.geomspace(0.01, 15, 20001)[None, None, :])
    assert grid.max() < 0  # every grid plant holds, even between grid frequencies

    prob = pb.from_dict(BAND15)
    design = dz.Design(TF.from_coeffs(G_NUM, G_DEN), TF.from_coeffs(F_NUM, F_DEN))
    report = verify.certify(prob, design)
    r = report.specs[1]
    assert not report.ok and not r.ok
    assert r.grid_worst < 0 and r.grid_worst == pytest.approx(grid.max(), abs=1e-6)
    assert r.worst == pytest.approx(true_worst, abs=1e-6)
    assert r.at["frequency"] == pytest.approx(15.0, rel=1e-9)
    assert r.at["parameters"]["k"] == pytest.approx(10.0, rel=1e-9)
    assert r.at["parameters"]["a"] == pytest.approx(a_star, abs=1e-3)


# ---------------------------------------------------------------- a constructed band-edge case
# P = k wn^2 / (s^2 + 2 C s + wn^2): a resonance of height about wn / (2 C) at w = wn, so the higher wn, the
# higher the peak. The spec |P/(1 + G P)| <= |W| (G = 1e-9, so nearly |P|) applies up to W_EDGE = 2.5, between
# the grid values 2 and 3 of wn, with a weight W that rises about elevenfold from w = 0.1 to w = 1: the grid's
# worst is at the other end of the band (k = 1, w = 0.01), where every plant has |P| = k, with a margin, and
# every grid resonance has a larger margin. The supremum over the box sits on the face k = 1, at the band
# edge, at a wn just above 2.5 (whose peak lies beyond the band), and violates.
C, W_EDGE, G = 0.1, 2.5, 1e-9
WEIGHT = "1.02*((1 + s/0.1)/(1 + s/0.335))**2"


def weighted(k, wn, w):
    """|P/(1 + G P)| / |W| of the case above, broadcasting k, wn, w."""
    s = 1j * w
    p = k * wn**2 / (s**2 + 2 * C * s + wn**2)
    return np.abs(p / (1 + G * p)) / np.abs(1.02 * ((1 + s / 0.1) / (1 + s / 0.335)) ** 2)


EDGE_CASE = {
    "name": "band_edge_resonance",
    "constants": {"C": C},
    "parameters": {"k": {"min": 0.5, "max": 1.0, "nominal": 0.75}, "wn": {"min": 1.0, "max": 4.0, "nominal": 2.0}},
    "plants": [{"name": "R", "tf": "k*wn**2 / (s**2 + 2*C*s + wn**2)"}],
    "grid": {"design": [0.1, 1.0, 10.0], "check": {"min": 0.01, "max": 100, "points": 2000}, "parameter_points": 4},
    "specs": [{"kind": "input_disturbance", "bound": WEIGHT, "max_frequency": W_EDGE}],
    "reference": {"controller": repr(G)},
}


def test_a_worst_case_on_a_face_at_a_band_edge_between_grid_points():
    wn = np.linspace(1.0, 4.0, 3001)
    w = np.geomspace(0.01, W_EDGE, 4001)
    v = weighted(1.0, wn[:, None], w[None, :])  # k = 1: |P| is proportional to k
    i, j = np.unravel_index(np.argmax(v), v.shape)
    assert w[j] == W_EDGE and 2.5 < wn[i] < 3.0
    wn_fine = np.linspace(wn[i] - 0.01, wn[i] + 0.01, 200001)
    edge = weighted(1.0, wn_fine, W_EDGE)
    true_worst, wn_star = float(edge.max()), float(wn_fine[np.argmax(edge)])
    grid = weighted(np.linspace(0.5, 1.0, 4)[:, None, None], np.linspace(1.0, 4.0, 4)[None, :, None],
                    np.geomspace(0.01, W_EDGE, 200001)[None, None, :])
    gi = np.unravel_index(np.argmax(grid), grid.shape)
    grid_worst = float(grid[gi])
    assert gi == (3, 0, 0)  # k = 1, wn = 1, at w = 0.01: the other end of the band
    assert grid_worst < 1 < true_worst
    assert grid[:, :, 100000:].max() < grid_worst  # above 0.2 rad/s the grid's margin is larger still

    prob = pb.from_dict(EDGE_CASE)
    report = verify.certify(prob, dz.reference(prob))
    r = report.specs[0]
    assert not r.ok
    assert r.grid_worst == pytest.approx(grid_worst, rel=1e-9)
    assert r.grid_at["parameters"] == {"k": 1.0, "wn": 1.0} and r.grid_at["frequency"] == pytest.approx(0.01)
    assert r.worst == pytest.approx(true_worst, rel=1e-7)
    assert r.at["frequency"] == pytest.approx(W_EDGE, rel=1e-9)
    assert r.at["parameters"]["k"] == 1.0
    assert r.at["parameters"]["wn"] == pytest.approx(wn_star, abs=1e-4)


# ---------------------------------------------------------------- the start rule against a brute-force definition
def naive_local_maxima(values: np.ndarray, points: np.ndarray, radius: float) -> set[tuple[int, int]]:
    """Pairs (i, q) that no pair (i', q') with |points[i'] - points[i]| <= radius and |q' - q| <= 1 beats (a
    larger value, or an equal value at an earlier flat index), by a double loop."""
    n, nq = values.shape
    out = set()
    for i, q in itertools.product(range(n), range(nq)):
        if values[i, q] == -np.inf:
            continue
        beaten = False
        for i2, q2 in itertools.product(range(n), range(max(0, q - 1), min(nq, q + 2))):
            if (i2, q2) == (i, q) or np.linalg.norm(points[i2] - points[i]) > radius:
                continue
            if values[i2, q2] > values[i, q] or (values[i2, q2] == values[i, q] and i2 * nq + q2 < i * nq + q):
                beaten = True
                break
        if not beaten:
            out.add((i, q))
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_local_maxima_match_a_double_loop(seed):
    rng = np.random.default_rng(seed)
    u = np.stack(np.meshgrid(np.linspace(0, 1, 5), np.linspace(0, 1, 4), indexing="ij"), -1).reshape(-1, 2)
    values = np.round(rng.normal(size=(u.shape[0], 6)), 1)  # rounded: ties occur
    values[rng.random(values.shape) < 0.1] = -np.inf
    radius = starts.NEIGHBOUR * starts.spacing(u)
    rows, cols = starts.local_maxima(values, starts.neighbours(u, radius))
    assert set(zip(rows.tolist(), cols.tolist())) == naive_local_maxima(values, u, radius)
    assert np.all(np.diff(values[rows, cols]) <= 0)


def test_regions_give_every_band_edge_a_column_of_its_own():
    prob = pb.from_dict(BAND15)
    w = np.asarray(prob.grid.check)
    first = starts.regions(prob, w)
    last = int(np.nonzero(w <= 15)[0][-1])
    sizes = dict(zip(first.tolist(), np.diff(np.append(first, w.size)).tolist()))
    assert sizes[0] == 1 and sizes[w.size - 1] == 1 and sizes[last] == 1
    assert max(np.log10(w[a + n - 1] / w[a]) for a, n in sizes.items()) <= starts.REGION_DECADES
