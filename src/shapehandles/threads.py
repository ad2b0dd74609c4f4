"""How many intra-op threads a process gets: the cores it may run on, split among its siblings.

By default a command uses every core the process may use (``os.sched_getaffinity``: a SLURM or
taskset mask counts, not the machine's total); ``SHAPEHANDLES_THREADS`` overrides it. Processes
that run side by side (the demo's two trainings, ``prepare --workers N``) each take their share,
so the OpenMP threads of all of them never outnumber the cores: oversubscribed OpenMP threads
spin against each other and made single ops up to 100x slower here (batch norm on (32, 256):
63 ms with 2 threads on a busy 2-core machine, 0.5 ms with 1).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

from shapehandles.errors import ShapeHandlesError

T = TypeVar("T")

ENV = "SHAPEHANDLES_THREADS"


def available_cores() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not Linux
        return max(1, os.cpu_count() or 1)


def threads_for(processes: int = 1) -> int:
    """Threads for one of ``processes`` processes sharing the cores (``SHAPEHANDLES_THREADS`` wins)."""
    value = os.environ.get(ENV)
    if value is not None and value.strip():
        try:
            n = int(value)
        except ValueError:
            n = 0
        if n < 1:
            raise ShapeHandlesError(f"{ENV} must be a whole number >= 1, got {value!r}")
        return n
    return max(1, available_cores() // max(1, processes))


@contextmanager
def torch_threads(n: int = 1) -> Iterator[None]:
    """Run torch on ``n`` threads inside the block (``0``: unchanged), then restore the setting.

    The setting is process-wide: another thread running torch meanwhile shares it. (Here rather
    than beside the models, so that torch-only callers such as ``parse --refine`` need not import them.)"""
    import torch

    before = torch.get_num_threads()
    if n > 0:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


_pool: ThreadPoolExecutor | None = None
_pool_size = 0
_POOL_NAME = "shapehandles-rows"


def _forget_pool() -> None:
    global _pool, _pool_size
    _pool, _pool_size = None, 0  # a forked child has none of its parent's threads: it starts its own pool


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_pool)


def _shared_pool(k: int) -> ThreadPoolExecutor:
    """The process's pool of at least ``k`` threads (grown on demand)."""
    global _pool, _pool_size
    if _pool is None or _pool_size < k:
        if _pool is not None:
            _pool.shutdown(wait=False)
        _pool, _pool_size = ThreadPoolExecutor(k, thread_name_prefix=_POOL_NAME), k
    return _pool


_inline = 0  # > 0 inside inline_only()


@contextmanager
def inline_only() -> Iterator[None]:
    """Run :func:`map_rows` and :func:`beside` work inline, on the calling thread, in this block.

    For code under a SIGALRM time limit (``prepare``'s per-shape limit): the alarm stops only the
    main thread, so work on pool threads would run on after a timeout (a hang there would never
    end, and the next shape's work would queue behind it).
    """
    global _inline
    _inline += 1
    try:
        yield
    finally:
        _inline -= 1


def _in_pool() -> bool:
    # work started from a pool thread runs inline: pool threads waiting on each other could deadlock
    return _inline > 0 or threading.current_thread().name.startswith(_POOL_NAME)


def map_rows(fn: Callable[[slice], T], n: int, min_rows: int = 2048) -> list[T]:
    """``fn`` on contiguous slices of ``range(n)``, one per thread of :func:`threads_for` (no more
    than one per ``min_rows`` rows), in order. For numba kernels compiled ``nogil=True``: they run
    side by side, and since each row is computed on its own the result does not depend on the
    thread count."""
    k = 1 if _in_pool() else max(1, min(threads_for(), n // max(1, min_rows)))
    edges = [round(i * n / k) for i in range(k + 1)]
    slices = [slice(a, b) for a, b in zip(edges[:-1], edges[1:])]
    if k == 1:
        return [fn(slices[0])]
    pool = _shared_pool(k)  # k - 1 for these, one more for work started with beside()
    rest = [pool.submit(fn, sl) for sl in slices[1:]]
    first = fn(slices[0])  # the calling thread takes a share too
    return [first, *(f.result() for f in rest)]


def beside(fn: Callable[[], T]) -> Callable[[], T]:
    """Start ``fn()`` on a pool thread when this process has more than one thread; returns the
    call that waits for its result (and re-raises its error). With one thread ``fn`` runs only
    when that call is made, as if it had been written there. Independent work (sampling a mesh,
    building a k-d tree) then overlaps a numba kernel compiled ``nogil=True``."""
    if _in_pool() or threads_for() < 2:
        return fn
    return _shared_pool(threads_for()).submit(fn).result
