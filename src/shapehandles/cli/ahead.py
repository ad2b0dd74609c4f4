"""Torch-free work that a command starts before it imports torch, done meanwhile in a forked child.

``import torch`` holds the interpreter for 1.3-2 s of a short command such as ``parse``, and
reading and sampling a large or messy mesh holds it for another 0.5-0.9 s (libigl keeps the
GIL), so threads cannot overlap the two; a forked child can, on a second core.
``with ahead(fn, *args) as pending:`` starts ``fn(*args)``, which must return a numpy array, in a
child; ``pending.result()`` gives the array. The child is forked only where that is safe and
useful: on Linux, more than one usable core, no other Python thread, torch not yet imported.
Otherwise, and whenever the child does not deliver (an error, a crash, a signal), ``result()``
runs ``fn`` in this process, so results and errors are exactly those of the plain call.
Leaving the block reaps the child (killing it first if it still runs).
"""

from __future__ import annotations

import io
import os
import signal
import sys
import threading
from collections.abc import Callable

import numpy as np


def can_fork() -> bool:
    """Whether a child would run beside this process, safely: see the module docstring."""
    return (
        sys.platform.startswith("linux")
        and len(os.sched_getaffinity(0)) > 1
        and threading.active_count() == 1
        and "torch" not in sys.modules
    )


class Ahead:
    """``fn(*args)`` running in a forked child, or deferred to :meth:`result` (see module docstring)."""

    def __init__(self, fn: Callable[..., np.ndarray], *args):
        self._fn, self._args = fn, args
        self._pid, self._read = None, None
        self.from_child = False  # whether result() gave the child's array
        if can_fork():
            self._start()

    def _start(self) -> None:
        read, write = os.pipe()
        pid = os.fork()
        if pid == 0:  # the child: deliver the array, or nothing (the parent then runs fn itself)
            code = 1
            try:
                os.close(read)
                signal.signal(signal.SIGINT, signal.SIG_DFL)
                signal.signal(signal.SIGTERM, signal.SIG_DFL)
                buffer = io.BytesIO()  # np.save cannot write to a pipe itself (it asks for the position)
                np.save(buffer, np.asarray(self._fn(*self._args)), allow_pickle=False)
                with os.fdopen(write, "wb") as out:
                    out.write(buffer.getbuffer())
                code = 0
            except BaseException:  # noqa: BLE001 - the parent repeats the call and raises it there
                pass
            finally:
                os._exit(code)
        os.close(write)
        self._pid, self._read = pid, read

    def result(self) -> np.ndarray:
        """The array: the child's, or ``fn(*args)`` computed here."""
        if self._pid is not None:
            fd, self._read = self._read, None  # the file object owns (and closes) it from here on
            with os.fdopen(fd, "rb") as pipe:
                data = pipe.read()
            _, status = os.waitpid(self._pid, 0)
            self._pid = None
            if os.waitstatus_to_exitcode(status) == 0:
                try:
                    array = np.load(io.BytesIO(data), allow_pickle=False)
                except (ValueError, OSError, EOFError):
                    pass
                else:
                    self.from_child = True
                    return array
        return self._fn(*self._args)

    def close(self) -> None:
        """Stop and reap a child whose result was not taken."""
        if self._read is not None:
            os.close(self._read)
            self._read = None
        if self._pid is not None:
            try:
                os.kill(self._pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            os.waitpid(self._pid, 0)
            self._pid = None

    def __enter__(self) -> Ahead:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def ahead(fn: Callable[..., np.ndarray], *args) -> Ahead:
    """Start ``fn(*args)`` in a forked child where :func:`can_fork` says so."""
    return Ahead(fn, *args)
