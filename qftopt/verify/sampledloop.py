"""What sampling costs: the continuous loop's margins beside the sampled loop's, for the certificate's report.

A problem with ``[controller] sample_time`` is certified as it runs (:mod:`qftopt.qft.sampling`). The same
design read as a continuous controller (the loop the synthesis would see without the sample time) is scanned
here on the same plants and frequencies, with its closed-loop poles, so that the report shows per spec the
margin that the hold, the delay and Tustin's warping take away.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..problem.model import Problem
from ..qft import family as fam
from . import boxsearch as bx

CHUNK = 256  # plants per block of the pole computation
NEAR_NYQUIST = 0.5  # a tracking spec failing above this fraction of pi/T only when sampled gets a note


def continuous(problem: Problem) -> Problem:
    """``problem`` with a continuous controller and prefilter (no sample time)."""
    return dataclasses.replace(problem, controller=dataclasses.replace(problem.controller, sampling=None),
                               prefilter=dataclasses.replace(problem.prefilter, sampling=None))


def cost(problem: Problem, design, family: fam.PlantFamily, w: np.ndarray, store, sampled_max: np.ndarray,
         sampled_arg: np.ndarray) -> dict:
    """Per spec, the continuous loop's worst on the check grid beside the sampled loop's (``sampled_max``,
    ``sampled_arg``: the certificate's (n_specs, n_plants) grid scan), and the continuous loop's slowest pole.

    Returns
    -------
    dict
        ``{"sample_time", "prewarp", "nyquist", "specs": [{"name", "continuous_margin_db", "sampled_margin_db",
        "cost_db"}], "continuous_max_real_part", "notes"}``: margins in dB on the check grid (positive inside), the
        cost the continuous margin less the sampled one; a note for a tracking spec that fails only near Nyquist.
    """
    from .sampled import reported

    cont = continuous(problem)
    cfam = dataclasses.replace(family, problem=cont)
    row_max = bx.scan(cont, cfam, bx.Responses.of(design, cont), w, store=store).row_max
    rows, notes = [], []
    for k, spec in enumerate(problem.specs):
        c, d = (float(reported(spec, float(np.max(m[k])))[2]) for m in (row_max, sampled_max))
        rows.append({"name": spec.label, "continuous_margin_db": c, "sampled_margin_db": d, "cost_db": c - d})
        at = float(w[sampled_arg[k][int(np.argmax(sampled_max[k]))]])
        if spec.kind == "tracking" and d < 0 <= c and at >= NEAR_NYQUIST * problem.sampling.nyquist:
            notes.append(f"{spec.label}: the sampled loop's T falls below T_L at {at:.4g} rad/s, near pi/T: Tustin's "
                         "map puts the controller's relative degree at z = -1, so T vanishes at the Nyquist "
                         "frequency; end the spec's band below it (max_frequency)")
    re = [np.nanmax(fam.closed_loop_poles(cfam, design.controller, np.arange(a, min(a + CHUNK, cfam.size))).real)
          for a in range(0, cfam.size, CHUNK)]
    smp = problem.sampling
    return {"sample_time": smp.ts, "prewarp": smp.prewarp, "nyquist": smp.nyquist, "specs": rows,
            "continuous_max_real_part": float(np.max(re)), "notes": notes}
