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

from shapehandles.errors import ShapeHandlesError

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
