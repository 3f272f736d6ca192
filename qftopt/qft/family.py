"""The uncertain plant family: parameter grids per model, vectorised responses, closed-loop poles.

A model's plant set is the grid over only the parameters its expressions use
(``parameter_points`` values each), plus its nominal point as the first row.
The family is the union over models. Rows are plants; every array here has
the plant on axis 0.

Frequency responses of a rational model come from its coefficients (:meth:`PlantFamily.polynomials`, the
expression tree on the Rational backend): at s = jw a real polynomial splits into its even and odd parts,
p(jw) = E(-w^2) + jw O(-w^2), two real Horner recurrences in w^2 where the tree does complex arithmetic. The
rounding of Horner's rule is bounded by 2 n eps sum |a_k| w^k / |p(jw)| (Higham, Accuracy and Stability of
Numerical Algorithms, 2nd ed., sec. 5.1); where that bound exceeds HORNER_RTOL (a lightly damped factor
typed as a power, expanded; an overflow) the rows are evaluated from the tree, as a model with a delay always is.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..lti.tf import TF
from ..problem import expr as ex
from ..problem.model import Problem
from ..problem.poly import NotRational, Rational, padd, pmul, rational_exp, scaled_roots, to_descending

RESPONSE_ROWS = 64  # plants per block of a frequency-response evaluation
HORNER_RTOL = 1e-10  # relative rounding bound above which a response is taken from the expression tree


@dataclass(frozen=True)
class PlantFamily:
    """Plants as rows.

    Attributes
    ----------
    problem : the problem the family belongs to.
    model : int array (n_plants,), index into ``problem.plants`` of each row.
    values : name -> float array (n_plants,), the parameter values of each row
        (the nominal value where the row's model does not use the parameter).
    nominal : the row of the nominal plant (nominal point of ``problem.nominal_plant``).
    """

    problem: Problem
    model: np.ndarray
    values: Mapping[str, np.ndarray]
    nominal: int

    @property
    def size(self) -> int:
        return int(self.model.size)

    @property
    def nominal_rows(self) -> np.ndarray:
        """The row of each model's nominal point (the first row of its block), in model order."""
        return np.array([int(np.nonzero(self.model == k)[0][0]) for k in range(len(self.problem.plants))])

    def model_name(self, row: int) -> str:
        return self.problem.plants[int(self.model[row])].name

    def parameters_of(self, row: int) -> dict[str, float]:
        """The uncertain parameters that row's model uses, with their values."""
        m = self.problem.plants[int(self.model[row])]
        return {p.name: float(self.values[p.name][row]) for p in self.problem.parameters if p.name in m.parameters}

    def env(self, rows: np.ndarray | slice = slice(None), column: bool = True) -> dict[str, np.ndarray]:
        """Names -> arrays of shape (n_rows, 1) (``column``, to broadcast against frequencies) or (n_rows,)."""
        out = {k: np.asarray(v) for k, v in self.problem.constants.items()}
        out.update({k: (v[rows][:, None] if column else v[rows]) for k, v in self.values.items()})
        return out

    def response(self, w, which: str = "tf", rows: np.ndarray | None = None, spare: int = 0) -> np.ndarray:
        """Frequency responses, shape (n_rows, n_freq), complex.

        Parameters
        ----------
        w : frequencies, rad/s, shape (n_freq,).
        which : "tf" for P, "disturbance" for Pd.
        rows : subset of rows (all by default).
        spare : the result is the leading rows of an array with this many rows more, unset, for plants appended
            later without a copy (:func:`qftopt.qft.dense.extend`).
        """
        w = np.atleast_1d(np.asarray(w, dtype=float))[None, :]
        rows = np.arange(self.size) if rows is None else np.asarray(rows)
        out = np.empty((rows.size + spare, w.shape[1]), dtype=complex)[: rows.size]
        for k, model in enumerate(self.problem.plants):
            sel = np.nonzero(self.model[rows] == k)[0]
            if sel.size == 0:
                continue
            e = model.tf if which == "tf" else model.disturbance
            if e is None:
                raise ValueError(f"plant {model.name} has no disturbance path")
            try:
                num, den = _coefficients(e, self.env(rows[sel], column=False))
                fast = horner_bound(num) + horner_bound(den) <= HORNER_RTOL
            except NotRational:
                fast = np.zeros(sel.size, dtype=bool)
            # blocks of rows keep the temporaries in cache (3x faster on 1948 x 4000, a tenth the memory)
            for b in range(0, sel.size, RESPONSE_ROWS):
                part = slice(b, b + RESPONSE_ROWS)
                for horner in (True, False):
                    mask = fast[part] == horner
                    if not mask.any():
                        continue
                    at = sel[part][mask]
                    if horner:
                        with np.errstate(all="ignore"):
                            out[at] = _on_axis(num[part][mask], w) / _on_axis(den[part][mask], w)
                    else:
                        out[at] = ex.freqresp(e, w, self.env(rows[at]))
        return out

    def polynomials(self, rows: np.ndarray | None = None, which: str = "tf") -> tuple[np.ndarray, np.ndarray]:
        """Numerator and denominator coefficients (descending) for each row, zero-padded to a common length.

        ``which``: "tf" for P, "disturbance" for Pd.

        Raises
        ------
        NotRational
            If a model has a pure delay.
        """
        rows = np.arange(self.size) if rows is None else np.asarray(rows)
        nums, dens, order = [], [], []
        for k, model in enumerate(self.problem.plants):
            sel = np.nonzero(self.model[rows] == k)[0]
            if sel.size == 0:
                continue
            e = model.tf if which == "tf" else model.disturbance
            num, den = _coefficients(e, self.env(rows[sel], column=False))
            nums.append(num)
            dens.append(den)
            order.append(sel)
        width_n = max(a.shape[1] for a in nums)
        width_d = max(a.shape[1] for a in dens)
        num = np.zeros((rows.size, width_n))
        den = np.zeros((rows.size, width_d))
        for sel, a, b in zip(order, nums, dens):
            num[sel, : a.shape[1]] = a
            den[sel, : b.shape[1]] = b
        return to_descending(num), to_descending(den)


def _coefficients(e: ex.Expr, env: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Ascending numerator and denominator coefficients of ``e`` at the points of ``env`` (arrays (n,)), each
    (n, degree + 1).

    Raises
    ------
    NotRational
        If ``e`` has a pure delay or a non-integer power of s.
    """
    n = max((np.size(v) for v in env.values()), default=1)
    r = Rational.lift(ex.evaluate(e, Rational.s(), env, exp=rational_exp))
    return (np.array(np.broadcast_to(r.num, (n, r.num.shape[-1]))),
            np.array(np.broadcast_to(r.den, (n, r.den.shape[-1]))))


def _on_axis(a: np.ndarray, w: np.ndarray) -> np.ndarray:
    """p(jw) of the ascending rows ``a`` (n, k) at ``w`` ((1, m) or (n, 1)), complex (n, m)."""
    even, odd = a[:, 0::2].copy(), a[:, 1::2].copy()
    even[:, 1::2] *= -1  # (jw)^(2i) = (-w^2)^i and (jw)^(2i+1) = jw (-w^2)^i
    odd[:, 1::2] *= -1
    x = w * w
    shape = np.broadcast_shapes((a.shape[0], 1), w.shape)
    parts = []
    for c in (even, odd):  # contiguous real arrays: in-place steps on p.real's strided view run at half the speed
        acc = np.full(shape, c[:, -1:]) if c.shape[1] else np.zeros(shape)
        for i in range(c.shape[1] - 2, -1, -1):
            acc *= x
            acc += c[:, i : i + 1]
        parts.append(acc)
    p = np.empty(shape, dtype=complex)
    p.real, p.imag = parts[0], parts[1] * w
    return p


def horner_bound(a: np.ndarray) -> np.ndarray:
    """(n,): a bound on the relative rounding error of :func:`_on_axis` for the ascending rows ``a`` (n, k) at any
    w >= 0; inf where a root lies on the imaginary axis.

    Horner's error is at most 2 k eps S(w) / |p(jw)|, S(w) = sum |a_k| w^k (module docstring). With the roots r_i,
    S(w) <= |a_n| prod (w + |r_i|) and |p(jw)| = |a_n| prod |jw - r_i|, and each factor (w + |r|) / |jw - r| is at most
    sqrt(2) for a real root and at most 1 + 2 |r| / |Re r| otherwise (w <= |jw - r| + |r| and |jw - r| >= |Re r|).
    """
    r = scaled_roots(to_descending(a))
    mag = np.abs(r)
    with np.errstate(divide="ignore", invalid="ignore"):
        factor = np.where(r.imag == 0, np.where(mag == 0, 1.0, np.sqrt(2.0)), 1 + 2 * mag / np.abs(r.real))
    factor = np.where(np.isnan(r), 1.0, factor)
    return 2 * a.shape[1] * np.finfo(float).eps * np.prod(factor, axis=1)


def build(problem: Problem, points: int | None = None) -> PlantFamily:
    """Grid every model over its own parameters, ``points`` values each (default: the design grid's).

    Each model contributes its nominal point first, then every grid combination that is not
    the nominal point (to 1e-12 relative); parameters a model does not use stay at nominal.
    """
    points = problem.grid.parameter_points if points is None else points
    models, blocks = [], []
    nominal_row = 0
    for k, m in enumerate(problem.plants):
        used = [p for p in problem.parameters if p.name in m.parameters]
        nominal = np.array([p.nominal for p in used])
        grid = np.stack([g.ravel() for g in np.meshgrid(*(p.grid(points) for p in used), indexing="ij")], axis=1) \
            if used else np.zeros((1, 0))
        off_nominal = ~np.all(np.abs(grid - nominal) <= 1e-12 * np.abs(nominal), axis=1)
        combos = np.vstack([nominal[None, :], grid[off_nominal]])
        if m.name == problem.nominal_plant:
            nominal_row = len(models)
        models.extend([k] * len(combos))
        block = {p.name: np.full(len(combos), p.nominal) for p in problem.parameters}
        block.update({p.name: combos[:, j] for j, p in enumerate(used)})
        blocks.append(block)
    return PlantFamily(
        problem=problem,
        model=np.asarray(models, dtype=int),
        values={p.name: np.concatenate([b[p.name] for b in blocks]).astype(float) for p in problem.parameters},
        nominal=nominal_row,
    )


def sensor_tf(problem: Problem) -> Rational:
    return Rational.lift(ex.evaluate(problem.sensor, Rational.s(), dict(problem.constants), exp=rational_exp))


def characteristic(family: PlantFamily, controller: TF, rows: np.ndarray | None = None) -> np.ndarray:
    """Coefficients (descending) of den_G den_P den_H + num_G num_P num_H for each row."""
    num_p, den_p = family.polynomials(rows)
    h = sensor_tf(family.problem)
    asc = lambda a: np.asarray(a, dtype=float)[..., ::-1]
    n_g, d_g = asc(controller.num)[None, :], asc(controller.den)[None, :]
    n_h, d_h = h.num.reshape(1, -1), h.den.reshape(1, -1)
    char = padd(pmul(pmul(d_g, asc(den_p)), d_h), pmul(pmul(n_g, asc(num_p)), n_h))
    return to_descending(char)


def closed_loop_poles(family: PlantFamily, controller: TF, rows: np.ndarray | None = None) -> np.ndarray:
    """Roots of 1 + G P H = 0 for each row, shape (n_rows, degree), nan-padded.

    The characteristic polynomial is formed from the exact coefficients and its
    roots are taken after scaling s (see :func:`qftopt.problem.poly.scaled_roots`), so that
    coefficients from 1e-22 to 1 do not lose the roots. A sampled loop (``[controller] sample_time``) gives the
    poles of its exact discrete closed loop as s = ln(z)/T (:func:`qftopt.qft.sampling.closed_loop_poles`).
    """
    if family.problem.sampling is not None:
        from .sampling import closed_loop_poles as sampled_poles

        return sampled_poles(family, controller, rows)
    return scaled_roots(characteristic(family, controller, rows))


__all__ = ["NotRational", "PlantFamily", "build", "characteristic", "closed_loop_poles"]
