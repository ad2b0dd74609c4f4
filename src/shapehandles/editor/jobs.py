"""The editor's model calls, one at a time off the event loop, and the status line that reports them.

While a job runs, its message ("Adapting the rest of the shape...") stays on the status line's
first line until the job ends and shows its result; what happens meanwhile (a save, a click
that must wait) goes on a second line. With a checkpoint the editor first runs one throw-away
model call (:meth:`Jobs.warm_up`): the first call of a process pays for lazy imports and
first-use set-up (9.9 s for the demo's VAE, against about 0.5 s warm), and a user's first
click should not. The worker is a daemon thread; stopping the editor waits a bounded time for the call that runs.
"""

from __future__ import annotations

import contextlib
import queue
import threading
from collections.abc import Callable

from shapehandles.errors import ShapeHandlesError

WARMING = "Warming up the model (its first call is slow)..."
READY = "Model ready."
BUSY = "The model is still busy: wait for it to finish, then try again."
CLOSE_WAIT_S = 15.0  # at most this long for a running model call when the editor stops


class Jobs:
    """Runs model jobs on one worker thread and shows what runs on ``status`` (a markdown widget)."""

    def __init__(self, status) -> None:
        self._status = status
        self._note: str = status.content
        self._job: str | None = None
        self._shown = threading.Lock()  # guards _job, _note and the widget
        self._busy = threading.Lock()  # held from a job's submission to its end
        self._warm = threading.Event()
        self._warm.set()
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._work, name="editor-model", daemon=True)
        self._thread.start()

    @property
    def text(self) -> str:
        return self._status.content

    def say(self, text: str) -> None:
        """Show a note; below the running job's message while there is one."""
        with self._shown:
            self._note = text
            self._show()

    def finish(self, text: str) -> None:
        """End the running job's message (if any) and show ``text``, its result."""
        with self._shown:
            self._job, self._note = None, text
            self._show()

    def _show(self) -> None:
        self._status.content = self._note if self._job is None else f"{self._job}  \n{self._note}".rstrip()

    def submit(self, job: Callable[[], None], message: str) -> bool:
        """Queue ``job`` (which ends with :meth:`finish`) and show ``message`` until it does.

        Refused, with a note under the running job's message, while another job is queued or runs.
        """
        if not self._busy.acquire(blocking=False):
            self.say(BUSY)
            return False
        with self._shown:
            self._job, self._note = message, ""
            self._show()

        def run() -> None:
            try:
                job()
            except ShapeHandlesError as e:
                self.finish(f"**error:** {e}")
            except Exception as e:  # noqa: BLE001 - a failed model call must not kill the editor
                self.finish(f"**error:** {type(e).__name__}: {e}")
            finally:
                self._busy.release()

        self._queue.put(run)
        return True

    def warm_up(self, call: Callable[[], object]) -> None:
        """Run ``call`` first on the worker, its result thrown away; a job submitted meanwhile waits for it."""
        self._warm.clear()
        with self._shown:
            self._job = WARMING
            self._show()

        def run() -> None:
            try:
                call()
                said = READY
            except Exception as e:  # noqa: BLE001 - say so now; each real call reports its own error
                said = f"**error:** the model's warm-up call failed: {type(e).__name__}: {e}"
            finally:
                self._warm.set()
            with self._shown:
                if self._job == WARMING:  # no user job took the status line meanwhile
                    self._job, self._note = None, said
                    self._show()

        self._queue.put(run)

    def wait_warm(self, timeout: float | None = None) -> bool:
        """Block until the warm-up (if any) has ended; ``False`` on timeout."""
        return self._warm.wait(timeout)

    def _work(self) -> None:
        while (job := self._queue.get()) is not None:
            job()

    def close(self, timeout: float = CLOSE_WAIT_S) -> None:
        """Stop the worker: wait (up to ``timeout`` s) for the running job, drop the queued ones.

        The wait matters at exit: a process that ends while a model call runs may abort in torch.
        """
        with contextlib.suppress(queue.Empty):
            while True:
                self._queue.get_nowait()
        self._queue.put(None)
        self._thread.join(timeout)
