"""Issue 12: named references, open-loop unstable and delay plants checked.

Expected values come from closed forms: Routh on the unstable family's s^2 + kCs + (kCa - 2.5), the
crossing delays of K exp(-Ts)/s (stable iff K T < pi/2, a new pair of right-half-plane roots at every
K T = pi/2 + 2 pi n) and of K exp(-Ts)/(s - 1) (stable iff K > 1 and T < arccos(1/K)/sqrt(K^2 - 1)).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from qftopt.cli import main
from qftopt.errors import ProblemError
from qftopt.lti import design as dz
from qftopt.lti.tf import TF
from qftopt.problem import loader as pb
from qftopt.qft import family as fam
from qftopt.verify import delay as ds
from qftopt.verify.sampled import certify

PROBLEMS = Path(__file__).resolve().parent.parent / "problems"


def _doc(tf="k/(s + 1)", params=None, **extra):
    return {"name": "t", "parameters": params or {"k": {"min": 1.0, "max": 2.0}},
            "plants": [{"name": "P", "tf": tf}], "grid": {"design": [0.1, 1, 10]},
            "specs": [{"kind": "stability", "bound": 2.0}], **extra}


# ---------------------------------------------------------------- [[references]]


def test_references_named_and_reference_kept():
    p = pb.from_dict(_doc(reference={"controller": "2"},
                          references=[{"name": "a", "source": "x", "controller": "3/(s + 1)", "prefilter": "1"},
                                      {"name": "b", "controller": "4"}]))
    assert [r.name for r in p.references] == ["reference", "a", "b"]
    assert p.reference.name == "reference"
    assert dz.resolve(p, "reference").controller.gain == 2.0
    assert dz.resolve(p, None).controller.gain == 2.0
    g = dz.resolve(p, "a")
    assert g.name == "a" and g.controller.gain == 3.0 and g.controller.poles.size == 1
    assert dz.resolve(p, "b").controller.gain == 4.0


def test_references_without_reference_table():
    p = pb.from_dict(_doc(references=[{"name": "only", "controller": "5"}]))
    assert p.reference is not None and p.reference.name == "only"
    assert dz.resolve(p, "reference").controller.gain == 5.0


@pytest.mark.parametrize("refs, field", [
    ([{"name": "a", "controller": "1"}, {"name": "a", "controller": "2"}], "references[1].name"),
    ([{"name": "reference", "controller": "1"}], "references[0].name"),
    ([{"name": "a"}], "references[0].controller"),
    ([{"name": "a", "controller": "1", "gain": 2}], "references[0].gain"),
    ([{"name": "a", "controller": "1/(s - s)"}], "references[0].controller"),
    ([], "references"),
])
def test_references_bad_input(refs, field):
    with pytest.raises(ProblemError) as e:
        pb.from_dict(_doc(references=refs))
    assert str(e.value).startswith(field)


def test_cli_named_reference(capsys):
    assert main(["check", str(PROBLEMS / "qft_toolbox_ex1.toml"), "--design", "demo_G2"]) == 1
    assert "demo_G2" in capsys.readouterr().out
    assert main(["check", str(PROBLEMS / "qft_toolbox_ex1.toml"), "--design", "no_such_design"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no_such_design" in err[0]


# ---------------------------------------------------------------- open-loop unstable, rational


@pytest.mark.parametrize("gain", [5.18, 6.582])
def test_unstable_family_published_gains(gain):
    problem = pb.load(PROBLEMS / "unstable_family.toml")
    family = fam.build(problem, problem.grid.check_parameter_points)
    k, a = family.values["k"], family.values["a"]
    const = k * gain * a - 2.5  # Routh: s^2 + kCs + (kCa - 2.5) is stable iff kC > 0 and kCa > 2.5
    assert np.min(np.abs(const)) > 1e-2  # no grid plant near the boundary, so min_decay does not matter
    report = certify(problem, dz.resolve(problem, f"gain_{gain}"), family=family, box=False)
    assert report.unstable_plants == int(np.sum(const < 0)) > 0
    assert not report.stable and not report.ok


def test_unstable_family_static_gain_solve():
    from qftopt.synth.solve import solve

    problem = pb.load(PROBLEMS / "unstable_family.toml")
    problem = pb.Problem(**{**problem.__dict__, "reference": None, "references": ()})
    sol = solve(problem, starts=2, jobs=1, prove_time=None)
    assert sol.status == "verified" and sol.report.stable
    c = sol.design.controller.gain
    # |T(0)| = kCa/(kCa - 2.5) <= 2.1 at k = 1, a = 0.1 (the worst member) needs C >= 5.25/(1.1 * 0.1)
    assert 5.25 / 0.11 <= c <= 1.005 * 5.25 / 0.11


# ---------------------------------------------------------------- delay loops, argument principle


def _delay_family(tf, lo, hi, points, min_decay=1e-6):
    doc = _doc(tf, params={"T": {"min": lo, "max": hi}}, grid={"design": [0.1, 1, 10], "min_decay": min_decay,
                                                                "parameter_points": points})
    problem = pb.from_dict(doc)
    return problem, fam.build(problem, points)


def _count(family, controller, min_decay=1e-6):
    return ds.unstable_roots(family, controller, (np.array([1.0]), np.array([1.0])), min_decay)


def test_delay_integrator_crossings():
    # K exp(-Ts)/s: roots cross at s = +-jK when K T = pi/2 + 2 pi n, a pair each time
    _, family = _delay_family("exp(-T*s)/s", 0.3, 9.0, 30)
    count = _count(family, TF.from_coeffs([1.0], [1.0]))
    T = family.values["T"]
    expected = 2 * np.floor((T - np.pi / 2) / (2 * np.pi) + 1).clip(0)
    assert np.min(np.abs(((T - np.pi / 2) / (2 * np.pi)) % 1)) > 1e-3  # no grid T on a crossing
    assert count.roots.tolist() == expected.astype(int).tolist()
    assert set(count.roots.tolist()) == {0, 2, 4}


def test_delay_unstable_pole_closed_form():
    # 2 exp(-Ts)/(s - 1): stable iff T < arccos(1/2)/sqrt(3) = 0.6046
    _, family = _delay_family("exp(-T*s)/(s - 1)", 0.05, 1.2, 24)
    count = _count(family, TF.from_coeffs([2.0], [1.0]))
    t_crit = math.acos(0.5) / math.sqrt(3.0)
    T = family.values["T"]
    assert np.min(np.abs(T - t_crit)) > 1e-3
    assert ((count.roots == 0) == (T < t_crit)).all()
    assert (count.roots[T > t_crit] == 2).all()  # the crossing is a complex pair


def test_delay_certificate_and_screen_agree():
    problem, family = _delay_family("exp(-T*s)/s", 1.0, 2.0, 11)
    report = certify(problem, dz.Design(TF.from_coeffs([1.0], [1.0]), TF.one()), family=family, box=False)
    T = family.values["T"]
    assert report.unstable_plants == int(np.sum(T > np.pi / 2)) > 0 and not report.stable
    mr = ds.delay_max_real_part(family, TF.from_coeffs([1.0], [1.0]), problem.grid.min_decay)
    assert ((mr > 0) == (T > np.pi / 2)).all()


def test_delay_not_proper_or_mixed_delays_not_proven():
    _, family = _delay_family("exp(-T*s)/s", 0.5, 1.0, 2)
    count = _count(family, TF.from_coeffs([1.0, 1.0, 1.0], [1.0]))  # G = s^2 + s + 1: L not proper
    assert (count.roots == -1).all() and "proper" in count.why[0]
    problem, family = _delay_family("exp(-T*s)/s + exp(-2*T*s)/s", 0.5, 1.0, 2)
    report = certify(problem, dz.Design(TF.from_coeffs([1.0], [1.0]), TF.one()), family=family, box=False)
    assert not report.stable and not report.ok and "cannot be decided" in report.notes[0]


@pytest.mark.parametrize("tf, expected", [("exp(-T*s)/(s + 1)", True), ("exp(-T*s)/(s - 1)", False),
                                          ("exp(-T*s)/s + exp(-2*T*s)/s", False)])
def test_crossing_rule_sees_the_poles_of_a_delay_plant(tf, expected):
    from qftopt.synth import nyquist

    _, family = _delay_family(tf, 0.1, 0.2, 3)
    assert nyquist.applies(family, 0, 0.01) is expected
