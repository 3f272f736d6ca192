"""Enclosures of a controller shape's frequency response over boxes of its corner frequencies and dampings.

The controller of a structure is written ``G = c G1(s)``, ``c > 0`` the quantity an objective minimises and
``G1`` the *shape*, a product of factors of disjoint variables:

    hf_gain  (c = k_hf = lim s^r G):  G1 = s^-n_i prod(s + z) / prod(s + p)
                                           * prod(s^2 + 2 zeta w s + w^2) [zero pairs] / prod(...) [pole pairs]
    gain_at  (c = |G(j w_o)|):        G1 = the same product divided by its magnitude at w_o.

For a box of the shape variables (``log z``, ``log p``, ``log w``, ``zeta``: the NLP's own coordinates, without
the gain) and a frequency interval [w_a, w_b] (a point, or a cell reaching 0 or infinity), :func:`enclose`
returns an interval of the phase of G1(jw) and one of log|G1(jw)|. Each factor's range over its own variables
and the frequency cell is exact: a real factor's phase and magnitude are monotone in its corner and in w; a
pair's phase rises with w and is monotone in zeta on either side of its frequency, so its extremes over the
box are at corners; a pair's |.|^2 = (t - u)^2 + 4 zeta^2 t u (t = w_n^2, u = w^2) rises with zeta and is
jointly convex in (t, u), so its minimum is where the gradient vanishes, clipped to the box, and its maximum
at a vertex. A sum of functions of disjoint variables has the sum of their ranges. Only the gain_at ratio of
a pair is enclosed as the difference of two ranges, which is wider than the range but shrinks with the box.
"""

from __future__ import annotations

import numpy as np

from ..problem.model import Structure

WIDEN = 1e-9  # rad and log units: the enclosures are widened by this much against round-off


def dimension(st: Structure) -> int:
    """Number of shape variables: a log corner per real zero and pole, (log w, zeta) per pair."""
    return st.real_zeros + st.real_poles + 2 * (st.complex_zeros + st.complex_poles)


def root_box(st: Structure) -> tuple[np.ndarray, np.ndarray]:
    """The structure's box in shape coordinates, (lo, hi) of shape (dimension,)."""
    lo_w, hi_w = np.log(st.box[0]), np.log(st.box[1])
    pairs = st.complex_zeros + st.complex_poles
    lo = [lo_w] * (st.real_zeros + st.real_poles) + [lo_w, st.damping[0]] * pairs
    hi = [hi_w] * (st.real_zeros + st.real_poles) + [hi_w, st.damping[1]] * pairs
    return np.asarray(lo, float), np.asarray(hi, float)


def groups(st: Structure) -> list[list[int]]:
    """Columns of the variables that are interchangeable (real zeros, real poles, zero pairs' and pole pairs'
    frequencies): a design and its permutation are one controller, so a box may ask them sorted."""
    nz, npl, cz = st.real_zeros, st.real_poles, st.complex_zeros
    first_pair = nz + npl
    return [list(range(nz)), list(range(nz, nz + npl)),
            [first_pair + 2 * j for j in range(cz)],
            [first_pair + 2 * (cz + j) for j in range(st.complex_poles)]]


def _real(v_lo, v_hi, w_a, w_b, w_ref):
    """Ranges of the phase, of log|jw + z| and of log|jw + z| - log w (bounded as w -> infinity), for z = exp(v)
    in the box and w in [w_a, w_b]; both magnitudes less log|j w_ref + z| when ``w_ref`` is finite. Arrays
    broadcast: v (n, 1), w (1, n_freq)."""
    z_lo, z_hi = np.exp(v_lo), np.exp(v_hi)
    ph = (np.arctan2(w_a, z_hi), np.arctan2(w_b, z_lo))  # rising in w, falling in z

    def ref(z):
        return 0.0 if np.isinf(w_ref) else 0.5 * np.log(w_ref * w_ref + z * z)

    def mag(w, z):
        with np.errstate(over="ignore"):
            return 0.5 * np.log(w * w + z * z) - ref(z)

    def reduced(w, z):
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            return 0.5 * np.log1p((z / w) ** 2) - ref(z)

    # each is monotone in w (rising, falling) and monotone in z for each w
    return ph, (np.minimum(mag(w_a, z_lo), mag(w_a, z_hi)), np.maximum(mag(w_b, z_lo), mag(w_b, z_hi))), \
        (np.minimum(reduced(w_b, z_lo), reduced(w_b, z_hi)), np.maximum(reduced(w_a, z_lo), reduced(w_a, z_hi)))


