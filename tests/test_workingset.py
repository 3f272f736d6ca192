"""The working set shrinks by the rule it states (typed here as a plain loop over rounds), never drops a stability
pair, keeps a pair that came back, and a warm start gives each carried-over pair its own multipliers."""

from __future__ import annotations

import numpy as np
import pytest

from qftopt.synth import nlp, workingset
from qftopt.synth.workingset import Multipliers, WorkingSet


def _slack_of(keys, values: dict, per_pair: int) -> list[np.ndarray]:
    """Constraint slacks of each block: ``values[key]`` for every constraint of the pair, the last one less
    slack by 0.01 (a pair counts by its tightest constraint)."""
    out = []
    for ks in keys:
        rows = [[values.get(key, 0.0)] * (per_pair - 1) + [values.get(key, 0.0) - 0.01] for key in ks]
        out.append(np.array(rows, dtype=float).ravel() if ks else np.zeros(0))
    return out


@pytest.mark.parametrize("seed", range(6))
def test_shrink_drops_pairs_slack_for_two_rounds_and_keeps_those_that_came_back(seed):
    rng = np.random.default_rng(seed)
    ws = WorkingSet(2)
    for k in range(2):
        ws.add(k, range(10), np.full(10, 1.0 + k))
    ws.add(ws.nyquist, range(5), np.full(5, 3.0))
    big = workingset.DROP_SLACK + 1.0
    counts: dict = {}
    gone, kept = set(), set()
    for _ in range(6):
        keys = ws.block_keys(False, None)
        values = {key: (big if rng.random() < 0.6 else 0.0) for ks in keys for key in ks}
        for key in keys[2]:  # the Nyquist pairs: far from binding, and never dropped
            values[key] = 10 * big
        expected_left = []
        for k in range(2):
            for key in keys[k]:
                tag = (k, key)
                # a pair's tightest constraint is 0.01 below the value
                counts[tag] = counts.get(tag, 0) + 1 if values[key] - 0.01 > workingset.DROP_SLACK else 0
                if counts[tag] >= 2 and tag not in kept:
                    gone.add(tag)
                    counts.pop(tag)
                else:
                    expected_left.append(tag)
        dropped = ws.shrink(keys, _slack_of(keys, values, 2), None)
        assert sorted((k, key) for k in range(2) for key in ws.pairs[k]) == sorted(expected_left)
        assert dropped == sum(len(keys[k]) for k in range(2)) - len(expected_left)
        assert len(ws.pairs[ws.nyquist]) == 5
        # the screen puts some dropped pairs back: they stay for good
        back = [tag for tag in sorted(gone) if rng.random() < 0.5]
        for k, key in back:
            assert ws.add(k, [key[0]], [key[1]]) == 1
            gone.discard((k, key))
            kept.add((k, key))
            counts[(k, key)] = 0


def test_no_drop_when_turned_off(monkeypatch):
    monkeypatch.setattr(workingset, "DROP_ROUNDS", 0)
    ws = WorkingSet(1)
    ws.add(0, range(4), np.ones(4))
    keys = ws.block_keys(False, None)
    for _ in range(3):
        assert ws.shrink(keys, [np.full(4, 100.0), np.zeros(0), np.zeros(0)], None) == 0
    assert len(ws.pairs[0]) == 4


def test_warm_start_gives_each_carried_pair_its_multipliers():
    keys = [[(0, 1.0), (1, 1.0), (2, 2.0)], [(5, 1.0), (6, 1.0)]]
    lam = [np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]), np.array([7.0, 8.0]), np.array([9.0])]  # the last: hf gain
    res = nlp.NLPResult(np.zeros(3), 0.0, "Solve_Succeeded", True, 5, 0.0, 0.0, 0.0, lam, np.arange(3.0),
                        [np.zeros(6), np.zeros(2), np.zeros(1)])
    m = Multipliers(keys, res)
    new_keys = [[(2, 2.0), (0, 1.0), (3, 3.0)], [(6, 1.0)]]
    new_blocks = [nlp.SpecBlock("tracking", np.zeros((nlp.DATA_ROWS, 3))), nlp.SpecBlock("nyquist", np.zeros((12, 1)))]
    lam_g, lam_x = m.warm(new_keys, new_blocks)
    np.testing.assert_array_equal(lam_g[0], [5.0, 6.0, 1.0, 2.0, 0.0, 0.0])
    np.testing.assert_array_equal(lam_g[1], [8.0])
    np.testing.assert_array_equal(lam_g[2], [9.0])
    np.testing.assert_array_equal(lam_x, [0.0, 1.0, 2.0])
