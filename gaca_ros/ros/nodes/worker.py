"""The thread a robot's allocation runs on, fed by its executor (issue 22).

A robot's executor takes every neighbour's state and hands it to this thread. One job per
state woke the thread and moved the GIL between the two threads ~20 times a round; items
handed over while the thread is busy now wait in one batch that runs as one job
(:meth:`Worker.submit_item`). Order is kept exactly: a batch only takes items submitted
after the previous job, and any other job closes it, so every item still runs after every
job submitted before it and before every job submitted after it. Pure Python (no rclpy).
"""

from __future__ import annotations

import queue
import threading
from typing import Callable, Generic, TypeVar

T = TypeVar("T")


class Worker(Generic[T]):
    """One thread that runs jobs one at a time, in submission order.

    A job that raises is reported to ``on_error`` and the thread goes on: a robot whose
    worker died would look alive and never allocate again. ``handle`` takes one batch of
    items (:meth:`submit_item`), in the order they were submitted.
    """

    def __init__(self, name: str, handle: Callable[[list[T]], None],
                 on_error: Callable[[Exception], None]) -> None:
        self._jobs: queue.SimpleQueue[Callable[[], None] | None] = queue.SimpleQueue()
        self._handle = handle
        self._on_error = on_error
        self._lock = threading.Lock()
        self._open: list[T] | None = None  # the batch still taking items
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def submit(self, job: Callable[[], None]) -> None:
        """Run ``job`` after everything submitted so far."""
        with self._lock:
            self._open = None
            self._jobs.put(job)

    def submit_item(self, item: T) -> None:
        """Hand ``item`` to ``handle``, with the items submitted right after it (before the
        batch starts and before any other job) in the same call."""
        with self._lock:
            if self._open is not None:
                self._open.append(item)
                return
            batch = self._open = [item]
            self._jobs.put(lambda: self._run_batch(batch))

    def close(self, timeout: float) -> None:
        """Stop after the jobs submitted so far; wait up to ``timeout`` seconds for them
        (unless called from the thread itself)."""
        with self._lock:
            self._open = None
            self._jobs.put(None)
        if self._thread is not threading.current_thread():
            self._thread.join(timeout)

    def _run_batch(self, batch: list[T]) -> None:
        with self._lock:  # from here on, new items start a batch of their own
            if self._open is batch:
                self._open = None
        self._handle(batch)

    def _loop(self) -> None:
        while (job := self._jobs.get()) is not None:
            try:
                job()
            except Exception as exc:  # noqa: BLE001 - see the class docstring
                self._on_error(exc)
