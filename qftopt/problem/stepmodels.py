"""T_U and T_L fitted to step-response numbers (a ``kind = "step"`` spec).

The construction is the classical one of QFT tracking models (Houpis, Rasmussen and Garcia-Sanz,
*Quantitative Feedback Theory: Fundamentals and Applications*, 2nd ed., CRC 2006, sec. 3.3 "Tracking
models"; Yaniv, *Quantitative Feedback Design of Linear and Nonlinear Control Systems*, Kluwer 1999,
sec. 2.7): the upper model is the fastest, most overshooting response the numbers allow, an underdamped
second-order model; the lower model is the slowest, an overdamped third-order model whose far poles make
the spread |T_U| / |T_L| grow with frequency, as a QFT tracking spec needs.

* Upper: T_U(s) = wn^2 / (s^2 + 2 zeta wn s + wn^2), zeta from the overshoot Mp (a fraction),
  zeta = -ln Mp / sqrt(pi^2 + ln^2 Mp) (zeta = 1 for Mp = 0), so that its peak is exactly 1 + Mp. The numbers
  bound how slow a response may be, not how fast: the upper model settles into the band at t_s / UPPER_SPEEDUP
  (and reaches 90 % by the rise time, if given), wn = max(UPPER_SPEEDUP tau_s(zeta)/t_s, tau_90(zeta)/t_r),
  with tau_s and tau_90 the settling and 90 % times of the model with wn = 1, found exactly (bracketing and
  Brent's method on the closed-form response). With both models settling at t_s there would be no room
  between them (a monotone and an underdamped response that settle at the same time have about the same
  bandwidth); the factor 2 gives the upper model twice the lower's speed, as in the classical examples, where
  the upper model settles well before the lower one.
* Lower: T_L(s) = (1 - e_ss) / ((s/sigma + 1)(s/(LOWER_POLES[1] sigma) + 1)(s/(LOWER_POLES[2] sigma) + 1)), a
  monotone response with the pole ratios of Houpis' classical T_L = 120/((s + 3)(s + 4)(s + 10)) (whose 2 %
  settling time is 1.84 s); sigma is the smallest that reaches 1 - band at the settling time and 90 % at the rise
  time.

The frequency-domain spec applies by default up to T_L's fastest pole (|T_L| about -33 dB there): above, T_L
(-60 dB/decade) says nothing about the step response, and a loop with a larger relative degree falls below it
however well it tracks. The time-domain check covers the response whatever the band.

Both models then meet the numbers: the envelope of :meth:`qftopt.problem.model.StepSpec.envelope` holds their
step responses (tests/test_timedomain.py checks it with ``scipy.signal.step``). The frequency-domain spec
|T_L| <= |T| <= |T_U| does not imply the envelope for a design's T; the certificate checks both
(:mod:`qftopt.verify.timedomain`).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ProblemError
from .model import RISE_LEVEL, StepSpec

LOWER_POLES = (1.0, 4.0 / 3.0, 10.0 / 3.0)  # T_L's poles relative to the dominant one: Houpis' 3, 4, 10
UPPER_SPEEDUP = 2.0  # T_U settles at settling_time / UPPER_SPEEDUP
GRID = 20_000  # samples of a normalised response when bracketing its crossings


def upper_step(zeta: float, tau: np.ndarray) -> np.ndarray:
    """Unit step response of wn^2/(s^2 + 2 zeta wn s + wn^2) at tau = wn t, for 0 < zeta <= 1."""
    if zeta >= 1.0:
        return 1.0 - np.exp(-tau) * (1.0 + tau)
    wd = math.sqrt(1.0 - zeta * zeta)
    return 1.0 - np.exp(-zeta * tau) * (np.cos(wd * tau) + zeta / wd * np.sin(wd * tau))


def lower_step(tau: np.ndarray) -> np.ndarray:
    """Unit step response of 1/prod(s/p_i + 1), p = LOWER_POLES, at tau = sigma t (distinct poles)."""
    p = np.asarray(LOWER_POLES)
    y = np.ones_like(np.asarray(tau, dtype=float))
    for i, pi in enumerate(p):
        a = np.prod([pj / (pj - pi) for j, pj in enumerate(p) if j != i])
        y = y - a * np.exp(-pi * np.asarray(tau, dtype=float))
    return y


def damping(overshoot: float) -> float:
    """The damping of a second-order model whose step overshoots by ``overshoot`` percent."""
    if overshoot <= 0:
        return 1.0
    ln = math.log(overshoot / 100.0)
    return -ln / math.sqrt(math.pi**2 + ln * ln)


def _last_outside(f, band: float, tau_max: float) -> float:
    """The last tau in [0, tau_max] with |f(tau) - 1| >= band (f - 1 inside the band after it)."""
    from scipy.optimize import brentq  # here: loading a problem file without a step spec needs no scipy.optimize

    tau = np.linspace(0.0, tau_max, GRID)
    out = np.nonzero(np.abs(f(tau) - 1.0) >= band)[0]
    k = int(out[-1])
    if k == GRID - 1:
        raise ValueError("the response has not settled by tau_max")
    g = lambda x: abs(float(f(np.array([x]))[0]) - 1.0) - band
    return brentq(g, tau[k], tau[k + 1], xtol=1e-14 * tau_max)


def _first_reaching(f, level: float, tau_max: float) -> float:
    """The first tau in [0, tau_max] where f reaches ``level``."""
    from scipy.optimize import brentq

    tau = np.linspace(0.0, tau_max, GRID)
    k = int(np.argmax(f(tau) >= level))
    g = lambda x: float(f(np.array([x]))[0]) - level
    return brentq(g, tau[k - 1], tau[k], xtol=1e-14 * tau_max)


def fit(step: StepSpec, path: str) -> tuple[str, str, float]:
    """The texts of T_U and T_L (expressions in s) fitted to ``step``, and the top of the spec's default band (rad/s):
    T_L's fastest pole; ``path`` names the spec in errors."""
    band, e_ss = step.settling_band / 100.0, step.steady_state_error / 100.0
    if step.rise_time is not None and step.rise_time >= step.settling_time:
        raise ProblemError(f"{path}.rise_time", "must be below settling_time")
    if e_ss >= band:
        raise ProblemError(f"{path}.steady_state_error", "must be below settling_band")
    zeta = damping(step.overshoot)
    upper = lambda tau: upper_step(zeta, tau)
    decay = zeta if zeta < 1 else 0.5  # e^{-tau} (1 + tau) < e^{-tau/2} * 2
    tau_max = (math.log(4.0 / band) + 1.0) / decay + 10.0
    wn = UPPER_SPEEDUP * _last_outside(upper, band, tau_max) / step.settling_time
    if step.rise_time is not None:
        wn = max(wn, _first_reaching(upper, RISE_LEVEL, tau_max) / step.rise_time)
    low_max = 10.0 * math.log(4.0 / band) + 10.0
    sigma = _first_reaching(lower_step, (1.0 - band) / (1.0 - e_ss), low_max) / step.settling_time
    if step.rise_time is not None:
        sigma = max(sigma, _first_reaching(lower_step, RISE_LEVEL / (1.0 - e_ss), low_max) / step.rise_time)
    _check_order(zeta, wn, sigma, 1.0 - e_ss, path)
    upper_text = f"{wn * wn!r} / (s**2 + {2 * zeta * wn!r}*s + {wn * wn!r})"
    poles = "*".join(f"(s/{p * sigma!r} + 1)" for p in LOWER_POLES)
    return upper_text, f"{1.0 - e_ss!r} / ({poles})", LOWER_POLES[-1] * sigma


def _check_order(zeta: float, wn: float, sigma: float, dc: float, path: str) -> None:
    """The models must leave room for a design: |T_U| > |T_L| at every frequency (else no T fits between)."""
    w = np.geomspace(1e-3 * min(wn, sigma), 1e3 * max(wn, sigma), 4000)
    s = 1j * w
    up = np.abs(wn * wn / (s * s + 2 * zeta * wn * s + wn * wn))
    lo = np.abs(dc / np.prod([s / (p * sigma) + 1 for p in LOWER_POLES], axis=0))
    bad = np.nonzero(up <= lo)[0]
    if bad.size:
        raise ProblemError(path, f"the step numbers give |T_U| <= |T_L| at {w[bad[0]]:.3g} rad/s (T_U from the "
                                 "overshoot and settling time, T_L from the settling and rise times): no response "
                                 "fits between; allow more overshoot, or a longer rise time")
