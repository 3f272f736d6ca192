"""Degenerate structures resolved: a corner at the top edge of the search box is removed and the design re-solved.

A real pole, real zero or pair pushed to the top of the box is effectively absent in the band
that matters, but it still enters k_hf = lim s^r G(s) (a zero at 10^4 rad/s divides it by 10^4),
so k_hf would not be comparable with designs or published controllers of the effective
structure. The structure without those corners is solved from the same point (the exchange
loop, warm on the same screen) and certified independently; its k_hf is at the effective
relative degree.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..lti.design import Design
from ..problem.model import Problem, Structure
from ..qft.family import PlantFamily
from ..verify.sampled import Report, certify
from . import exchange
from .screen import Screen
from .structure import Block, Layout

EDGE = 1e-3  # log units: a corner this close to the box's top edge is at the edge


@dataclass
class Resolved:
    problem: Problem  # with the reduced structures
    layout: Layout
    result: exchange.StartResult
    design: Design
    report: Report
    removed: list[str]  # the variables of the removed corners (names in the original layout)


def _top_edge(block: Block, x: np.ndarray, names: list[str]) -> tuple[Structure, list[int], list[str]]:
    """The block's structure without its corners at the top edge, the kept variable indices, the removed names."""
    st, sl = block.structure, block.slices()
    top = np.log(st.box[1])
    keep, removed = [], []
    counts = {"zeros": 0, "poles": 0, "czeros": 0, "cpoles": 0}
    if block.free_gain:
        keep.append(sl["gain"].start)
    for group in ("zeros", "poles"):
        for i in range(sl[group].start, sl[group].stop):
            if top - x[i] < EDGE:
                removed.append(names[i])
            else:
                keep.append(i)
                counts[group] += 1
    for group in ("czeros", "cpoles"):
        for i in range(sl[group].start, sl[group].stop, 2):
            if top - x[i] < EDGE:
                removed.append(names[i])
            else:
                keep += [i, i + 1]
                counts[group] += 1
    reduced = dataclasses.replace(st, real_zeros=counts["zeros"], real_poles=counts["poles"],
                                  complex_zeros=counts["czeros"], complex_poles=counts["cpoles"])
    return reduced, keep, removed


def has_top_edge(layout: Layout, x: np.ndarray) -> bool:
    """Whether some corner of ``x`` sits at the top edge of its box."""
    names = layout.names()
    return bool(_top_edge(layout.controller, x, names)[2] or _top_edge(layout.prefilter, x, names)[2])


def resolve(problem: Problem, layout: Layout, screen: Screen, family: PlantFamily, r: exchange.StartResult,
            progress=None, store=None) -> Resolved | None:
    """The design of ``r`` with its top-edge corners removed, re-solved and certified; None if there are
    none, if the reduced structure is improper, or if it does not certify. ``store``: the family's responses
    on the check grid, for the certificate (:class:`qftopt.qft.dense.Responses`)."""
    x = r.x[: layout.size]
    names = layout.names()
    g_st, g_keep, g_removed = _top_edge(layout.controller, x, names)
    f_st, f_keep, f_removed = _top_edge(layout.prefilter, x, names)
    removed = g_removed + f_removed
    if not removed or g_st.relative_degree < 0 or f_st.relative_degree < 0:
        return None
    reduced = dataclasses.replace(problem, controller=g_st, prefilter=f_st)
    small = Layout.of(g_st, f_st)
    x0 = np.concatenate([x[g_keep], x[f_keep]])
    if progress:
        progress(f"degenerate: {', '.join(removed)} at the box edge; re-solving without them")
    size = screen.family.size
    try:
        res = exchange.run(reduced, small, screen, x0, start=r.start, progress=progress)
    finally:
        screen.truncate(size)
    if res.status != "screened":
        return None
    xs = res.x[: small.size]
    design = Design(small.controller.to_tf(xs), small.prefilter.to_tf(xs),
                    name=f"{problem.name} (qftopt, start {r.start}, {len(removed)} edge corners removed)")
    report = certify(reduced, design, family=family, store=store)
    if not report.ok:
        return None
    return Resolved(reduced, small, res, design, report, removed)
