"""The exchange loop's working set: per spec, the (plant row, frequency) pairs of the NLP, a set that grows by the
screen's violators and shrinks by the pairs that stay far from binding, and the multipliers that carry a round's
dual solution over to the next (warm starts).

A pair of a spec whose constraints all hold with more than DROP_SLACK to spare after DROP_ROUNDS successive
rounds (converged, every closed loop stable) leaves the set: such a pair constrains nothing near the optimum, but
costs an evaluation and a Jacobian row per IPOPT iteration. The screen checks every plant and frequency each round
and puts a pair back when it is violated again; a pair that came back is kept for good, so the set cannot cycle.
The Nyquist and side pairs (stability by continuity), the spread pairs and the noise epigraph are never dropped.
"""

from __future__ import annotations

import numpy as np

from . import nlp

DROP_SLACK = 2 * np.log(10 ** (3.0 / 20))  # log-squared units: 3 dB to spare in every constraint of the pair
DROP_ROUNDS = 2  # successive rounds with that slack before a pair is dropped (0: never drop)


class WorkingSet:
    """Per spec, for the noise objective and for the Nyquist condition, a set of (plant row, frequency) pairs."""

    def __init__(self, n_specs: int):
        # insertion-ordered (dict keys): the NLP's constraints follow this order
        self.pairs: list[dict[tuple[int, float], None]] = [{} for _ in range(n_specs + 3)]
        self.n_specs = n_specs
        self.noise, self.nyquist, self.side = n_specs, n_specs + 1, n_specs + 2
        self.side_data: dict[tuple[int, float], tuple[float, float]] = {}  # (row, w) -> (phase level, side)
        self.spread: dict[tuple[int, int, float], None] = {}  # spread mode: (row i, row k, w), i < k
        self.slack_rounds: dict[tuple[int, tuple[int, float]], int] = {}  # (k, pair) -> successive slack rounds
        self.dropped: set[tuple[int, tuple[int, float]]] = set()  # pairs dropped once
        self.kept: set[tuple[int, tuple[int, float]]] = set()  # pairs that came back: never dropped again

    def add(self, k: int, rows, freqs) -> int:
        before = len(self.pairs[k])
        for r, f in zip(rows, freqs):
            key = (int(r), float(f))
            if key not in self.pairs[k]:
                self.pairs[k][key] = None
                if (k, key) in self.dropped:
                    self.kept.add((k, key))
        return len(self.pairs[k]) - before

    def arrays(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        items = list(self.pairs[k])
        return np.array([r for r, _ in items], dtype=int), np.array([f for _, f in items], dtype=float)

    @property
    def size(self) -> int:
        return sum(len(p) for p in self.pairs) + len(self.spread)

    @property
    def plants(self) -> int:
        return len({r for p in self.pairs for r, _ in p} | {r for i, k, _ in self.spread for r in (i, k)})

    def block_keys(self, noise_block: bool, spread_k: int | None) -> list[list]:
        """The pairs of each NLP block in its order (:func:`.exchange.nlp_blocks`): the specs' (spread mode: the
        spread pairs at ``spread_k``), the noise epigraph's if ``noise_block``, the Nyquist and the side pairs."""
        keys = [list(self.spread) if k == spread_k else list(self.pairs[k]) for k in range(self.n_specs)]
        return keys + ([list(self.pairs[self.noise])] if noise_block else []) + [list(self.pairs[self.nyquist]),
                                                                                  list(self.pairs[self.side])]

    def shrink(self, keys: list[list], slack: list[np.ndarray], spread_k: int | None) -> int:
        """Count, for the pairs ``keys`` of each block and their constraints' ``slack`` (a converged round's,
        :attr:`.nlp.NLPResult.slack`), the successive rounds each spec pair was slack by more than DROP_SLACK, and
        drop those that reached DROP_ROUNDS. Returns the number of pairs dropped."""
        if DROP_ROUNDS <= 0:
            return 0
        dropped = 0
        for k in range(self.n_specs):
            if k == spread_k or not keys[k]:
                continue
            per_pair = slack[k].reshape(len(keys[k]), -1).min(axis=1)  # a pair's constraints are contiguous
            for key, s in zip(keys[k], per_pair):
                tag = (k, key)
                count = self.slack_rounds.get(tag, 0) + 1 if s > DROP_SLACK else 0
                self.slack_rounds[tag] = count
                if count >= DROP_ROUNDS and tag not in self.kept:
                    del self.pairs[k][key]
                    self.dropped.add(tag)
                    self.slack_rounds.pop(tag)
                    dropped += 1
        return dropped


class Multipliers:
    """The constraint multipliers of the last converged round, per block and pair, for the next round's warm start:
    a pair carried over keeps its multipliers, a new pair starts at zero, a dropped pair's are forgotten."""

    def __init__(self, keys: list[list], res: nlp.NLPResult):
        self.by_pair = []
        for b, ks in enumerate(keys):
            lam = res.lam_g[b].reshape(len(ks), -1) if ks else np.zeros((0, 1))
            self.by_pair.append(dict(zip(ks, lam)))
        self.rest = res.lam_g[len(keys):]  # the hf-gain rows after the blocks
        self.lam_x = res.lam_x

    def warm(self, keys: list[list], blocks: list[nlp.SpecBlock]) -> tuple[list[np.ndarray], np.ndarray]:
        """``nlp.solve``'s ``warm`` for the blocks ``blocks`` whose pairs are ``keys``."""
        lam = []
        for old, ks, b in zip(self.by_pair, keys, blocks):
            zero = np.zeros(nlp.rows_per_pair(b))
            lam.append(np.concatenate([old.get(key, zero) for key in ks]) if ks else np.zeros(0))
        return lam + list(self.rest), self.lam_x
