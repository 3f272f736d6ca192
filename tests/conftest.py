"""Shared fixtures: the founding problem, its plant family, and a helper that writes problem files."""

from __future__ import annotations

from pathlib import Path

import pytest

from qftopt.problem import loader as pb
from qftopt.qft import family as fam

ROOT = Path(__file__).resolve().parents[1]
PUMP = ROOT / "problems" / "pump_actuator.toml"


@pytest.fixture(scope="session")
def pump_path() -> Path:
    return PUMP


@pytest.fixture(scope="session")
def pump() -> pb.Problem:
    return pb.load(PUMP)


@pytest.fixture(scope="session")
def pump_family(pump) -> fam.PlantFamily:
    return fam.build(pump)


@pytest.fixture
def write_problem(tmp_path):
    """Write TOML text to a file in tmp_path and return its path."""

    def write(text: str, name: str = "problem.toml") -> Path:
        p = tmp_path / name
        p.write_text(text, encoding="utf-8")
        return p

    return write


# ---------------------------------------------------------------- the paper, typed independently of the TOML
# Table 1 constants and eqs. (11), (12), (16), (19). Coefficients in descending powers of s.
VD, AA, ALPHA = 8e-6, 3167e-6, 0.75


def paper_plant(model: str, tau, km, c, m, f, ka=None, kb=None):
    """``(num, den_h, tau)``: P(s) = num(s) / ((s + tau) den_h(s)), coefficient lists (may hold arrays).

    The hydraulic factor den_h is the square or curly bracket of the paper's equation.
    """
    a2 = 1 + ALPHA**2
    gain = VD * tau * km
    if model in ("P1", "P2"):  # eqs. (11) and (12)
        num = [a2 * AA * gain / (1.0 if model == "P1" else ALPHA)]
        den = [m * c, c * f, a2 * AA**2]
    elif model == "P3":  # eq. (16), quadrant IV, Kb
        num = [(1 + ALPHA) * AA * c * gain, AA * kb * gain]
        den = [m * c**2, m * c * kb + f * c**2, f * c * kb + a2 * AA**2 * c, kb * AA**2]
    elif model == "P4":  # eq. (19), quadrant III, Ka
        num = [(1 + ALPHA) * AA * c * gain, ALPHA * AA * ka * gain]
        den = [m * c**2, m * c * ka + f * c**2, f * c * ka + a2 * AA**2 * c, ALPHA**2 * ka * AA**2]
    else:
        raise KeyError(model)
    return num, den, tau


def horner(coeffs, s):
    """Evaluate descending coefficients (scalars or arrays that broadcast with s)."""
    out = 0.0 * s
    for a in coeffs:
        out = out * s + a
    return out


def paper_response(model: str, s, **params):
    num, den, tau = paper_plant(model, **params)
    return horner(num, s) / ((s + tau) * horner(den, s))


def notebook_builder():
    """``notebooks/build_notebooks.py`` as a module: the notebooks' cells and the problem files they write."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("build_notebooks", ROOT / "notebooks" / "build_notebooks.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod
