"""The uncertain plant family: parameter grids per model, vectorised responses, closed-loop poles.

A model's plant set is the grid over only the parameters its expressions use
(``parameter_points`` values each), plus its nominal point as the first row.
The family is the union over models. Rows are plants; every array here has
the plant on axis 0.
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

    def response(self, w, which: str = "tf", rows: np.ndarray | None = None) -> np.ndarray:
        """Frequency responses, shape (n_rows, n_freq), complex.

        Parameters
        ----------
        w : frequencies, rad/s, shape (n_freq,).
        which : "tf" for P, "disturbance" for Pd.
        rows : subset of rows (all by default).
        """
        w = np.atleast_1d(np.asarray(w, dtype=float))
        rows = np.arange(self.size) if rows is None else np.asarray(rows)
        out = np.empty((rows.size, w.size), dtype=complex)
        for k, model in enumerate(self.problem.plants):
            sel = np.nonzero(self.model[rows] == k)[0]
            if sel.size == 0:
                continue
            e = model.tf if which == "tf" else model.disturbance
            if e is None:
                raise ValueError(f"plant {model.name} has no disturbance path")
            # blocks of rows keep the expression's temporaries in cache (3x faster on 1948 x 4000, a tenth the memory)
            for b in range(0, sel.size, RESPONSE_ROWS):
                part = sel[b : b + RESPONSE_ROWS]
                out[part] = ex.freqresp(e, w[None, :], self.env(rows[part]))
        return out

    def polynomials(self, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Numerator and denominator coefficients (descending) for each row, zero-padded to a common length.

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
            r = Rational.lift(ex.evaluate(model.tf, Rational.s(), self.env(rows[sel], column=False), exp=rational_exp))
            nums.append(np.broadcast_to(r.num, (sel.size, r.num.shape[-1])))
            dens.append(np.broadcast_to(r.den, (sel.size, r.den.shape[-1])))
            order.append(sel)
        width_n = max(a.shape[1] for a in nums)
        width_d = max(a.shape[1] for a in dens)
        num = np.zeros((rows.size, width_n))
        den = np.zeros((rows.size, width_d))
        for sel, a, b in zip(order, nums, dens):
            num[sel, : a.shape[1]] = a
            den[sel, : b.shape[1]] = b
        return to_descending(num), to_descending(den)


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
