"""Shared fixtures and helpers: the founding problem, its plant family, a helper that writes problem files, the
command line run in-process, and independent evaluations of the paper's and toolbox example 2's loops."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import numpy as np
import pytest

from qftopt import cli
from qftopt.problem import loader as pb
from qftopt.qft import family as fam

ROOT = Path(__file__).resolve().parents[1]
PUMP = ROOT / "problems" / "pump_actuator.toml"
EX2 = ROOT / "problems" / "qft_toolbox_ex2.toml"


def run_cli(args: list[str]) -> tuple[int, str, str]:
    """``qftopt ARGS`` in-process: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(args)
    return code, out.getvalue(), err.getvalue()


def ex2_peaks(design: dict) -> tuple[float, float]:
    """max |L/(1+L)| and max |1/(1+L)| of a DESIGN.json on toolbox example 2, P = k a/(s(s+a)), over k, a in
    [1, 10] (13 x 13 grid) and 20000 frequencies: an independent check of its margin and sensitivity specs."""
    w = np.geomspace(0.01, 1e5, 20000)
    G = np.polyval(design["controller"]["num"], 1j * w) / np.polyval(design["controller"]["den"], 1j * w)
    k, a = np.meshgrid(np.geomspace(1, 10, 13), np.geomspace(1, 10, 13))
    P = (k.ravel() * a.ravel())[:, None] / (1j * w * (1j * w + a.ravel()[:, None]))
    L = G * P
    return float(np.abs(L / (1 + L)).max()), float(np.abs(1 / (1 + L)).max())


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
