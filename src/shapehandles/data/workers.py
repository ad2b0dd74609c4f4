"""The worker processes of ``prepare --workers N``: they die with the command and never write after it.

Each worker asks for SIGTERM when its parent dies (:mod:`shapehandles.lifeline`), checks before
every write that its parent is still the one that started it, and ignores Ctrl-C (the parent
handles it and stops the pool). SIGTERM in the middle of a shape unwinds it, so the atomic
writes remove their temporaries, then the worker exits; an idle worker exits at once.

:func:`time_limit` bounds one shape's work, in a worker or in the command itself (``--workers 1``).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from typing import Any, TypeVar

from shapehandles.lifeline import die_with_parent
from shapehandles.threads import ENV as THREADS_ENV
from shapehandles.threads import inline_only, threads_for

T = TypeVar("T")

_parent: int | None = None  # set in a worker: the pid of the command that started it
_busy = False  # a worker is inside a shape (SIGTERM must unwind it, not cut it)
_stopping = False  # a worker is unwinding after a SIGTERM


class Orphaned(BaseException):
    """Raised in a worker whose parent is gone (or that is being stopped): unwind and exit."""


def check_parent() -> None:
    """Raise :class:`Orphaned` in a worker whose parent is gone (a no-op outside workers)."""
    if _parent is not None and os.getppid() != _parent:
        raise Orphaned


class TimedOut(BaseException):
    """Raised in a shape that ran past its time limit. A ``BaseException``, so that no ``except
    Exception`` in the code it interrupts (a loader trying the next segmentation) takes it for that
    code's own failure."""


@contextmanager
def time_limit(seconds: float | None) -> Iterator[None]:
    """Raise :class:`TimedOut` in the body once it has run ``seconds`` (``None`` or 0: no limit).

    A SIGALRM timer of the main thread (the only one a worker or ``--workers 1`` runs shapes in;
    elsewhere, or without SIGALRM, there is no limit). Python takes the signal between bytecodes,
    so one long native call (a numba kernel) runs to its end before the shape stops. Where the
    signal lands in code that cannot raise (a ``__del__``, a ``gc`` callback: Python prints
    "Exception ignored" and goes on), the body runs on, and ``TimedOut`` is raised when it ends;
    meanwhile ``sys.unraisablehook`` drops such an ignored ``TimedOut`` instead of printing it.
    """
    if not seconds or not hasattr(signal, "setitimer") or threading.current_thread() is not threading.main_thread():
        yield
        return
    fired = False

    def on_alarm(signum: int, frame: Any) -> None:
        nonlocal fired
        fired = True
        raise TimedOut(seconds)

    hook = sys.unraisablehook

    def on_unraisable(unraisable: Any) -> None:
        if not isinstance(unraisable.exc_value, TimedOut):  # ours is raised again below; others as before
            hook(unraisable)

    previous = signal.signal(signal.SIGALRM, on_alarm)
    sys.unraisablehook = on_unraisable
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        with inline_only():  # the limited work stays on this thread (threads.inline_only)
            yield
        if fired:  # the raise was swallowed on its way up: the limit holds all the same
            raise TimedOut(seconds)
    finally:
        try:
            signal.setitimer(signal.ITIMER_REAL, 0)
        finally:
            signal.signal(signal.SIGALRM, previous)
            sys.unraisablehook = hook


def _on_sigterm(signum: int, frame: Any) -> None:
    global _stopping
    if _stopping:  # a second request (the pool's own clean-up sends one too) must not cut the unwinding
        return
    if _busy:
        _stopping = True
        raise Orphaned
    os._exit(128 + signum)


def preload_native() -> None:
    """Import the compiled extensions that shapes need before a stop request can arrive.

    A stop (SIGTERM, Ctrl-C) raises at the next Python step, and libigl's nanobind module runs
    Python code while it initialises: a stop there cannot unwind through its C++ frames and
    aborts the process with a C++ ``terminate`` message instead of the one clean line.
    """
    import igl  # noqa: F401


def _init_worker(parent: int, threads: int) -> None:
    global _parent
    import torch

    preload_native()  # before the SIGTERM handler below: a stop now just ends the worker
    torch.set_num_threads(threads)  # the workers share the cores (shapehandles.threads)
    os.environ[THREADS_ENV] = str(threads)  # and so do the numba kernels run on threads (threads.map_rows)
    _parent = parent
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _on_sigterm)
    die_with_parent(signal.SIGTERM)
    if os.getppid() != parent:  # the parent died before the request above
        os._exit(128 + signal.SIGTERM)


def run_guarded(fn: Callable[..., T], *args: Any) -> T:
    """Run ``fn(*args)`` in a worker; exit the worker (after unwinding) if it is orphaned or stopped."""
    global _busy
    _busy = True
    try:
        return fn(*args)
    except Orphaned:
        os._exit(128 + signal.SIGTERM)
    finally:
        _busy = False


def start_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` processes (forked where the platform can) bound to this process."""
    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
    return ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                               initargs=(os.getpid(), threads_for(workers)))


def stop_pool(pool: ProcessPoolExecutor, grace: float = 5.0) -> None:
    """Drop the queued work and end the workers now: SIGTERM, then SIGKILL after ``grace`` seconds.

    The pool is shut down (waiting) only once its workers are dead, so its manager thread has
    ended and closed its wake-up pipe before the interpreter exits: CPython 3.11's exit hook
    otherwise races that thread and can print an ``OSError: Bad file descriptor`` traceback
    after the command's one clear line.
    """
    procs = mp.active_children()
    for p in procs:
        p.terminate()
    for p in procs:
        p.join(grace)
        if p.is_alive():
            p.kill()
            p.join()
    pool.shutdown(wait=True, cancel_futures=True)
