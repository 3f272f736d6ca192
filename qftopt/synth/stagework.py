"""The global stage's work on ``--jobs`` processes: one pool for the whole stage, and ordered scans whose checks
run ahead in batches.

The stage's fixed data (the problem, the design family and its responses at the stage frequencies, the
prefilter fitter) reach each worker once, through the pool's initializer (:func:`qftopt.parallel.pool`, the
platform's start method: under spawn they are pickled once per worker); a task sends only its own item (a
frequency and its phase rows, a shape, a block of shapes). The pool is started on the first map that has
two items or more, and serves the stage's window bounds, quick prefilter checks and unstable-gain tests.
With one job, or inside a worker process, every map runs in-process.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Sequence
from typing import Self

from .. import parallel

_DATA: dict | None = None  # the stage's data, in a worker process


def _init(data: dict) -> None:
    global _DATA
    _DATA = data


def _call(task):
    fn, item = task
    return fn(_DATA, item)


class StageWork:
    """``map(fn, items)`` = ``[fn(data, item) for item in items]``, on up to ``jobs`` processes of one pool.

    ``fn`` is a module-level function (workers find it by name). Use as a context manager: the pool is shut
    down on exit.
    """

    def __init__(self, data: dict, jobs: int = 1):
        self.data = data
        self.jobs = 1 if mp.parent_process() is not None else max(1, int(jobs))  # no nested pools
        self._pool = None

    def map(self, fn: Callable[[dict, object], object], items: Sequence) -> list:
        items = list(items)
        if self.jobs <= 1 or len(items) < 2:
            return [fn(self.data, item) for item in items]
        if self._pool is None:
            self._pool = parallel.pool(self.jobs, _init, (self.data,))
        chunk = max(1, len(items) // (2 * self.jobs))
        return list(self._pool.map(_call, [(fn, item) for item in items], chunksize=chunk))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def first_passing(candidates: Sequence[int], known: dict[int, bool], check: Callable[[list[int]], list[bool]],
                  want: int, budget: int, ahead: dict[int, bool], chunk: int = 1) -> list[int]:
    """The first ``want`` candidates, in order, that pass.

    A candidate in ``known`` passes as it says, at no cost; at most ``budget`` others are checked (those beyond
    are skipped), and their verdicts are added to ``known``. ``check`` gives the verdicts of a list of
    candidates at once (in parallel): it is called on the next ``chunk`` candidates that the scan may reach
    (doubling each time, unless ``chunk`` is 1), and ``ahead`` keeps the verdicts found ahead of the scan for later scans. The result
    and the verdicts added to ``known`` are those of checking one candidate at a time, in order.
    """
    while True:
        out, visited, checks, missing = [], [], 0, []
        for pos, c in enumerate(candidates):
            if c not in known:
                if checks >= budget:
                    continue
                checks += 1
                if c not in ahead:
                    later = [d for d in candidates[pos:] if d not in known and d not in ahead]
                    missing = later[: min(chunk, budget - checks + 1)]
                    break
                visited.append(c)
            if known.get(c, ahead.get(c)):
                out.append(c)
            if len(out) >= want:
                break
        if not missing:
            known.update((c, ahead[c]) for c in visited)
            return out
        ahead.update(zip(missing, check(missing)))
        chunk *= 2 if chunk > 1 else 1  # one at a time stays so (no work ahead without processes to share it)
