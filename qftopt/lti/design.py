"""A design: controller G and prefilter F, read from DESIGN.json or from a problem's [reference]."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ProblemError
from ..problem.model import Problem
from ..problem.poly import NotRational
from .tf import TF


@dataclass(frozen=True)
class Design:
    """A controller G and a prefilter F, the two blocks of the 2-DOF loop u = G (F r - H y).

    ``controller`` and ``prefilter`` are :class:`qftopt.lti.tf.TF` (zero-pole-gain, continuous unless sampled);
    ``info`` is what the synthesis recorded (objective, solver statistics), written into DESIGN.json with them.
    """

    controller: TF
    prefilter: TF
    name: str = "design"
    info: dict = field(default_factory=dict, compare=False)  # objective, solver statistics, ...

    def to_dict(self) -> dict:
        return {"name": self.name, "controller": self.controller.to_dict(), "prefilter": self.prefilter.to_dict(),
                **self.info}

    def to_control(self):
        """``(G, F)`` as python-control ``TransferFunction`` objects (continuous time)."""
        return self.controller.to_control(), self.prefilter.to_control()

    @classmethod
    def from_control(cls, G, F=None, name: str = "design") -> Design:
        """A design from python-control transfer functions (SISO, continuous); ``F`` defaults to 1."""
        tfs = []
        for what, sys_ in (("controller", G), ("prefilter", F)):
            if sys_ is None:
                tfs.append(TF.one())
                continue
            if getattr(sys_, "ninputs", 1) != 1 or getattr(sys_, "noutputs", 1) != 1 or not hasattr(sys_, "num"):
                raise ProblemError(what, "expected a SISO control.TransferFunction")
            if sys_.dt not in (0, None):
                raise ProblemError(what, f"expected a continuous-time system, got dt = {sys_.dt}")
            tfs.append(_tf({"num": [float(c) for c in np.ravel(sys_.num[0][0])],
                            "den": [float(c) for c in np.ravel(sys_.den[0][0])]}, what))
        return cls(*tfs, name=name)

    def to_discrete(self, ts: float, method: str = "tustin", prewarp: float | None = None) -> Design:
        """G and F sampled every ``ts`` seconds (:func:`qftopt.lti.discrete.discretize`).

        Parameters
        ----------
        ts : sampling period, s.
        method : ``"tustin"`` (bilinear).
        prewarp : frequency (rad/s, below pi/ts) where the sampled response equals the continuous one;
            ``None``: plain Tustin, c = 2/ts.

        Returns
        -------
        Design
            Its controller and prefilter are sampled :class:`TF` (``dt = ts``): ``num``/``den`` in descending
            powers of z (``den[0] = 1``), ``sos()``, ``filter()`` and ``to_control()``.
        """
        from .discrete import discretize

        return Design(discretize(self.controller, ts, method, prewarp), discretize(self.prefilter, ts, method, prewarp),
                      name=self.name, info=self.info)


def reference(problem: Problem, name: str | None = None) -> Design:
    """The problem's ``[reference]`` (``name`` None or "reference" when it exists) or a named ``[[references]]``."""
    if name in (None, "reference") and problem.reference is not None:
        ref = problem.reference
        field = "reference" if ref.name == "reference" else "references[0]"
    else:
        found = [(i, r) for i, r in enumerate(problem.references) if r.name == name]
        if not found:
            if name in (None, "reference"):
                raise ProblemError("design", f"problem {problem.name!r} has no [reference] table: give a design (a DESIGN.json "
                                             "file, e.g. from qftopt solve)")
            raise ProblemError("design", f"{name!r} is neither a reference of problem {problem.name!r} nor a file")
        i, ref = found[0]
        field = f"references[{i - (problem.references[0].name == 'reference')}]"
    env = dict(problem.constants)
    tfs = []
    for key in ("controller", "prefilter"):
        try:
            tfs.append(_finite(TF.from_expr(getattr(ref, key), env), f"{field}.{key}"))
        except NotRational as exc:
            raise ProblemError(f"{field}.{key}", f"must be a rational function of s ({exc})") from None
    return Design(*tfs, name=ref.name)