def _pair_phase(wn, zeta, w):
    """arg((jw)^2 + 2 zeta wn jw + wn^2) in [0, pi], with the limits at w = 0 and w = infinity."""
    with np.errstate(invalid="ignore", over="ignore"):
        ph = np.arctan2(2.0 * zeta * wn * w, wn * wn - w * w)
    return np.where(np.isinf(w), np.pi, np.where(w == 0, 0.0, ph))


def _m2(t, u, zeta):
    with np.errstate(invalid="ignore", over="ignore"):
        out = (t - u) ** 2 + 4.0 * zeta * zeta * t * u
    return np.where(np.isinf(u), np.inf, out)


def _pair_m2_range(t_lo, t_hi, z_lo, z_hi, u_a, u_b):
    """Exact range of (t - u)^2 + 4 zeta^2 t u over the box: rising in zeta; jointly convex in (t, u), whose
    minimum over u of the minimum over t is at u = b t_lo, b = 1 - 2 zeta^2 (then t = clip(b u))."""
    b = 1.0 - 2.0 * z_lo * z_lo
    u = np.clip(b * t_lo, u_a, u_b)
    t = np.clip(b * u, t_lo, t_hi)
    hi = np.maximum.reduce([_m2(tt, uu, z_hi) for tt in (t_lo, t_hi) for uu in (u_a, u_b)])
    return _m2(t, u, z_lo), hi


def _reduced_range(t_lo, t_hi, z_lo, z_hi, u_a, u_b):
    """Exact range of (v - 1)^2 + 4 zeta^2 v, v = t/u = (wn/w)^2 (a pair's |.|^2 / w^4): rising in zeta,
    convex in v, whose range over the box is [t_lo/u_b, t_hi/u_a]."""
    with np.errstate(divide="ignore", invalid="ignore"):
        v_lo, v_hi = np.where(np.isinf(u_b), 0.0, t_lo / u_b), np.where(u_a == 0, np.inf, t_hi / u_a)
    f = lambda v, z: np.where(np.isinf(v), np.inf, (v - 1.0) ** 2 + 4.0 * z * z * v)
    return f(np.clip(1.0 - 2.0 * z_lo * z_lo, v_lo, v_hi), z_lo), np.maximum(f(v_lo, z_hi), f(v_hi, z_hi))


def _pair(v_lo, v_hi, z_lo, z_hi, w_a, w_b, w_ref):
    """Ranges of the phase, of log|(jw)^2 + 2 zeta wn jw + wn^2| and of that less 2 log w, wn = exp(v); both
    magnitudes less the pair's log-magnitude at ``w_ref`` when that is finite."""
    wn_lo, wn_hi = np.exp(v_lo), np.exp(v_hi)
    lows = [_pair_phase(wn, z, w_a) for wn in (wn_lo, wn_hi) for z in (z_lo, z_hi)]
    highs = [_pair_phase(wn, z, w_b) for wn in (wn_lo, wn_hi) for z in (z_lo, z_hi)]
    ph = (np.minimum.reduce(lows), np.maximum.reduce(highs))
    t_lo, t_hi = wn_lo * wn_lo, wn_hi * wn_hi
    u_a, u_b = w_a * w_a, w_b * w_b
    with np.errstate(divide="ignore", over="ignore"):
        m_lo, m_hi = (0.5 * np.log(m) for m in _pair_m2_range(t_lo, t_hi, z_lo, z_hi, u_a, u_b))
        d_lo, d_hi = (0.5 * np.log(m) for m in _reduced_range(t_lo, t_hi, z_lo, z_hi, u_a, u_b))
        if not np.isinf(w_ref):
            u = w_ref * w_ref
            r_lo, r_hi = (0.5 * np.log(m) for m in _pair_m2_range(t_lo, t_hi, z_lo, z_hi, u, u))
            m_lo, m_hi, d_lo, d_hi = m_lo - r_hi, m_hi - r_lo, d_lo - r_hi, d_hi - r_lo
    return ph, (m_lo, m_hi), (d_lo, d_hi)


