"""The lower bound's search (halving where the bound is sensitive, the close within a share of the gap, the stall
test) against a brute-force NumPy scan of a lead-lag controller typed here, and the stall rule on hand-made
histories."""

from __future__ import annotations

import numpy as np

from qftopt.lti.design import Design
from qftopt.lti.tf import TF
from qftopt.problem import loader as pb
from qftopt.synth import lowerbound as lbm
from qftopt.verify.sampled import certify

DB = 20 / np.log(10)

# G = c (s + z)/(s + p) on k/(s (s + a)): the objective k_hf = c, three variables (c, z, p)
LEAD_LAG = """
name = "lead_lag"
[parameters]
k = { min = 1.0, max = 4.0 }
a = { min = 1.0, max = 3.0 }
[[plants]]
name = "P"
tf = "k / (s*(s + a))"
[grid]
design = [0.1, 0.3, 1, 2, 5, 10, 30]
check = { min = 0.01, max = 1000, points = 300 }
parameter_points = 3
[[specs]]
kind = "stability"
bound = 1.3
[[specs]]
kind = "sensitivity"
bound = "2*s/(s + 2)"
[controller]
real_zeros = 1
real_poles = 1
box = [0.1, 100]
[prefilter]
[objective]
minimize = "hf_gain"
"""


def brute_lead_lag(z: np.ndarray, p: np.ndarray) -> np.ndarray:
    """For each (z, p), the lowest c (to 1e-6 relative) with which G = c (s + z)/(s + p) meets both specs at every
    check frequency for every grid plant (the nominal k = 2.5, a = 2 and the 3 x 3 grid) with a stable closed loop:
    s^3 + (a + p) s^2 + (a p + k c) s + k c z is Hurwitz iff every coefficient is positive and
    (a + p)(a p + k c) > k c z (Routh). inf where no c of the scan is feasible."""
    w = np.geomspace(0.01, 1000, 300)
    K, A = np.meshgrid(np.linspace(1, 4, 3), np.linspace(1, 3, 3))
    K, A = np.append(2.5, K.ravel()), np.append(2.0, A.ravel())
    s = 1j * w[None, None, :]
    P = K[None, :, None] / (s * (s + A[None, :, None]))
    W = np.abs(2 * s / (s + 2))

    def ok(c, zz, pp):  # (n,) each -> (n,)
        L = c[:, None, None] * (s + zz[:, None, None]) / (s + pp[:, None, None]) * P
        spec = np.all(np.abs(L / (1 + L)) <= 1.3, axis=(1, 2)) & np.all(np.abs(1 / (1 + L)) <= W, axis=(1, 2))
        kc = K[None, :] * c[:, None]
        a2, a1, a0 = A[None, :] + pp[:, None], A[None, :] * pp[:, None] + kc, kc * zz[:, None]
        routh = np.all((a2 > 0) & (a1 > 0) & (a0 > 0) & (a2 * a1 > a0), axis=1)
        return spec & routh

    cs = np.geomspace(0.1, 1000, 81)  # 0.05 decade apart: the feasible gains of a shape need not be one interval
    n = z.size
    f = np.stack([ok(cs, np.full(cs.size, zz), np.full(cs.size, pp)) for zz, pp in zip(z, p)])
    j = np.argmax(f, axis=1)
    lo, hi = np.where(j > 0, cs[np.maximum(j - 1, 0)], cs[0] / 10), cs[j]
    for _ in range(20):  # the first feasible gain, between the last infeasible one of the scan and the first feasible
        m = np.sqrt(lo * hi)
        good = ok(m, z, p)
        lo, hi = np.where(good, lo, m), np.where(good, m, hi)
    return np.where(f.any(axis=1), hi, np.inf).reshape(n)


def scan(lo: float, hi: float, n: int, centre=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(z, p, c) over an n x n log grid of [lo, hi]^2 rad/s, or of a square of that width around ``centre``."""
    if centre is not None:
        lo, hi = centre[0] * lo, centre[0] * hi
    g = np.geomspace(lo, hi, n)
    if centre is None:
        zz, pp = np.meshgrid(g, g)
    else:
        zz, pp = np.meshgrid(g, g / centre[0] * centre[1])
    keep = (zz >= 0.1) & (zz <= 100) & (pp >= 0.1) & (pp <= 100)  # inside the structure's box
    z, p = zz[keep], pp[keep]
    return z, p, brute_lead_lag(z, p)


def test_bound_of_a_lead_lag_is_below_a_brute_force_scan_and_close_to_it(tmp_path):
    path = tmp_path / "lead_lag.toml"
    path.write_text(LEAD_LAG)
    problem = pb.load(path)
    z, p, c = scan(0.1, 100, 9)  # 0.375 decade apart, then 0.05 around the best
    i = int(np.argmin(c))
    z, p, c = scan(10**-0.25, 10**0.25, 11, (z[i], p[i]))
    i = int(np.argmin(c))
    best = np.log(c[i])
    # the scan's optimum is a certified design (0.1 % above its first feasible gain, for the peaks between grid points)
    design = Design(TF(np.array([-z[i]]), np.array([-p[i]]), c[i] * 1.001), TF(np.zeros(0), np.zeros(0), 1.0))
    assert certify(problem, design).ok
    lb = lbm.lower_bound(problem, seconds=600, max_boxes=3000, stall=False)  # a box budget: the same at any load
    assert lb.status == "closed" and lb.stopped == "closed"
    assert lb.value <= best + 1e-9  # never above a certified design
    assert lb.value >= best - 0.5 / DB  # and the relaxation is tight here (the scan's grid is 0.05 decade)


def test_the_stall_rule():
    """Stalled: the last half of the boxes (at least STALL_BOXES) raised the lowest bound by less than STALL_SHARE of
    what was left to the cap at the half; steady progress is not a stall, nor is a search too short to judge."""
    n = lbm.STALL_BOXES
    steady = [(k, -1.0 + k / (4 * n)) for k in range(0, 2 * n + 1, 10)]  # a quarter of the way per n boxes
    assert not lbm._stalled(steady, cap=0.0)
    flat = [(k, -1.0 + (0.01 if k > n else 0.0)) for k in range(0, 2 * n + 1, 10)]  # 1 % of what was left
    assert lbm._stalled(flat, cap=0.0)
    assert not lbm._stalled(flat[: n // 20], cap=0.0)  # fewer than STALL_BOXES boxes
    unbounded = [(k, -np.inf) for k in range(0, 2 * n + 1, 10)]
    assert lbm._stalled(unbounded, cap=0.0)
    rising = [(k, -100.0 + k) for k in range(0, 2 * n + 1, 10)]  # no finite cap: 0.1 dB is enough progress
    assert not lbm._stalled(rising, cap=np.inf)
