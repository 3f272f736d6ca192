"""Controller and prefilter structures as vectors of NLP variables.

A block (controller or prefilter) is written in Bode form

    G(s) = k s^-n_i  prod(1 + s/z_i) / prod(1 + s/p_j)
           * prod(1 + 2 zeta s/w + s^2/w^2) [zero pairs] / prod(...) [pole pairs]

with variables ``log k`` (controller only; the prefilter's k is its fixed DC
gain), ``log z``, ``log p``, ``log w`` and ``zeta``. The variable bounds keep
every iterate proper, stable and minimum-phase with its corner frequencies
inside the search box and the damping in the box of the structure. The
high-frequency gain ``k_hf = lim s^r G(s)`` is then linear in the variables:
``log k_hf = log k + sum log p - sum log z + 2 sum log w_p - 2 sum log w_z``.

:func:`evaluate` is one formula for both backends: NumPy complex arrays
(screening, reports) and :class:`qftopt.problem.cplx.Pair` of CasADi symbols (the NLP).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ProblemError
from ..lti.tf import TF
from ..problem.cplx import Pair, _exp, atan2
from ..problem.model import Structure
from ..qft import sampling

LOG_GAIN_BOUNDS = (-60.0, 60.0)  # natural log of the Bode gain: wide enough for 1e-22 plants


@dataclass(frozen=True)
class Block:
    """Where one block's variables sit in the NLP vector, and their bounds."""

    structure: Structure
    offset: int
    free_gain: bool

    @property
    def size(self) -> int:
        s = self.structure
        return int(self.free_gain) + s.real_zeros + s.real_poles + 2 * (s.complex_zeros + s.complex_poles)

    def slices(self) -> dict[str, slice]:
        s, i = self.structure, self.offset
        out = {}
        for name, n in (("gain", int(self.free_gain)), ("zeros", s.real_zeros), ("poles", s.real_poles),
                        ("czeros", 2 * s.complex_zeros), ("cpoles", 2 * s.complex_poles)):
            out[name] = slice(i, i + n)
            i += n
        return out

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        s = self.structure
        lo_w, hi_w = np.log(s.box[0]), np.log(s.box[1])
        lo, hi = [], []
        if self.free_gain:
            lo.append(LOG_GAIN_BOUNDS[0])
            hi.append(LOG_GAIN_BOUNDS[1])
        for _ in range(s.real_zeros + s.real_poles):
            lo.append(lo_w)
            hi.append(hi_w)
        for _ in range(s.complex_zeros + s.complex_poles):
            lo += [lo_w, s.damping[0]]
            hi += [hi_w, s.damping[1]]
        return np.asarray(lo), np.asarray(hi)

    def log_gain(self, x):
        return x[self.slices()["gain"]][0] if self.free_gain else np.log(self.structure.dc_gain)

    def log_hf_gain(self, x):
        """log k_hf, linear in x; works for NumPy arrays and CasADi symbols."""
        sl = self.slices()
        out = self.log_gain(x)
        for j in range(self.structure.real_poles):
            out = out + x[sl["poles"].start + j]
        for j in range(self.structure.real_zeros):
            out = out - x[sl["zeros"].start + j]
        for j in range(self.structure.complex_poles):
            out = out + 2 * x[sl["cpoles"].start + 2 * j]
        for j in range(self.structure.complex_zeros):
            out = out - 2 * x[sl["czeros"].start + 2 * j]
        return out

    def factors(self, x, s, which: str):
        """The product of the Bode factors of the zeros (``which="zeros"``) or of the poles
        (``"poles"``) at ``s``; gain and integrators excluded. 1.0 for none."""
        sl = self.slices()
        real, pairs = ("zeros", "czeros") if which == "zeros" else ("poles", "cpoles")
        out = 1.0
        for j in range(sl[real].stop - sl[real].start):
            out = out * (1.0 + s / _exp(x[sl[real].start + j]))
        for j in range((sl[pairs].stop - sl[pairs].start) // 2):
            w = _exp(x[sl[pairs].start + 2 * j])
            zeta = x[sl[pairs].start + 2 * j + 1]
            out = out * (1.0 + s * (2.0 * zeta / w) + s * s / (w * w))
        return out

    def evaluate(self, x, s):
        """G(s) at ``s`` (``1j*w`` NumPy array, or ``Pair(0, w)`` of CasADi values); for a sampled block, the block
        as it runs at w: G(j c tan(wT/2)), times the hold and delay for the controller (:mod:`qftopt.qft.sampling`)."""
        sm = self.structure.sampling
        if sm is None:
            return self._evaluate(x, s)
        g = self._evaluate(x, sampling.tustin_argument(s, sm))
        return g * sampling.hold(s, sm) if sm.hold else g

    def _evaluate(self, x, s):
        st = self.structure
        g = _exp(self.log_gain(x)) * (1.0 / s**st.integrators if st.integrators else 1.0)
        g = g * self.factors(x, s, "zeros") / self.factors(x, s, "poles")
        if isinstance(s, Pair):
            return Pair.lift(g)
        return g if np.ndim(g) else np.full(np.shape(s), g, dtype=complex)  # a pure gain, at every s

    def phase(self, x, w):
        """Continuous (unwrapped) phase of G(jw) in rad, a smooth function of x.

        Each factor's phase is an atan2 whose first argument stays positive for w > 0,
        so no branch cut is ever crossed: integrators -pi/2, real zeros atan(w/z),
        pairs atan2(2 zeta w/wn, 1 - (w/wn)^2) in (0, pi). A sampled block: the phase of :meth:`evaluate`,
        G's at the warped frequency (positive below pi/T) plus the hold's -3wT/2.
        """
        sl, st = self.slices(), self.structure
        sm = st.sampling
        if sm is not None:  # the phase of G at the warped frequency, and the hold's
            lag = sampling.hold_phase(w, sm) if sm.hold else 0.0
            w = sampling.warp(w, sm)
        else:
            lag = 0.0
        ph = -0.5 * np.pi * st.integrators + lag
        for name, n, sign in (("zeros", st.real_zeros, 1), ("poles", st.real_poles, -1)):
            for j in range(n):
                ph = ph + sign * atan2(w, _exp(x[sl[name].start + j]))
        for name, n, sign in (("czeros", st.complex_zeros, 1), ("cpoles", st.complex_poles, -1)):
            for j in range(n):
                r = w / _exp(x[sl[name].start + 2 * j])
                ph = ph + sign * atan2(2.0 * x[sl[name].start + 2 * j + 1] * r, 1.0 - r * r)
        return ph

    def roots(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Zeros and poles (complex, (n, .)) of the designs ``X`` (n, variables; a layout's whole vectors too), in
        :meth:`to_tf`'s order: the real zeros, then each zero pair (+, - imaginary part); the real poles, the
        integrators' poles at 0, then each pole pair."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        sl, n = self.slices(), X.shape[0]

        def pairs(name: str) -> np.ndarray:
            v = X[:, sl[name]].reshape(n, -1, 2)
            w, zeta = np.exp(v[..., 0]), v[..., 1]
            im = w * np.sqrt(np.maximum(0.0, 1 - zeta**2))
            return np.stack([-zeta * w + 1j * im, -zeta * w - 1j * im], axis=-1).reshape(n, -1)

        zeros = np.concatenate([-np.exp(X[:, sl["zeros"]]), pairs("czeros")], axis=1)
        poles = np.concatenate([-np.exp(X[:, sl["poles"]]), np.zeros((n, self.structure.integrators)),
                                pairs("cpoles")], axis=1)
        return zeros.astype(complex), poles.astype(complex)

    def to_tf(self, x: np.ndarray) -> TF:
        zeros, poles = self.roots(x)
        return TF(zeros[0], poles[0], float(np.exp(self.log_hf_gain(np.asarray(x, dtype=float)))))

    def from_tf(self, tf: TF, what: str) -> np.ndarray:
        """Variables of this block that give ``tf``; ProblemError if the structure differs."""
        st = self.structure
        z_real = np.sort(-tf.zeros[tf.zeros.imag == 0].real)
        p_all = tf.poles[tf.poles != 0]
        n_int = int(np.sum(tf.poles == 0))
        p_real = np.sort(-p_all[p_all.imag == 0].real)
        z_c = tf.zeros[tf.zeros.imag > 0]
        p_c = p_all[p_all.imag > 0]
        got = (n_int, z_real.size, p_real.size, z_c.size, p_c.size)
        want = (st.integrators, st.real_zeros, st.real_poles, st.complex_zeros, st.complex_poles)
        if got != want or np.any(z_real <= 0) or np.any(p_real <= 0):
            raise ProblemError(f"reference.{what}", f"structure (integrators, real zeros, real poles, complex zero "
                                                    f"pairs, complex pole pairs) = {got} differs from [{what}] {want}")
        out = []
        if self.free_gain:
            bode = tf.gain * np.prod(-tf.zeros) / np.prod(-p_all)  # lim s^n_i G(s) as s -> 0
            out.append(np.log(abs(complex(bode).real)))
        out += list(np.log(z_real)) + list(np.log(p_real))
        for c in list(z_c) + list(p_c):
            out += [np.log(abs(c)), -c.real / abs(c)]
        return np.asarray(out, dtype=float)


@dataclass(frozen=True)
class Layout:
    """The NLP vector: controller block, then prefilter block."""

    controller: Block
    prefilter: Block

    @classmethod
    def of(cls, controller: Structure, prefilter: Structure) -> Layout:
        if controller.relative_degree < 0:
            raise ProblemError("controller", "improper structure: more zeros than poles and integrators")
        if prefilter.relative_degree < 0:
            raise ProblemError("prefilter", "improper structure: more zeros than poles")
        g = Block(controller, 0, True)
        return cls(g, Block(prefilter, g.size, False))

    @property
    def size(self) -> int:
        return self.controller.size + self.prefilter.size

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lg, ug = self.controller.bounds()
        lf, uf = self.prefilter.bounds()
        return np.concatenate([lg, lf]), np.concatenate([ug, uf])

    def clip(self, x: np.ndarray) -> np.ndarray:
        lo, hi = self.bounds()
        return np.clip(x, lo, hi)

    def at_box_edge(self, x: np.ndarray, tol: float = 1e-3) -> list[str]:
        """Names of the variables pushed to a bound: a sign of a degenerate structure."""
        lo, hi = self.bounds()
        names = self.names()
        return [names[i] for i in range(x.size) if x[i] - lo[i] < tol or hi[i] - x[i] < tol]

    def natural(self, x: np.ndarray) -> list[float]:
        """The variables in engineering units: Bode gain and frequencies (rad/s) from their logs, dampings as is."""
        return [float(v) if n.endswith("damping") else float(np.exp(v)) for n, v in zip(self.names(), x)]

    def changes(self, x: np.ndarray, x_ref: np.ndarray) -> list[dict]:
        """Variable by variable, the reference value, the design value and the change in NLP coordinates."""
        return [{"variable": n, "reference": r, "design": d, "log_change": float(b - a)}
                for n, r, d, a, b in zip(self.names(), self.natural(x_ref), self.natural(x), x_ref, x)]

    def names(self) -> list[str]:
        out = []
        for tag, b in (("G", self.controller), ("F", self.prefilter)):
            st = b.structure
            if b.free_gain:
                out.append(f"{tag}.log_gain")
            out += [f"{tag}.zero[{j}]" for j in range(st.real_zeros)]
            out += [f"{tag}.pole[{j}]" for j in range(st.real_poles)]
            for kind, n in (("zero_pair", st.complex_zeros), ("pole_pair", st.complex_poles)):
                for j in range(n):
                    out += [f"{tag}.{kind}[{j}].frequency", f"{tag}.{kind}[{j}].damping"]
        return out
