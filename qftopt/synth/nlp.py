"""One nonlinear program on a working set of (plant, frequency) pairs, built with CasADi, solved by IPOPT.

Every spec becomes, at each of its working pairs, the constraint

    log |f(jw)|^2 - log |bound(jw)|^2 <= -margin

with ``f = specs.closed_loop(kind, ...)`` evaluated on CasADi pairs, so the
NLP uses the very formula the certifier uses. Tracking gives two
constraints per pair, ``log|T|^2`` below ``log|T_U|^2`` and above ``log|T_L|^2``,
with ``T = F G P / (1 + G P H)``: the controller and the prefilter are
variables of one joint program (two degrees of freedom). A tracking spec in
``mode = "spread"`` gives instead, for a pair of plants (i, k) at one frequency,

    |log |T0_i|^2 - log |T0_k|^2|  <=  log |T_U|^2 - log |T_L|^2 - margin,

T0 the tracking function with F = 1 (the classical QFT spread bound; the
prefilter is fitted afterwards, :mod:`.spreadmode`). Log-squared
magnitudes keep constraints of very different sizes at a common scale.

The constraint of one pair is a CasADi Function of (x, data); ``Function.map``
applies it to every pair at once, so the graph size does not grow with the
working set and there is no Python loop over plants. The pair function depends
on the structure only, so its compiled code (:mod:`.compiled`) serves every
round, start and later solve.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..problem.cplx import Pair, abs2
from ..qft.specs import Loop, closed_loop
from . import compiled, nyquist
from .structure import Layout


class Row:
    """The rows of a working pair's data column (a block's ``data`` is (DATA_ROWS, n_pairs))."""

    W = 0  # frequency, rad/s
    P_RE, P_IM = 1, 2  # the plant's response
    H_RE, H_IM = 3, 4  # the sensor's
    PD_RE, PD_IM = 5, 6  # the disturbance path's (disturbance specs)
    UPPER, LOWER = 7, 8  # log|bound|^2 (tracking: log|T_U|^2, log|T_L|^2); side: the phase level (rad), the side
    PHASE = 9  # unwrapped phase of P H, rad (Nyquist and side conditions)
    Q_RE, Q_IM = 10, 11  # the second plant's response (spread: a pair of plants at one frequency)


DATA_ROWS = 12
TINY = 1e-300  # keeps log|f|^2 finite where |f| underflows
# a block of at least this many pairs has its pair function compiled if it is not cached yet. A compilation costs
# 0.3-0.9 s once per structure and kind (then every round, start and solve loads it); the compiled Jacobian saves
# about 7 us per pair and evaluation (the pump's first round: 31 -> 6.3 ms per Jacobian of 3573 constraints, 30-40
# evaluations a round), so a block of this size repays it within a few rounds; smaller blocks cost little anyway
COMPILE_MIN_PAIRS = 100
WARM_START = {
    "ipopt.warm_start_init_point": "yes",
    "ipopt.mu_init": 1e-4,
    "ipopt.warm_start_bound_push": 1e-6,
    "ipopt.warm_start_slack_bound_push": 1e-6,
    "ipopt.warm_start_mult_bound_push": 1e-6,
}
IPOPT_OPTIONS = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "print_time": False,
    "ipopt.max_iter": 150,  # an iteration cap, not a time cap, so that results do not depend on the load
    "ipopt.tol": 1e-8,
    "ipopt.acceptable_tol": 1e-6,
    "ipopt.acceptable_iter": 5,
    "ipopt.mu_strategy": "adaptive",
    "ipopt.constr_viol_tol": 1e-7,
    "ipopt.hessian_approximation": "limited-memory",
    # AMD ordering of the KKT system (a few variables against thousands of constraints): the automatic choice
    # (which behaves like QAMD here) spent 2.6x the CPU time in MUMPS for the same iterates (the pump's round:
    # linear algebra 1.16 -> 0.44 s, the whole IPOPT call 1.62 -> 0.89 s; the same x to 1e-12)
    "ipopt.mumps_pivot_order": 0,
}


@dataclass
class SpecBlock:
    """Data of one spec's working pairs: ``data`` has shape (DATA_ROWS, n_pairs)."""

    kind: str
    data: np.ndarray
    noise_objective: bool = False  # the epigraph rows of minimize = "noise_effort"

    @property
    def n(self) -> int:
        return self.data.shape[1]


@dataclass
class NLPResult:
    x: np.ndarray
    objective: float
    status: str  # IPOPT's return status
    success: bool
    iterations: int
    seconds: float
    build_seconds: float
    max_violation: float  # largest constraint value (log-squared units) at x, incl. the margin
    lam_g: list[np.ndarray]  # constraint multipliers, one array per block (for warm starts)
    lam_x: np.ndarray
    slack: list[np.ndarray]  # per block, each constraint's bound minus its value at x (log-squared units)


