"""The paper's nonlinear four-quadrant pump-controlled actuator (Figure 2, eqs. 1-10, 13, 20).

State ``y = (w_m, p_a, p_b, x_p, v_p)``: motor speed (rev/s), chamber pressures
(Pa, absolute above tank), piston position (m, from mid-stroke) and velocity
(m/s). Inputs held between samples: the motor voltage ``u`` (V, saturated at
``u_max``) and the openings ``oy``, ``oz`` in [0, 1] of the two V1 paths.

    dw_m/dt = tau_m (K_m u - w_m)                                   (2)
    Q_1 = Q_2 = w_m V_d                                             (1)
    (V0a + Aa x)/beta dp_a/dt = Q_1 + Q_ac - Aa v                   (5)
    (V0b - Ab x)/beta dp_b/dt = -Q_1 + Q_bc + Ab v                  (6)
    m_rod dv/dt = Aa p_a - Ab p_b - f v - F_L(x) + F_stop(x, v)     (8), p_L = p_a - alpha p_b (4)
    F_L = m_L g l2 sin(theta) / (l1 cos(theta)),  theta = (x - x_theta0)/l1   (20)

The compensation flows into the chambers (Figure 2): the charge line is held at
``p_charge`` (80 psi) by the charge pump and relief valve 10. V1 connects the
line of the chamber it serves to the charge line through V2, which is the
fixed orifice of eq. (13) (both directions) in parallel with a check valve that
lets charge flow *in* freely (one-directional flow control valve):
solenoid y (p_L > 0) serves side b, solenoid z (p_L < 0) side a. Check valves
3, 4 feed each chamber from the charge line when it falls below the charge
pressure; relief valves 5, 6 dump a chamber into the charge line above
``p_relief``.

    Q_ac = oz (orifice + check)(p_c - p_a) + check(p_c - p_a) - relief(p_a)
    Q_bc = oy (orifice + check)(p_c - p_b) + check(p_c - p_b) - relief(p_b)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np
from scipy.optimize import fsolve

from .hydraulics import check, orifice, orifice_gain, relief

PSI = 6894.757  # Pa
G_ACC = 9.81  # m/s^2
GAMMA = 1.0 + 1.0 / math.sqrt(2.0)  # ROS2


@dataclass(frozen=True)
class ActuatorParams:
    """Every number of the nonlinear model. Table 1 values first, then the ones the paper does not give.

    The Table 1 values are overwritten by :func:`from_problem` with the problem file's [constants]
    and nominal [parameters]. The defaults of the rest are defended in ``docs/explanation/simulator.md``
    (the documentation's page on the simulator).
    """

    # --- Table 1 (nominal)
    Vd: float = 8e-6  # pump displacement, m^3/rev
    tau_m: float = 3.0  # servomotor rate (pole), 1/s
    Km: float = 5.8  # servomotor gain, rev/(s V)
    Aa: float = 3167e-6  # cap-side area, m^2
    alpha: float = 0.75  # Ab/Aa
    beta_e: float = 689e6  # effective bulk modulus, Pa
    C: float = 3.46e-12  # hydraulic compliance (V0a + V0b)/(2 beta_e), m^3/Pa
    m_rod: float = 10.0  # kg
    f: float = 900.0  # viscous damping, N s/m
    Cv: float = 1.6e-7  # V2 orifice flow coefficient, m^3/(sqrt(Pa) s)
    Sg: float = 0.86  # specific gravity
    l: float = 1.5  # backhoe arm, m (= l1 + l2; not used by eq. 20)
    l1: float = 0.3  # effort arm, m
    l2: float = 1.2  # load arm, m
    # --- the load
    m_L: float = 0.0  # load mass, kg
    # --- not in the paper: stated defaults
    p_charge: float = 80 * PSI  # charge pressure (paper: 80 psi), also p0 of eq. (13), Pa
    stroke: float = 0.5  # x_p in [-stroke/2, stroke/2], m
    v0a_fraction: float = 0.5  # V0a/(V0a + V0b): equal volumes make eq. (7) exact at x_p = 0
    theta_zero_position: float = 0.0  # x_p where the arm hangs vertically (theta = 0), m
    theta_limit: float = 1.4  # |theta| clipped below pi/2 so that tan stays finite, rad
    p_relief: float = 3000 * PSI  # relief valves 5, 6, Pa
    relief_gain: float = 2.3e-10  # relief override: full pump flow (4.6e-4 m^3/s) at +2 MPa, m^3/(s Pa)
    check_cv: float = 8e-7  # check valves (3, 4, V2 free flow), 5 Cv, m^3/(sqrt(Pa) s)
    check_crack: float = 5e3  # check cracking pressure (low-cracking make-up valves), Pa
    sqrt_transition: float = 500.0  # regularisation of the square-root laws, Pa
    stop_stiffness: float = 1e7  # end stops, N/m
    stop_damping: float = 2e4  # end stops, N s/m (critical for m_rod = 10 kg)
    u_max: float = 10.0  # servo drive input limit, V
    sample_rate: float = 1000.0  # controller, encoder and pressure sampling, Hz
    regression_points: int = 100  # velocity = slope of the last 100 encoder samples (0.1 s at 1 kHz)
    encoder_resolution: float = 1e-5  # m per count
    filter_tau: float = 0.01  # low-pass on p_L before the V1 sign decision, s
    valve_threshold: float | None = None  # p_L where V1 switches; None: (1 - alpha) p_charge (see switch_pressure)
    valve_hysteresis: float = 0.0  # half-width of a band around the threshold without switching, Pa
    switch_time: float = 0.015  # V1 spool travel end to end (through the closed centre), s
    substeps: int = 4  # integrator steps per sample

    @property
    def Ab(self) -> float:
        return self.alpha * self.Aa

    @property
    def switch_pressure(self) -> float:
        """p_L at which V1 changes side, Pa: ``valve_threshold``, by default (1 - alpha) p_charge.

        That is p_L with both chambers at the charge pressure, i.e. the sign of p_L measured from the
        charge pressure, (p_a - p_c) - alpha (p_b - p_c). Below it only side a can sit at the charge
        pressure (side b would need p_a < p_c, where check valve 3 opens and the charge line drives
        the piston), above it only side b: switching there changes the low side bumplessly.
        The paper's literal rule, the sign of p_a - alpha p_b, is ``valve_threshold=0``.
        """
        return (1 - self.alpha) * self.p_charge if self.valve_threshold is None else self.valve_threshold

    @property
    def V_total(self) -> float:
        """V0a + V0b = 2 beta_e C (eq. 7), m^3."""
        return 2.0 * self.beta_e * self.C

    @property
    def V0a(self) -> float:
        return self.v0a_fraction * self.V_total

    @property
    def V0b(self) -> float:
        return (1.0 - self.v0a_fraction) * self.V_total

    def chamber_compliances(self, x: float) -> tuple[float, float]:
        """((V0a + Aa x)/beta_e, (V0b - Ab x)/beta_e), m^3/Pa."""
        return (self.V0a + self.Aa * x) / self.beta_e, (self.V0b - self.Ab * x) / self.beta_e

    def load_force(self, x: float) -> float:
        """Eq. (20) with theta = (x - theta_zero_position)/l1 (the rod drives the effort arm tangentially)."""
        th = max(-self.theta_limit, min(self.theta_limit, (x - self.theta_zero_position) / self.l1))
        return self.m_L * G_ACC * self.l2 * math.sin(th) / (self.l1 * math.cos(th))

    def validate(self) -> None:
        for fl in fields(self):
            v = getattr(self, fl.name)
            if v is not None and not math.isfinite(v):
                raise ValueError(f"{fl.name} must be finite")
        positive = ("Vd", "tau_m", "Km", "Aa", "alpha", "beta_e", "C", "m_rod", "Cv", "Sg", "l1", "stroke",
                    "sample_rate", "regression_points", "encoder_resolution", "filter_tau", "switch_time",
                    "substeps", "u_max", "check_cv", "sqrt_transition")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive")
        if self.m_L < 0:
            raise ValueError("m_L must be >= 0")
        if not 0 < self.v0a_fraction < 1:
            raise ValueError("v0a_fraction must lie in (0, 1)")
        ca, cb = self.chamber_compliances(self.stroke / 2)
        ca2, cb2 = self.chamber_compliances(-self.stroke / 2)
        if min(ca, cb, ca2, cb2) <= 0:
            raise ValueError("stroke too long for the oil volumes V0a, V0b")


PROBLEM_NAMES = ("Vd", "Aa", "alpha", "Cv", "Sg", "l", "l1", "l2", "tau_m", "Km", "C", "m_rod", "f")


def from_problem(problem, **overrides) -> ActuatorParams:
    """Table 1 values from the problem's [constants] and nominal [parameters] (where they exist)."""
    env = dict(problem.constants)
    env.update({p.name: p.nominal for p in problem.parameters})
    vals = {k: float(env[k]) for k in PROBLEM_NAMES if k in env}
    vals.update(overrides)
    p = replace(ActuatorParams(), **vals)
    p.validate()
    return p


def make_rhs(p: ActuatorParams):
    """``rhs(state, u, oy, oz) -> (dstate, jdiag)``: derivatives and the diagonal of their Jacobian.

    Plain floats and tuples (the inner loop of the simulation). ``jdiag`` holds only the
    stiff, local terms (valve conductances, damping): the integrator needs no more.
    """
    tau, km, vd, aa, ab, beta = p.tau_m, p.Km, p.Vd, p.Aa, p.Ab, p.beta_e
    v0a, v0b, vmin = p.V0a, p.V0b, 0.02 * p.V_total
    m, fv, pc, cv, sg, pt = p.m_rod, p.f, p.p_charge, p.Cv, p.Sg, p.sqrt_transition
    ccv, crack, prel, krel = p.check_cv, p.check_crack, p.p_relief, p.relief_gain
    lim, kst, cst = p.stroke / 2, p.stop_stiffness, p.stop_damping
    load = p.load_force

    def side(pr: float, open_v1: float) -> tuple[float, float]:
        dp = pc - pr
        qo, go = orifice(dp, cv, sg, pt)
        qc, gc = check(dp, ccv, sg, crack, pt)
        qr, gr = relief(pr, prel, krel)
        return open_v1 * (qo + qc) + qc - qr, -(open_v1 * (go + gc) + gc) - gr  # flow in, d(flow)/d(pr)

    def rhs(y, u, oy, oz):
        w, pa, pb, x, v = y
        q1 = w * vd
        qac, dqa = side(pa, oz)
        qbc, dqb = side(pb, oy)
        ka = beta / max(v0a + aa * x, vmin)
        kb = beta / max(v0b - ab * x, vmin)
        fs, cs = 0.0, 0.0
        if x > lim:
            fs, cs = min(0.0, -kst * (x - lim) - cst * v), cst
        elif x < -lim:
            fs, cs = max(0.0, -kst * (x + lim) - cst * v), cst
        dv = (aa * pa - ab * pb - fv * v - load(x) + fs) / m
        return ((tau * (km * u - w), ka * (q1 + qac - aa * v), kb * (-q1 + qbc + ab * v), v, dv),
                (-tau, ka * dqa, kb * dqb, 0.0, -(fv + cs) / m))

    return rhs


def ros2_step(rhs, y, u, oy, oz, h):
    """One step of ROS2 (Verwer et al. 1999), a second-order L-stable Rosenbrock-W method.

    Being a W-method it keeps order 2 with any Jacobian approximation; we pass the diagonal,
    which holds the stiff valve conductances, so ``(I - gamma h J)`` is inverted elementwise.
    Written out for the five states: this is the inner loop.
    """
    gh = GAMMA * h
    (f0, f1, f2, f3, f4), (j0, j1, j2, _, j4) = rhs(y, u, oy, oz)
    w0, w1, w2, w4 = 1.0 / (1.0 - gh * j0), 1.0 / (1.0 - gh * j1), 1.0 / (1.0 - gh * j2), 1.0 / (1.0 - gh * j4)
    a0, a1, a2, a3, a4 = f0 * w0, f1 * w1, f2 * w2, f3, f4 * w4
    y0, y1, y2, y3, y4 = y
    (g0, g1, g2, g3, g4), _ = rhs((y0 + h * a0, y1 + h * a1, y2 + h * a2, y3 + h * a3, y4 + h * a4), u, oy, oz)
    b0, b1, b2, b3, b4 = (g0 - 2 * a0) * w0, (g1 - 2 * a1) * w1, (g2 - 2 * a2) * w2, g3 - 2 * a3, (g4 - 2 * a4) * w4
    return (y0 + h * (1.5 * a0 + 0.5 * b0), y1 + h * (1.5 * a1 + 0.5 * b1), y2 + h * (1.5 * a2 + 0.5 * b2),
            y3 + h * (1.5 * a3 + 0.5 * b3), y4 + h * (1.5 * a4 + 0.5 * b4))


def rest_state(p: ActuatorParams, x: float) -> tuple[tuple, float, float]:
    """The actuator held still at ``x`` by the load: (state, p_L, V1 position +1 (y) / -1 (z)).

    The low side sits at the charge pressure and V1 connects it to the charge line, so nothing
    flows. Side b is the low side only if p_L >= (1 - alpha) p_charge: with p_b = p_charge a smaller
    p_L would need p_a below the charge pressure, where check valve 3 opens.
    """
    pl = p.load_force(x) / p.Aa
    pc = p.p_charge
    side_b_low = pl >= (1 - p.alpha) * pc
    state = (0.0, pl + p.alpha * pc, pc, x, 0.0) if side_b_low else (0.0, pc, (pc - pl) / p.alpha, x, 0.0)
    return state, pl, (1.0 if pl > p.switch_pressure else -1.0)


# ---------------------------------------------------------------- small-signal model


@dataclass(frozen=True)
class OperatingPoint:
    quadrant: int  # 1..4 (Figure 3)
    velocity: float  # m/s
    force: float  # constant load force F_L, N
    u: float  # V
    state: tuple  # (w_m, p_a, p_b, v)
    p_load: float  # Pa


def steady_motion(p: ActuatorParams, velocity: float, force: float, x: float = 0.0) -> OperatingPoint:
    """Steady motion at ``velocity`` against a constant ``force`` with the piston frozen at ``x``.

    V1 takes the position that p_L = (force + f v)/Aa asks for (see ``switch_pressure``); the
    quadrant is that of Figure 3.
    """
    pl = (force + p.f * velocity) / p.Aa
    oy, oz = (1.0, 0.0) if pl > p.switch_pressure else (0.0, 1.0)
    rhs = make_rhs(replace(p, m_L=0.0))
    pc, q_ideal = p.p_charge, (p.Aa if (velocity > 0) == bool(oy) else p.Ab) * velocity
    pa0, pb0 = (pl + p.alpha * pc, pc) if oy else (pc, (pc - pl) / p.alpha)

    def res(z):
        w, pa, pb, u = z[0] * 10, z[1] * 1e6, z[2] * 1e6, z[3]
        d, _ = rhs((w, pa, pb, x, velocity), u, oy, oz)
        return [d[0] / 10, d[1] / 1e9, d[2] / 1e9, (d[4] - force / p.m_rod) / 1e3]

    z0 = [q_ideal / p.Vd / 10, pa0 / 1e6, pb0 / 1e6, q_ideal / p.Vd / p.Km]
    z, _info, ok, msg = fsolve(res, z0, full_output=True, xtol=1e-13)
    if ok != 1:
        raise RuntimeError(f"no steady motion found: {msg}")
    w, pa, pb, u = z[0] * 10, z[1] * 1e6, z[2] * 1e6, z[3]
    pl = pa - p.alpha * pb
    quad = {(True, True): 1, (True, False): 2, (False, False): 3, (False, True): 4}[
        (velocity > 0, pl > p.switch_pressure)]
    return OperatingPoint(quad, velocity, force, float(u), (w, pa, pb, velocity), float(pl))


def linearise(p: ActuatorParams, op: OperatingPoint, x: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Finite-difference (central) ``A`` (4x4) and ``B`` (4,) of (w_m, p_a, p_b, v) at ``op``, input u."""
    oy, oz = (1.0, 0.0) if op.p_load > p.switch_pressure else (0.0, 1.0)
    rhs = make_rhs(replace(p, m_L=0.0))

    def f(z, u):
        d, _ = rhs((z[0], z[1], z[2], x, z[3]), u, oy, oz)
        return np.array([d[0], d[1], d[2], d[4] - op.force / p.m_rod])

    z0 = np.asarray(op.state, dtype=float)
    steps = np.array([1e-4, 1.0, 1.0, 1e-6])  # rev/s, Pa, Pa, m/s: well inside the 500 Pa transition
    a = np.empty((4, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = steps[j]
        a[:, j] = (f(z0 + e, op.u) - f(z0 - e, op.u)) / (2 * steps[j])
    b = (f(z0, op.u + 1e-4) - f(z0, op.u - 1e-4)) / 2e-4
    return a, b


def velocity_response(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    """v(jw)/u(jw) of the linearised model, shape (n_freq,), from a scaled solve per frequency."""
    scale = np.array([10.0, 1e6, 1e6, 0.05])  # states to O(1) before the batched solve
    an = a * scale[None, :] / scale[:, None]
    bn = b / scale
    m = 1j * np.asarray(w)[:, None, None] * np.eye(4)[None] - an[None]
    x = np.linalg.solve(m, np.broadcast_to(bn, (len(w), 4))[..., None])[..., 0]
    return x[:, 3] * scale[3]


def comparable_parameters(p: ActuatorParams, op: OperatingPoint, x: float = 0.0) -> tuple[str, dict]:
    """The paper's plant for ``op``'s quadrant and the parameter values that make it comparable.

    Quadrants III, IV (P4, P3): both chambers compliant, C_a = C_b = C at mid-stroke (eq. 7 is exact
    there with equal volumes) and K_a, K_b from eq. (18)/(15) at the operating pressure.
    Quadrants I, II (P1, P2): the circuit holds the low-pressure chamber at the charge pressure, so
    p_L sees the compliance of the high-pressure chamber only. Eq. (9) (Q_b = alpha Q_a) with both
    chambers at C gives p_L the compliance C/(1 + alpha^2) instead; the two agree for
    C = (1 + alpha^2) C_a (P1) and C = (1 + alpha^2) C_b / alpha^2 (P2).
    """
    ca, cb = p.chamber_compliances(x)
    base = {"tau_m": p.tau_m, "Km": p.Km, "m_rod": p.m_rod, "f": p.f, "C": p.C,
            "Ka": 1e-9, "Kb": 1e-9}  # Ka, Kb are unused by the other models
    a2 = 1 + p.alpha**2
    if op.quadrant == 1:
        return "P1", {**base, "C": a2 * ca}
    if op.quadrant == 2:
        return "P2", {**base, "C": a2 * cb / p.alpha**2}
    if op.quadrant == 4:
        return "P3", {**base, "C": cb, "Kb": orifice_gain(op.state[2] - p.p_charge, p.Cv, p.Sg)}
    return "P4", {**base, "C": ca, "Ka": orifice_gain(op.state[1] - p.p_charge, p.Cv, p.Sg)}