def enclose(st: Structure, lo: np.ndarray, hi: np.ndarray, w_a: np.ndarray, w_b: np.ndarray | None = None,
            w_ref: float = np.inf, paired: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Phase (rad) and log-magnitude (natural log) intervals of the shape G1(jw) over boxes and frequencies.

    Parameters
    ----------
    st : the controller structure.
    lo, hi : (n_boxes, dimension) the boxes in shape coordinates (:func:`root_box`); lo == hi is a point.
    w_a, w_b : (n_freq,) rad/s, the frequency cells [w_a, w_b] (w_b = w_a by default: points); 0 <= w_a <= w_b,
        w_b may be inf.
    w_ref : inf for the hf_gain shape; the objective's frequency (rad/s) for gain_at.
    paired : box i with cell i only (n_freq = n_boxes).

    Returns
    -------
    ph_lo, ph_hi, lm_lo, lm_hi : (n_boxes, n_freq) each, or (n_boxes,) when ``paired``; the phase and
        log-magnitude of every shape of a box at every frequency of a cell lie inside, widened by WIDEN (an
        integrator's log-magnitude is +inf at 0).
    """
    lo, hi = np.atleast_2d(lo), np.atleast_2d(hi)
    shape = (-1, 1) if paired else (1, -1)
    w_a = np.asarray(w_a, float).reshape(shape)
    w_b = w_a if w_b is None else np.asarray(w_b, float).reshape(shape)
    n = lo.shape[0]
    out_shape = (n, 1) if paired else (n, w_a.size)
    ph_lo = np.full(out_shape, -0.5 * np.pi * st.integrators)
    ph_hi = ph_lo.copy()
    ref = 0.0 if np.isinf(w_ref) else np.log(w_ref)
    with np.errstate(divide="ignore"):
        lm_lo = np.broadcast_to(-st.integrators * (np.log(w_b) - ref) if st.integrators else 0.0, out_shape)
        lm_hi = np.broadcast_to(-st.integrators * (np.log(w_a) - ref) if st.integrators else 0.0, out_shape)
    parts = []
    col = 0
    for count, sign in ((st.real_zeros, 1), (st.real_poles, -1)):
        for _ in range(count):
            parts.append((_real(lo[:, col, None], hi[:, col, None], w_a, w_b, w_ref), sign))
            col += 1
    for count, sign in ((st.complex_zeros, 1), (st.complex_poles, -1)):
        for _ in range(count):
            parts.append((_pair(lo[:, col, None], hi[:, col, None], lo[:, col + 1, None], hi[:, col + 1, None],
                                w_a, w_b, w_ref), sign))
            col += 2
    # the second form: each factor's log-magnitude less deg log w, plus -r log w in total (r the relative
    # degree; and n_i log w_ref of the gain_at normalisation): its terms stay bounded as w -> infinity, where
    # the first form's diverge against each other
    with np.errstate(divide="ignore", invalid="ignore"):
        r = st.relative_degree
        rd_lo = np.broadcast_to(-r * np.log(w_b) if r else 0.0, out_shape) + st.integrators * ref
        rd_hi = np.broadcast_to(-r * np.log(w_a) if r else 0.0, out_shape) + st.integrators * ref
    for ((p0, p1), (m0, m1), (d0, d1)), sign in parts:
        if sign > 0:
            ph_lo, ph_hi, lm_lo, lm_hi, rd_lo, rd_hi = ph_lo + p0, ph_hi + p1, lm_lo + m0, lm_hi + m1, rd_lo + d0, \
                rd_hi + d1
        else:
            ph_lo, ph_hi, lm_lo, lm_hi, rd_lo, rd_hi = ph_lo - p1, ph_hi - p0, lm_lo - m1, lm_hi - m0, rd_lo - d1, \
                rd_hi - d0
    with np.errstate(invalid="ignore"):
        lm_lo = np.fmax(lm_lo, rd_lo)  # both forms hold; nan (inf - inf) in one leaves the other
        lm_hi = np.fmin(lm_hi, rd_hi)
    out = (ph_lo - WIDEN, ph_hi + WIDEN, lm_lo - WIDEN, lm_hi + WIDEN)
    return tuple(a[:, 0] for a in out) if paired else out


def controller_vector(block, shape: np.ndarray, c_log: float, w_ref: float = np.inf) -> np.ndarray:
    """The controller block's NLP vector (log Bode gain first) of ``shape`` (dimension,) whose objective gain
    (k_hf, or |G(j w_ref)| for a finite ``w_ref``) is ``exp(c_log)``."""
    x = np.concatenate([[0.0], shape])
    if np.isinf(w_ref):
        x[0] = c_log - block.log_hf_gain(x)  # log k_hf is linear in x, with slope 1 in the log Bode gain
    else:
        x[0] = c_log - np.log(abs(block.evaluate(x, 1j * np.array([w_ref]))[0]))
    return x
