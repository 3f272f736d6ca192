"""The certificate covers the whole parameter box, not only its grid, and asks for a stability margin.

Each expectation comes from outside the code under test: a brute-force sampling of a formula typed
here, or a Routh-Hurwitz condition or a root derived by hand.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qftopt.errors import ProblemError
from qftopt.lti import design as dz
from qftopt.problem import loader as pb
from qftopt.verify import boxsearch
from qftopt.verify import sampled as verify

# ---------------------------------------------------------------- a worst case strictly inside the box
# P = wn^2 / (s^2 + C s + wn^2) with a constant damping term C, in a loop with the constant controller G.
# The input-disturbance function P/(1+GP) peaks near w = wn sqrt(1+G) at about wn / (C sqrt(1+G)); the
# weight |W(jw)| = B (1 + w^2/4) grows faster, so the peak of |P/(1+GP)| / |W| is largest at an interior
# wn (about 2/sqrt(1+G) = 1.25 for G = 1.56), between the grid points 0.5 and 1.75 of wn in [0.5, 3].
C, G = 0.1, 1.56
WN = (0.5, 3.0)


def resonance_ratio(wn: np.ndarray, w: np.ndarray) -> np.ndarray:
    """|P/(1+GP)| / (1 + w^2/4) for wn (n, 1) and w (1, m): the spec function over the weight, B left out."""
    s = 1j * w
    p = wn**2 / (s**2 + C * s + wn**2)
    return np.abs(p / (1 + G * p)) / np.abs((1 + s / 2) ** 2)


def brute_force(wn: np.ndarray, between: bool) -> tuple[float, float, float]:
    """(max ratio, wn, w) over the given wn values (and between them if ``between``) and every frequency.

    Dense sampling, then a local refinement around the best sample.
    """
    w = np.geomspace(0.01, 100, 20001)
    best = (-np.inf, 0.0, 0.0)
    for chunk in np.array_split(wn, max(1, wn.size // 50)):
        v = resonance_ratio(chunk[:, None], w[None, :])
        i, j = np.unravel_index(np.argmax(v), v.shape)
        if v[i, j] > best[0]:
            best = (float(v[i, j]), float(chunk[i]), float(w[j]))
    _, wn0, w0 = best
    step = wn[1] - wn[0] if between else 0.0
    wn_local = np.clip(np.linspace(wn0 - 2 * step, wn0 + 2 * step, 401), wn.min(), wn.max())
    w_local = np.geomspace(w0 / 1.01, w0 * 1.01, 4001)
    v = resonance_ratio(wn_local[:, None], w_local[None, :])
    i, j = np.unravel_index(np.argmax(v), v.shape)
    return float(v[i, j]), float(wn_local[i]), float(w_local[j])


def resonance_problem(bound: float) -> pb.Problem:
    return pb.from_dict({
        "name": "interior_resonance",
        "constants": {"C": C},
        "parameters": {"wn": {"min": WN[0], "max": WN[1], "nominal": 1.75}},
        "plants": [{"name": "R", "tf": "wn**2 / (s**2 + C*s + wn**2)"}],
        "grid": {"design": [0.1, 1.0, 10.0]},
        "specs": [{"kind": "input_disturbance", "bound": f"{bound!r}*(1 + s/2)**2"}],
        "reference": {"controller": repr(G)},
    })


@pytest.fixture(scope="module")
def interior():
    grid_worst = brute_force(np.linspace(*WN, 3), between=False)[0]
    true_worst, wn_star, w_star = brute_force(np.linspace(*WN, 1001), between=True)
    assert WN[0] < wn_star < 1.75 and true_worst > 1.01 * grid_worst  # strictly inside, between two grid points
    bound = float(np.sqrt(grid_worst * true_worst))  # the grid passes, the box does not
    return resonance_problem(bound), bound, grid_worst, true_worst, wn_star, w_star


def test_the_box_search_finds_an_interior_worst_case_that_the_grid_misses(interior):
    prob, bound, grid_worst, true_worst, wn_star, w_star = interior
    design = dz.reference(prob)
    assert verify.certify(prob, design, box=False).ok
    report = verify.certify(prob, design)
    r = report.specs[0]
    assert not report.ok and not r.ok and report.stable
    assert r.grid_worst == pytest.approx(grid_worst / bound, rel=1e-6)  # weighted bound: |f|/|W| against 1
    assert r.box_worst == pytest.approx(true_worst / bound, rel=1e-6) and r.worst == r.box_worst
    assert r.box_at["parameters"]["wn"] == pytest.approx(wn_star, rel=2e-3)
    assert r.box_at["frequency"] == pytest.approx(w_star, rel=1e-3)
    assert r.at == r.box_at and r.grid_at["parameters"]["wn"] in (0.5, 1.75, 3.0)
    assert report.to_dict()["specs"][0]["box_at"] == r.box_at


def test_box_worst_returns_the_violating_points_for_a_design_or_callables(interior):
    prob, bound, _, true_worst, wn_star, _ = interior
    design = dz.reference(prob)
    for d in (design, (design.controller.freqresp, design.prefilter.freqresp)):
        (points,) = boxsearch.box_worst(prob, d)
        assert points and all(p.excess > 0 for p in points)
        assert [p.excess for p in points] == sorted((p.excess for p in points), reverse=True)
        top = points[0]
        assert top.model == 0 and set(top.parameters) == {"wn"}
        assert top.parameters["wn"] == pytest.approx(wn_star, rel=2e-3)
        assert top.excess == pytest.approx(true_worst / bound - 1, rel=1e-4)


# ---------------------------------------------------------------- unstable for interior parameter values only
# P = 1 / (s^3 + s^2 + a1(q) s + 1/4), a1(q) = 1/2 + (100/9) (q - 1/4)^2, q in [0, 1]; G = 1/2.
# Open loop: Routh-Hurwitz for s^3 + a2 s^2 + a1 s + a0 asks a2 a1 > a0: a1 > 1/4, true for every q.
# Closed loop: s^3 + s^2 + a1 s + 3/4 is stable iff a1 > 3/4, i.e. (100/9) (q - 1/4)^2 > 1/4, |q - 1/4| > 0.15:
# unstable exactly for q in (0.1, 0.4), where no grid point (q = 0, 0.5, 1) lies. On the boundary a1 = 3/4
# and s^3 + s^2 + 3/4 s + 3/4 = (s + 1)(s^2 + 3/4) has poles at +-j sqrt(3)/2, where |L/(1+L)| is infinite.
UNSTABLE = (0.1, 0.4)


def unstable_problem(**spec) -> pb.Problem:
    return pb.from_dict({
        "name": "interior_instability",
        "parameters": {"q": {"min": 0.0, "max": 1.0, "nominal": 0.0}},
        "plants": [{"name": "P", "tf": "1 / (s**3 + s**2 + (0.5 + 100/9*(q - 0.25)**2)*s + 0.25)"}],
        "grid": {"design": [0.1, 1.0, 10.0]},
        "specs": [{"kind": "stability", "bound": 3.0, **spec}],
        "reference": {"controller": "0.5"},
    })


def test_an_instability_between_grid_points_fails_the_certificate():
    prob = unstable_problem()
    design = dz.reference(prob)
    grid_only = verify.certify(prob, design, box=False)
    assert grid_only.ok and grid_only.stable and grid_only.max_closed_loop_real_part < 0
    report = verify.certify(prob, design)
    assert not report.ok and not report.stable and report.unstable_plants > 0
    assert report.max_closed_loop_real_part > 0
    assert UNSTABLE[0] < report.slowest_pole["parameters"]["q"] < UNSTABLE[1]
    assert report.slowest_pole["plant"] == "P" and report.notes
    r = report.specs[0]
    assert not r.ok and r.grid_worst < 3.0 < r.box_worst
    assert min(abs(r.box_at["parameters"]["q"] - q) for q in UNSTABLE) < 1e-4  # the boundary, where |T| blows up
    assert r.box_at["frequency"] == pytest.approx(np.sqrt(3) / 2, rel=1e-4)


def test_the_interior_instability_is_found_even_where_no_spec_looks():
    """With the spec only above 5 rad/s, far from the crossing at sqrt(3)/2, only the interior samples see it."""
    prob = unstable_problem(min_frequency=5.0)
    design = dz.reference(prob)
    assert verify.certify(prob, design, box=False).ok
    report = verify.certify(prob, design)
    assert report.specs[0].ok and not report.stable and not report.ok


# ---------------------------------------------------------------- the stability margin min_decay
# P = 1/(s + 1) and G = e/s: the closed loop s^2 + s + e has the poles (-1 +- sqrt(1 - 4e))/2, i.e. about -e
# and -1. Both magnitude specs hold for any small e (|T| = |e / (jw (jw + 1) + e)| <= 1, |S| <= 1 + O(e)).
def integrator_problem(controller: str = "1e-9/s", **grid) -> pb.Problem:
    return pb.from_dict({
        "name": "slow_pole",
        "plants": [{"name": "P", "tf": "1/(s + 1)"}],
        "grid": {"design": [0.1, 1.0, 10.0], **grid},
        "specs": [{"kind": "stability", "bound": 1.2}, {"kind": "sensitivity", "bound": 2.0}],
        "reference": {"controller": controller},
    })


def test_a_pole_at_minus_1e9_is_not_stable_enough():
    prob = integrator_problem()
    assert prob.grid.min_decay == pytest.approx(1e-3 * 0.1)  # the documented default
    report = verify.certify(prob, dz.reference(prob))
    e = 1e-9
    assert report.slowest_pole["real"] == pytest.approx((-1 + np.sqrt(1 - 4 * e)) / 2, rel=1e-6)
    assert all(r.ok for r in report.specs) and report.max_closed_loop_real_part < 0
    assert not report.stable and not report.ok and report.min_decay == prob.grid.min_decay
    relaxed = integrator_problem(min_decay=0.0)
    assert verify.certify(relaxed, dz.reference(relaxed)).ok


def test_a_normal_design_is_stable_by_the_margin():
    prob = integrator_problem("0.5/s")
    report = verify.certify(prob, dz.reference(prob))
    # s^2 + s + 0.5: poles -0.5 +- 0.5j
    assert report.slowest_pole["real"] == pytest.approx(-0.5) and report.slowest_pole["imag"] == pytest.approx(0.5)
    assert report.stable and report.ok


@pytest.mark.parametrize("value, message", [(-1.0, "must be non-negative"), ("fast", "expected a number")])
def test_bad_min_decay(value, message):
    with pytest.raises(ProblemError, match=rf"^grid\.min_decay: {message}"):
        integrator_problem(min_decay=value)


# ---------------------------------------------------------------- property: the certificate's worst against a brute-force scan
TOOLBOX = {
    "name": "toolbox_like",
    "parameters": {"k": {"min": 1.0, "max": 10.0, "spacing": "log"}, "a": {"min": 1.0, "max": 10.0, "spacing": "log"}},
    "plants": [{"name": "P", "tf": "k*a / (s*(s + a))"}],
    "grid": {"design": [0.1, 1.0, 10.0, 100.0], "check": {"min": 0.01, "max": 10000, "points": 300}},
    "specs": [{"kind": "stability", "bound": 1.2}, {"kind": "sensitivity", "bound": 2.0},
              {"kind": "control_effort", "bound": 100.0, "max_frequency": 30.0}],
}


def toolbox_values(gain, zero, pole, k, a, w) -> dict[str, np.ndarray]:
    """|L/(1+L)|, |1/(1+L)| and |G/(1+L)| (0 above 30 rad/s) of G = gain (s/zero + 1)/(s/pole + 1), P = k a/(s(s+a))."""
    s = 1j * w
    g = gain * (s / zero + 1) / (s / pole + 1)
    L = g * k * a / (s * (s + a))
    return {"stability": np.abs(L / (1 + L)), "sensitivity": np.abs(1 / (1 + L)),
            "control_effort": np.where(w <= 30.0, np.abs(g / (1 + L)), 0.0)}


@settings(max_examples=6, deadline=None, derandomize=True)
@given(gain=st.floats(0.1, 100.0), zero=st.floats(0.3, 300.0), pole=st.floats(1.0, 3000.0))
def test_the_certificate_reaches_the_worst_of_a_brute_force_scan(gain, zero, pole):
    prob = pb.from_dict({**TOOLBOX, "reference": {"controller": f"{gain!r}*(s/{zero!r} + 1)/(s/{pole!r} + 1)"}})
    report = verify.certify(prob, dz.reference(prob))
    k, a = (v.ravel()[:, None] for v in np.meshgrid(np.geomspace(1, 10, 25), np.geomspace(1, 10, 25)))
    w = np.geomspace(0.01, 10000, 3000)[None, :]
    scan = toolbox_values(gain, zero, pole, k, a, w)
    for r in report.specs:
        at = r.at["parameters"]
        there = toolbox_values(gain, zero, pole, at["k"], at["a"], np.array(r.at["frequency"]))[r.kind]
        # the reported worst is the value at its point (to the conditioning of |1 + L| near a closed-loop pole)
        assert r.worst == pytest.approx(float(there), rel=1e-9 * max(1.0, r.worst))
        assert scan[r.kind].max() <= r.worst * (1 + 1e-6)  # and no plant of a 4x finer grid does worse
