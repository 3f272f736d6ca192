"""The global stage's shared work: a scan whose checks run ahead in batches gives what checking one candidate at
a time gives (against a plain loop typed here), and the stage pool maps like a list comprehension."""

from __future__ import annotations

import numpy as np
import pytest

from qftopt.synth.stagework import StageWork, first_passing


def one_at_a_time(candidates, known, verdict, want, budget):
    """The scan as a plain loop: known candidates are free, at most ``budget`` others are checked."""
    out, checks, checked = [], 0, []
    for c in candidates:
        if c not in known:
            if checks >= budget:
                continue
            checks += 1
            known[c] = verdict[c]
            checked.append(c)
        if known[c]:
            out.append(c)
        if len(out) >= want:
            break
    return out, checked


@pytest.mark.parametrize("seed", range(30))
def test_batched_scan_equals_the_one_at_a_time_scan(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 60))
    candidates = [int(c) for c in rng.permutation(200)[:n]]
    verdict = {c: bool(rng.random() < rng.uniform(0.05, 0.9)) for c in range(200)}
    known = {c: verdict[c] for c in candidates if rng.random() < 0.3}
    want, budget, chunk = int(rng.integers(1, 12)), int(rng.integers(0, 50)), int(rng.integers(1, 9))
    known0, expected_known = dict(known), dict(known)
    expected, checked = one_at_a_time(candidates, expected_known, verdict, want, budget)
    calls = []

    def check(items):
        calls.append(list(items))
        return [verdict[c] for c in items]

    ahead: dict[int, bool] = {}
    got = first_passing(candidates, known, check, want, budget, ahead, chunk)
    assert got == expected
    assert known == expected_known  # only what the plain loop checked is recorded as known
    asked = [c for batch in calls for c in batch]
    assert len(asked) == len(set(asked))  # no candidate is checked twice
    assert set(checked) <= set(asked) <= set(candidates) - set(expected_known) | set(checked)
    if chunk == 1:
        assert asked == checked  # one at a time: nothing is checked ahead
    # the same scan again, with what was checked ahead kept, checks nothing new
    again = first_passing(candidates, known0, check, want, budget, ahead, chunk)
    assert again == expected and [c for batch in calls for c in batch] == asked


def test_stage_pool_maps_in_order_in_processes_and_in_process():
    data = {f"k{i}": i * i for i in range(50)}
    items = [f"k{i}" for i in range(49, -1, -1)] + ["missing"]
    serial = [data.get(k) for k in items]
    with StageWork(data, jobs=2) as work:
        assert work.map(dict.get, items) == serial
        assert work.map(dict.get, items[:1]) == serial[:1]  # one item: in-process
    assert StageWork(data, jobs=1).map(dict.get, items) == serial