def _read(path: str | Path) -> dict:
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ProblemError(str(path), "no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ProblemError(str(path), f"not a readable JSON design: {exc}") from None
    if not isinstance(data, dict):
        raise ProblemError(str(path), "expected a JSON object")
    return data


def load_sampling(path: str | Path) -> tuple[float, float | None] | None:
    """The ``sampling`` a design file records (``sample_time`` s, ``prewarp`` rad/s or None), or None when it
    records none (a continuous loop, or a file not written by ``qftopt solve``)."""
    d = _read(path).get("sampling")
    if d is None:
        return None
    if not isinstance(d, dict):
        raise ProblemError(f"{path}: sampling", "expected an object with sample_time and prewarp")
    values = []
    for key in ("sample_time", "prewarp"):
        v = d.get(key)
        if v is None and key == "prewarp":
            values.append(None)
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ProblemError(f"{path}: sampling.{key}", f"must be a positive number, got {v!r}")
        values.append(float(v))
    return values[0], values[1]


def load(path: str | Path) -> Design:
    """Read ``{"controller": {"num": [...], "den": [...]}, "prefilter": {...}}`` (prefilter optional)."""
    p = Path(path)
    data = _read(path)
    if "controller" not in data:
        raise ProblemError(f"{path}: controller", "missing required field")
    g = _tf(data["controller"], f"{path}: controller")
    f = _tf(data["prefilter"], f"{path}: prefilter") if "prefilter" in data else TF.one()
    return Design(g, f, name=str(data.get("name", p.stem)))


def resolve(problem: Problem, which: str | None) -> Design:
    """``reference`` (or None) -> the problem's [reference]; the name of one of its [[references]] -> that
    design; otherwise a DESIGN.json path."""
    if which in (None, "reference") or any(r.name == which for r in problem.references):
        return reference(problem, which)
    return load(which)


MAX_ORDER = 60  # zeros or poles per block: far above any QFT controller, far below a hang of the certificate
PROBE = np.array([0.37, 1.9, 13.0, 210.0, 4.1e3])  # rad/s: a design's frequency response must be finite here


def _tf(d, f: str) -> TF:
    if not isinstance(d, dict):
        raise ProblemError(f, "expected an object with num and den")
    coeffs = []
    for key in ("num", "den"):
        v = d.get(key)
        if (not isinstance(v, list) or not v
                or any(isinstance(c, bool) or not isinstance(c, (int, float)) or not math.isfinite(c) for c in v)):
            raise ProblemError(f"{f}.{key}", "expected a non-empty list of finite numbers")
        if all(c == 0 for c in v):
            raise ProblemError(f"{f}.{key}", "is identically zero")
        order = len(v) - 1 - next(i for i, c in enumerate(v) if c != 0)
        if order > MAX_ORDER:
            raise ProblemError(f"{f}.{key}", f"degree {order} is above the limit of {MAX_ORDER} (MAX_ORDER)")
        coeffs.append(v)
    try:
        with np.errstate(all="ignore"):
            tf = TF.from_coeffs(*coeffs)
    except (np.linalg.LinAlgError, ValueError, FloatingPointError):
        raise ProblemError(f, "coefficients out of floating-point range (their roots cannot be computed)") from None
    return _finite(tf, f)


def _finite(tf: TF, f: str) -> TF:
    """Reject coefficients whose gain, zeros, poles or responses overflow (e.g. 1e308 over 1e-308)."""
    if not (np.isfinite(tf.gain) and np.all(np.isfinite(tf.zeros)) and np.all(np.isfinite(tf.poles))):
        raise ProblemError(f, "coefficients out of floating-point range (gain, zeros or poles not finite)")
    with np.errstate(all="ignore"):
        g = tf.freqresp(PROBE)
    if not np.all(np.isfinite(g)):
        raise ProblemError(f, "coefficients out of floating-point range (the frequency response overflows)")
    return tf
