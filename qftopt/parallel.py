"""Worker processes that run under every start method: fork (Linux), spawn (macOS, Windows) and forkserver.

A task is a module-level function of ``(data, i)``. ``data`` reaches each worker once, through the pool's
initializer: under fork the worker inherits it with the parent's memory (nothing is pickled), under spawn it
is pickled once per worker. Only the index and the (small) result cross a pipe per item. The pool takes the
platform's default start method (:func:`multiprocessing.get_context`), never a hard-coded one.
"""

from __future__ import annotations

import multiprocessing as mp
import pickle
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor

_WORKER: tuple[Callable, object] | None = None  # set in each worker by the initializer


def _init(fn: Callable, data) -> None:
    global _WORKER
    _WORKER = (fn, data)


def _call(i: int):
    fn, data = _WORKER
    return fn(data, i)


def pool(jobs: int, initializer: Callable | None = None, initargs: tuple = ()) -> ProcessPoolExecutor:
    """A process pool on the platform's default start method."""
    return ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context(), initializer=initializer,
                               initargs=initargs)


def pmap(fn: Callable[[object, int], object], data, n: int, jobs: int, chunksize: int | None = None) -> list:
    """``[fn(data, i) for i in range(n)]`` on up to ``jobs`` processes; serially with one job, for fewer than two
    items, and inside a worker process (no nested pools). ``chunksize``: items a worker takes at once (default
    n / (2 jobs)); 1 for items of very unequal cost, which a worker then takes one by one as it becomes free."""
    if jobs <= 1 or n < 2 or mp.parent_process() is not None:
        return [fn(data, i) for i in range(n)]
    with pool(min(jobs, n), _init, (fn, data)) as p:
        return list(p.map(_call, range(n), chunksize=chunksize or max(1, n // (2 * jobs))))


def forked() -> bool:
    """True when worker processes inherit the parent's memory (the fork start method)."""
    return mp.get_context().get_start_method() == "fork"


def picklable(obj) -> bool:
    """True if ``obj`` survives the pickling of a spawned worker's arguments (e.g. a progress callback)."""
    try:
        pickle.dumps(obj)
    except Exception:  # noqa: BLE001 - any failure to pickle means: not for a spawned worker
        return False
    return True