def mapped(layout: Layout, blocks: list[SpecBlock]) -> list[ca.Function]:
    """Each block's pair function mapped over its pairs: compiled when it is cached or the block is large."""
    fns = compiled.functions([_pair_function(layout, b.kind, b.noise_objective) for b in blocks],
                             [b.n >= COMPILE_MIN_PAIRS for b in blocks])
    return [f.map(b.n, "serial") for f, b in zip(fns, blocks)]


@functools.lru_cache(maxsize=64)
def _pair_function(layout: Layout, kind: str, epigraph: bool) -> ca.Function:
    n = layout.size + int(epigraph)
    x = ca.SX.sym("x", n)
    d = ca.SX.sym("d", DATA_ROWS)
    s = Pair(0.0, d[Row.W])
    loop = Loop(P=Pair(d[Row.P_RE], d[Row.P_IM]), G=layout.controller.evaluate(x, s),
                F=layout.prefilter.evaluate(x, s), H=Pair(d[Row.H_RE], d[Row.H_IM]), Pd=Pair(d[Row.PD_RE], d[Row.PD_IM]))
    if kind == "nyquist":
        la = ca.log(abs2(loop.L) + TINY)
        v = d[Row.PHASE] + layout.controller.phase(x, d[Row.W]) + np.pi
        return ca.Function("g_nyquist", [x, d], [nyquist.excess(la, v)])
    if kind == "side":  # the crossing's phase level (rad) in Row.UPPER, its side (+1 or -1) in Row.LOWER
        la = ca.log(abs2(loop.L) + TINY)
        v = d[Row.PHASE] + layout.controller.phase(x, d[Row.W]) - d[Row.UPPER]
        return ca.Function("g_side", [x, d], [nyquist.side_excess(la, v, d[Row.LOWER])])
    if kind == "spread":  # the two plants' T0 = G P/(1 + G P H): no prefilter variable enters
        la = ca.log(abs2(closed_loop("tracking", Loop(P=loop.P, G=loop.G, F=1.0, H=loop.H))) + TINY)
        lb = ca.log(abs2(closed_loop("tracking", Loop(P=Pair(d[Row.Q_RE], d[Row.Q_IM]), G=loop.G, F=1.0,
                                                      H=loop.H))) + TINY)
        gap = d[Row.UPPER] - d[Row.LOWER]
        return ca.Function("g_spread", [x, d], [ca.vertcat(la - lb - gap, lb - la - gap)])
    la = ca.log(abs2(closed_loop(kind, loop)) + TINY)
    if epigraph:
        out = la - x[n - 1]
    elif kind == "tracking":
        out = ca.vertcat(la - d[Row.UPPER], d[Row.LOWER] - la)
    else:
        out = la - d[Row.UPPER]
    return ca.Function(f"g_{kind}", [x, d], [out])


def objective_expr(layout: Layout, minimize: str, x, frequency: float | None, x_ref: np.ndarray | None):
    """The objective on the NLP vector (NumPy or CasADi). noise_effort uses the epigraph variable."""
    if minimize == "hf_gain":
        return layout.controller.log_hf_gain(x)
    if minimize == "gain_at":
        return 0.5 * ca.log(abs2(layout.controller.evaluate(x, Pair(0.0, frequency))))
    if minimize == "noise_effort":
        return 0.5 * x[layout.size]
    if minimize == "nearest_reference":
        dx = x[: layout.size] - x_ref
        return ca.dot(dx, dx)
    raise ValueError(minimize)


