"""The family's frequency responses from coefficients (even and odd Horner at s = jw) against independent forms.

The pump's responses are compared with its expression trees and with the paper's formulas typed in
conftest (eqs. 11-19, factored as the paper writes them); a resonance typed as a power of a lightly damped
factor, whose expanded coefficients lose accuracy near the peak, must come from the tree (checked against
the factored formula typed here); the rounding bound is checked against the error bound it stands for,
computed term by term.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from conftest import PUMP, ROOT, paper_response

from qftopt.problem import expr as ex
from qftopt.problem import loader as pb
from qftopt.qft import family as fam

PAPER_KEYS = {"tau_m": "tau", "Km": "km", "C": "c", "m_rod": "m", "f": "f", "Ka": "ka", "Kb": "kb"}


def _tree(family: fam.PlantFamily, w: np.ndarray, which: str) -> np.ndarray:
    out = np.empty((family.size, w.size), complex)
    for i in range(family.size):
        m = family.problem.plants[family.model[i]]
        out[i] = ex.freqresp(m.tf if which == "tf" else m.disturbance, w[None, :], family.env(np.array([i])))[0]
    return out


@pytest.mark.parametrize("which", ["tf", "disturbance"])
def test_pump_responses_from_coefficients_match_the_trees(pump, which):
    family = fam.build(pump, 3)
    rows = np.arange(0, family.size, 7)  # every model, a seventh of the rows
    sub = fam.PlantFamily(pump, family.model[rows], {k: v[rows] for k, v in family.values.items()}, 0)
    w = np.geomspace(1e-3, 1e5, 1500)
    for k, m in enumerate(pump.plants):  # the coefficient route is taken for every row, not the tree's fallback
        num, den = fam._coefficients(m.tf if which == "tf" else m.disturbance,
                                     sub.env(np.nonzero(sub.model == k)[0], column=False))
        assert np.all(fam.horner_bound(num) + fam.horner_bound(den) <= fam.HORNER_RTOL)
    got = sub.response(w, which)
    np.testing.assert_allclose(got, _tree(sub, w, which), rtol=1e-12, atol=0)


def test_pump_responses_match_the_papers_factored_formulas(pump):
    family = fam.build(pump, 3)
    w = np.geomspace(1e-3, 1e5, 800)
    got = family.response(w)
    for i in range(0, family.size, 11):
        params = {PAPER_KEYS[k]: v for k, v in family.parameters_of(i).items()}
        want = paper_response(family.model_name(i), 1j * w, **params)
        np.testing.assert_allclose(got[i], want, rtol=1e-12, atol=0)


RESONANCE = """
name = "resonance"
[parameters]
zeta = { min = 0.001, max = 0.002 }
[[plants]]
tf = "1/(s**2/100 + 2*zeta*s/10 + 1)**4"
[grid]
design = { min = 1, max = 100, points = 8 }
[[specs]]
kind = "stability"
bound = 2.0
[controller]
real_poles = 1
"""


def test_a_power_of_a_lightly_damped_factor_comes_from_the_tree(write_problem):
    # expanded, (s^2/100 + 2 zeta s/10 + 1)^4 has terms ~2^4 times the factor's size where |p| ~ (2 zeta)^4: Horner's
    # relative error there is some 1e-4; the tree evaluates the factor and then the power
    problem = pb.load(write_problem(RESONANCE))
    family = fam.build(problem, 3)
    w = np.linspace(9.9, 10.1, 401)
    got = family.response(w)
    for i in range(family.size):
        z = family.values["zeta"][i]
        want = 1 / ((1j * w) ** 2 / 100 + 2 * z * 1j * w / 10 + 1) ** 4
        np.testing.assert_allclose(got[i], want, rtol=1e-13, atol=0)
    _, den = fam._coefficients(problem.plants[0].tf, family.env(column=False))
    assert np.all(fam.horner_bound(den) > fam.HORNER_RTOL)


def test_the_rounding_bound_holds_the_error_bound_term_by_term():
    # 2 k eps sum |a_i| w^i / |p(jw)|, on a dense grid, for random real polynomials with roots in both half-planes
    rng = np.random.default_rng(3)
    w = np.geomspace(1e-4, 1e4, 20001)
    for _ in range(40):
        n_real, n_pair = rng.integers(0, 4), rng.integers(0, 3)
        roots = list(rng.choice([-1, 1], n_real) * 10 ** rng.uniform(-2, 2, n_real))
        for _ in range(n_pair):
            r = 10 ** rng.uniform(-2, 2) * np.exp(1j * rng.uniform(0.55, 1.0) * np.pi)
            roots += [r, np.conj(r)]
        if not roots:
            continue
        desc = np.real(np.poly(roots))
        asc = desc[::-1]
        terms = np.abs(asc)[None, :] * w[:, None] ** np.arange(asc.size)[None, :]
        value = np.abs(np.polyval(desc, 1j * w))
        direct = 2 * asc.size * np.finfo(float).eps * np.max(terms.sum(axis=1) / value)
        assert direct <= fam.horner_bound(asc[None, :])[0] * (1 + 1e-9)


def test_check_imports_neither_scipy_nor_casadi():
    code = ("import sys; from qftopt import cli; cli.main(['check', sys.argv[1], '--no-prove']); "
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'scipy', 'casadi'}), file=sys.stderr)")
    out = subprocess.run([sys.executable, "-c", code, str(PUMP)], capture_output=True, text=True, cwd=ROOT,
                         check=False)
    assert out.stderr.strip().splitlines()[-1] == "[]", out.stderr[-400:]
