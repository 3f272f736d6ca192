"""The global stage's last step: the starts, taken from the ranked candidates in rank order.

A candidate (a shape and its gain) becomes a start when its nominal closed loops are stable, then every
screened closed loop, when the convex step of :mod:`.prefilter` fits a prefilter within FIT_MARGIN, and when
it differs from the starts taken (NEAR and FAR by turns). Fits that miss, then stable loops without any fit,
come after.
"""

from __future__ import annotations

import numpy as np

from ..qft import family as fam
from .prefilter import PrefilterFitter
from .screen import Screen
from .structure import Block, Layout

QUICK_PLACEMENTS = 4  # pole placements of the quick prefilter check
NEAR, FAR = 0.7, 2.0  # by turns, a start differs by NEAR or by FAR from every start taken (Euclidean, in the
# controller's log coordinates): the best-ranked shapes, then other basins
WALK = 3000  # at most this many candidates are examined for stability
FIT_MARGIN = -0.05  # a prefilter fit within 5 % of the bounds (0.2 dB) is close enough for the NLP
MAX_FITS = 100  # and at most this many get a quick prefilter fit (about 13 ms each)


def walk(layout: Layout, screen: Screen, fitter: PrefilterFitter, X: np.ndarray,
          shape_of: np.ndarray, lg: np.ndarray, obj: np.ndarray, n_starts: int, taken, wd: np.ndarray):
    """The starts, in rank order: stable for the nominal plants and then for every screened plant, a prefilter
    fitted within FIT_MARGIN, distinct from those taken; then fits that miss, then loops with no fit at all.
    Returns (starts, candidates examined, best estimated objective)."""
    block = layout.controller
    starts: list[np.ndarray] = []
    chosen = [np.asarray(x[: block.size]) for x in (taken or [])]
    nominal_rows = screen.family.nominal_rows
    fallback: list[tuple[float, np.ndarray, np.ndarray]] = []  # (margin, x, xg): prefilter fits that miss
    unfitted: list[tuple[np.ndarray, np.ndarray]] = []  # (xg, x): stable, no prefilter fit at all
    examined = fits = 0
    best = np.inf
    for c in range(min(obj.size, WALK)):
        if len(starts) >= n_starts or fits >= MAX_FITS:
            break
        examined += 1
        xg = X[shape_of[c]].copy()
        xg[0] = lg[c]
        if chosen and min(np.linalg.norm(xg - y) for y in chosen) < _distinct(len(starts)):
            continue
        if not _stable(screen, block, xg, nominal_rows):
            continue
        fits += 1
        guess = np.concatenate([xg, prefilter_guess(layout, wd)])
        if not _stable(screen, block, xg):
            continue
        quick = fitter.fit(guess, placements=QUICK_PLACEMENTS)
        if quick is None:
            unfitted.append((xg, guess))
            continue
        fit = fitter.fit(guess) if quick[1] >= FIT_MARGIN else quick
        x, margin = fit if fit is not None else quick
        if margin < FIT_MARGIN:
            fallback.append((margin, x, xg))
            continue
        chosen.append(xg)
        starts.append(x)
        best = min(best, float(obj[c]))
    # then fits that miss the bounds, best margin first; then, if nothing else, stable loops whose prefilter
    # no LP could place (the NLP, which moves G and F together, may still; it names the binding specs if not)
    later = [(x, xg) for _, x, xg in sorted(fallback, key=lambda f: -f[0])] + [(g, xg) for xg, g in unfitted]
    for x, xg in later:
        if len(starts) >= n_starts:
            break
        if all(np.linalg.norm(xg - y) >= _distinct(len(starts)) for y in chosen):
            chosen.append(xg)
            starts.append(x)
    return starts, examined, best


def _distinct(taken: int) -> float:
    """The distance that the next start must keep from those taken: NEAR and FAR by turns (the best-ranked
    shapes, then other basins), so that the starts of a smaller --starts are the first of a larger one."""
    return NEAR if taken % 2 == 0 else FAR


def _stable(screen: Screen, block: Block, xg: np.ndarray, rows: np.ndarray | None = None) -> bool:
    """All closed loops of ``rows`` (default: every screened plant) stable with the controller ``xg``.
    Loops whose poles cannot be computed (a delay) pass: the exchange loop decides on them."""
    try:
        return bool(np.all(screen.max_real_part(block.to_tf(xg), rows) <= -screen.problem.grid.min_decay))
    except fam.NotRational:
        return True


def prefilter_guess(layout: Layout, w: np.ndarray) -> np.ndarray:
    """Prefilter variables before the convex step: every corner at the design band's geometric middle,
    dampings at the middle of their box."""
    b = layout.prefilter
    lo, hi = b.bounds()
    x = np.clip(np.full(b.size, np.log(np.sqrt(w[0] * w[-1]))), lo, hi)
    sl = b.slices()
    for name in ("czeros", "cpoles"):
        s = sl[name]
        for j in range(s.start - b.offset + 1, s.stop - b.offset, 2):
            x[j] = 0.5 * (lo[j] + hi[j])
    return x