def solve(layout: Layout, blocks: list[SpecBlock], x0: np.ndarray, minimize: str, *, margin: float,
          frequency: float | None = None, x_ref: np.ndarray | None = None,
          warm: tuple[list[np.ndarray], np.ndarray] | None = None, trust: float | None = None,
          fixed: slice | None = None, share: float = 0.05) -> NLPResult:
    """Solve the NLP on the working set in ``blocks`` from ``x0`` (warm start).

    Parameters
    ----------
    margin : constraints hold with this much to spare (log-squared units), so that the
        dense certificate, which has no margin, passes between working points.
    share : a tracking constraint's margin is at most this fraction of the window between its bounds.
    warm : multipliers of the constraints (one array per block, in the order of the block's constraints, and
        of the bounds), e.g. a previous solve's for the pairs it shares with this one (:mod:`.exchange`); a
        block's array shorter than its constraints is padded with zeros at its end (new pairs).
    trust : if given, every variable stays within this distance of ``x0`` (log units; a quarter of it for
        dampings): a trust region for a round that follows one which left the stable region.
    fixed : variables held at ``x0`` (spread mode: the prefilter's, which no constraint involves).
    """
    t0 = time.perf_counter()
    epigraph = minimize == "noise_effort"
    n = layout.size + int(epigraph)
    x = ca.MX.sym("x", n)
    gg, ub = _constraints(layout, blocks, x, margin, share)
    lbx, ubx = layout.bounds()
    x0 = layout.clip(np.asarray(x0, dtype=float)[: layout.size])
    if trust is not None:
        step = np.where([name.endswith("damping") for name in layout.names()], trust / 4, trust)
        lbx, ubx = np.maximum(lbx, x0 - step), np.minimum(ubx, x0 + step)
    if fixed is not None:
        lbx, ubx = lbx.copy(), ubx.copy()
        lbx[fixed], ubx[fixed] = x0[fixed], x0[fixed]
    if epigraph:
        lbx, ubx = np.append(lbx, -200.0), np.append(ubx, 200.0)
        x0 = np.append(x0, _epigraph_start(layout, blocks, x0))
    obj = objective_expr(layout, minimize, x, frequency, x_ref)
    sizes = [u.size for u in ub]
    args = {"x0": x0, "lbx": lbx, "ubx": ubx, "lbg": -np.inf, "ubg": np.concatenate(ub)}
    options = dict(IPOPT_OPTIONS)
    if warm is not None:
        lam = [np.concatenate([old[:n], np.zeros(max(0, n - old.size))]) for old, n in zip(warm[0], sizes)]
        args.update(lam_g0=np.concatenate(lam), lam_x0=warm[1][: x0.size])
        options.update(WARM_START)
    return _run(x, obj, gg, args, options, sizes, t0)


def _constraints(layout: Layout, blocks: list[SpecBlock], x, margin: float, share: float):
    """All working-pair constraints as one vector, and their upper bounds per block."""
    g, ub = [], []
    fns = iter(mapped(layout, [b for b in blocks if b.n]))  # in block order
    for b in blocks:
        if b.n == 0:
            ub.append(np.zeros(0))
            continue
        gk = next(fns)(x if b.noise_objective else x[: layout.size], ca.DM(b.data))  # the epigraph variable is last
        g.append(ca.vec(gk))
        ub.append(np.zeros(gk.numel()) if b.noise_objective else -_margins(b, margin, share))
    for block in (layout.controller, layout.prefilter):  # linear bounds on lim s^r G(s)
        if block.structure.max_hf_gain is not None:
            g.append(block.log_hf_gain(x) - np.log(block.structure.max_hf_gain))
            ub.append(np.zeros(1))
    return ca.vertcat(*g), ub


def _run(x, obj, gg, args, options, sizes, t0) -> NLPResult:
    solver = ca.nlpsol("qft", "ipopt", {"x": x, "f": obj, "g": gg}, options)
    t1 = time.perf_counter()
    sol = solver(**args)
    stats = solver.stats()
    xs = np.asarray(sol["x"]).ravel()
    gv = np.asarray(sol["g"]).ravel() - args["ubg"]
    return NLPResult(
        x=xs, objective=float(sol["f"]), status=str(stats.get("return_status")), success=bool(stats.get("success")),
        iterations=int(stats.get("iter_count", 0)), seconds=time.perf_counter() - t1, build_seconds=t1 - t0,
        max_violation=float(gv.max()) if gv.size else -np.inf,
        lam_g=np.split(np.asarray(sol["lam_g"]).ravel(), np.cumsum(sizes)[:-1]),
        lam_x=np.asarray(sol["lam_x"]).ravel(), slack=np.split(-gv, np.cumsum(sizes)[:-1]),
    )


def rows_per_pair(b: SpecBlock) -> int:
    """Constraints per working pair of ``b`` (tracking and spread: an upper and a lower one), contiguous in the
    NLP's constraint vector."""
    return 2 if b.kind in ("tracking", "spread") and not b.noise_objective else 1


def _margins(b: SpecBlock, margin: float, share: float) -> np.ndarray:
    """Per-constraint margins in the order of ``ca.vec`` of the mapped output.

    Tracking bounds close in on each other at low frequency (|T_U|, |T_L| -> 1), so the
    margin there is at most ``share`` of the gap between them.
    """
    if b.kind in ("nyquist", "side"):
        return np.zeros(b.n)
    if rows_per_pair(b) == 1:
        return np.full(b.n, margin)
    m = np.minimum(margin, share * (b.data[Row.UPPER] - b.data[Row.LOWER]))
    return np.repeat(m, 2)


def _epigraph_start(layout: Layout, blocks: list[SpecBlock], x0: np.ndarray) -> float:
    vals = [-100.0]
    for b in blocks:
        if b.noise_objective and b.n:
            f = _pair_function(layout, b.kind, False).map(b.n, "serial")
            vals.append(float(np.max(np.asarray(f(x0, ca.DM(b.data))))))
    return max(vals) + 1e-3
