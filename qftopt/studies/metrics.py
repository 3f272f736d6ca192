"""Figures of merit of a design beyond pass/fail: gains, crossover range, noise-to-control peak."""

from __future__ import annotations

import numpy as np

from ..lti.design import Design
from ..problem.model import Problem
from ..qft import dense, sampling
from ..qft import specs as sp
from ..qft.family import PlantFamily


def gain_db(design: Design, w: float, problem: Problem | None = None) -> float:
    """20 log10 |G(jw)|; with ``problem``, of the controller as it runs in its loop (sampled: G_d times the hold,
    :func:`qftopt.qft.sampling.responses`)."""
    g = design.controller.freqresp if problem is None else sampling.responses(problem, design)[0]
    return float(20 * np.log10(np.abs(g(np.asarray(w, dtype=float)))))


def report_frequencies(problem: Problem) -> list[float]:
    """Where |G(jw)| is tabulated: decades around the problem's high-frequency point, and that point."""
    hf = problem.high_frequency
    return sorted({hf / 100, hf / 10, hf, hf * 10})


def design_metrics(problem: Problem, design: Design, family: PlantFamily, w: np.ndarray, store=None) -> dict:
    """k_hf, |G| at report frequencies, gain-crossover range and the peak of |G H/(1+L)| over the family.

    Parameters
    ----------
    w : frequencies (rad/s) of the dense grid used for the crossover and the noise peak.
    store : the family's responses at ``w`` (:class:`qftopt.qft.dense.Responses`), when they were kept.
    """
    w = np.asarray(w, dtype=float)
    g = design.controller

    def per_plant(loop):
        above = np.abs(loop.L) >= 1.0
        # last grid index where |L| >= 1 in each row: the (highest) gain crossover
        last = np.where(above.any(axis=1), w.size - 1 - np.argmax(above[:, ::-1], axis=1), -1)
        noise = np.abs(sp.closed_loop("noise_effort", loop))
        return last, noise.max(axis=1), np.argmax(noise, axis=1)

    run_g, run_f = sampling.responses(problem, design)  # the loop as it runs (sampled or not)
    last, peak, peak_at = dense.reduce_rows(family, w, run_g(w), run_f(w), per_plant, store=store)
    wc = w[np.clip(last, 0, w.size - 1)][last >= 0]
    i = int(np.argmax(peak))
    j = int(peak_at[i])
    return {
        "k_hf_db": float(20 * np.log10(abs(g.gain))),
        "relative_degree": g.relative_degree,
        "gain_db": {f"{f:g}": gain_db(design, f, problem) for f in report_frequencies(problem)},
        "crossover_range": [float(wc.min()), float(wc.max())] if wc.size else [float("nan")] * 2,
        "noise_peak": float(peak[i]),
        "noise_peak_db": float(20 * np.log10(peak[i])),
        "noise_peak_at": {"plant": family.model_name(i), "parameters": family.parameters_of(i),
                          "frequency": float(w[j])},
    }
