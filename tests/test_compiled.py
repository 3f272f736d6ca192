"""Compiled NLP pair functions: the same values and Jacobians as CasADi's virtual machine, a cache that a second
solve reads without compiling, and a fallback with one line on stderr when no compiler works."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from qftopt.synth import compiled, nlp
from qftopt.synth.nlp import DATA_ROWS, Row
from qftopt.synth.structure import Layout


@pytest.fixture
def fresh(tmp_path, monkeypatch):
    """An empty cache folder and no library loaded in this process yet."""
    monkeypatch.setenv("QFTOPT_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv("QFTOPT_COMPILE", raising=False)
    monkeypatch.setattr(compiled, "_loaded", {})
    monkeypatch.setattr(compiled, "_broken", False)
    return tmp_path


def _inputs(layout: Layout, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A design inside the box and the data of n pairs: frequencies 0.1..10 rad/s, plants of any phase."""
    rng = np.random.default_rng(seed)
    lo, hi = layout.bounds()
    x = lo + (hi - lo) * rng.uniform(0.3, 0.7, lo.size)
    x[0] = rng.uniform(-2.0, 2.0)  # a moderate gain, so that no log underflows
    d = np.zeros((DATA_ROWS, n))
    d[Row.W] = np.geomspace(0.1, 10.0, n)
    d[Row.P_RE], d[Row.P_IM] = rng.normal(size=n), rng.normal(size=n)
    d[Row.H_RE] = 1.0
    d[Row.UPPER], d[Row.LOWER] = 0.5, -0.5
    return x, d


@pytest.mark.skipif(compiled.compiler() is None, reason="no C compiler")
def test_compiled_values_and_jacobian_match_the_virtual_machine_and_finite_differences(fresh, pump):
    layout = Layout.of(pump.controller, pump.prefilter)
    f = nlp._pair_function(layout, "tracking", False)
    (fast,) = compiled.functions([f], [True])
    assert fast is not f and len(list(fresh.glob("*.so")) + list(fresh.glob("*.dll"))) == 1
    x, d = _inputs(layout, 7)
    vm = np.asarray(f.map(7)(x, d))
    assert np.allclose(np.asarray(fast.map(7)(x, d)), vm, rtol=1e-12, atol=1e-12)
    # the compiled Jacobian (through map, as IPOPT's jac_g takes it) against central differences of the VM's values
    X = ca.MX.sym("x", x.size)
    jac = ca.Function("j", [X], [ca.jacobian(ca.vec(fast.map(7)(X, ca.DM(d))), X)])
    got = np.asarray(jac(x))
    h = 1e-6
    fd = np.stack([(np.asarray(f.map(7)(x + h * e, d)) - np.asarray(f.map(7)(x - h * e, d))).ravel(order="F") / (2 * h)
                   for e in np.eye(x.size)], axis=1)
    assert got.shape == fd.shape
    assert np.allclose(got, fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max())


@pytest.mark.skipif(compiled.compiler() is None, reason="no C compiler")
def test_a_second_process_loads_the_library_without_compiling(fresh, pump, monkeypatch, capsys):
    layout = Layout.of(pump.controller, pump.prefilter)
    f = nlp._pair_function(layout, "sensitivity", False)
    compiled.functions([f], [True])
    monkeypatch.setattr(compiled, "_loaded", {})  # as in a new process
    monkeypatch.setenv("CC", "no-such-compiler-qftopt")  # compiling now would fail
    (again,) = compiled.functions([f], [True])
    assert again is not f
    x, d = _inputs(layout, 3, seed=1)
    assert np.allclose(np.asarray(again.map(3)(x, d)), np.asarray(f.map(3)(x, d)), rtol=1e-12)
    assert capsys.readouterr().err == ""


def test_no_compiler_falls_back_to_the_virtual_machine_with_one_line(fresh, pump, monkeypatch, capsys):
    monkeypatch.setenv("CC", "no-such-compiler-qftopt")
    layout = Layout.of(pump.controller, pump.prefilter)
    fns = [nlp._pair_function(layout, kind, False) for kind in ("stability", "sensitivity")]
    assert compiled.functions(fns, [True, True]) == fns
    assert compiled.functions(fns, [True, True]) == fns
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "virtual machine" in err[0]


def test_small_blocks_are_not_compiled_and_compilation_can_be_switched_off(fresh, pump, monkeypatch):
    layout = Layout.of(pump.controller, pump.prefilter)
    f = nlp._pair_function(layout, "stability", False)
    assert compiled.functions([f], [False]) == [f]
    monkeypatch.setenv("QFTOPT_COMPILE", "0")
    assert compiled.functions([f], [True]) == [f]
    assert not any(fresh.iterdir())
