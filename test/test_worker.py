"""The robot's allocation thread: batched hand-over without reordering (issue 22)."""

from __future__ import annotations

import threading

from gaca_ros.ros.nodes.worker import Worker

DEADLINE = 10.0


class _Log:
    """What the worker ran, in order: ``("job", name)`` or ``("batch", items)``."""

    def __init__(self) -> None:
        self.events: list[tuple[str, object]] = []
        self.errors: list[Exception] = []
        self.done = threading.Event()

    def batch(self, items: list[str]) -> None:
        self.events.append(("batch", list(items)))
        if "fail" in items:
            raise RuntimeError("handler failed")

    def job(self, name: str):
        return lambda: self.events.append(("job", name))


def _blocked_worker(log: _Log) -> tuple[Worker[str], threading.Event, threading.Event]:
    """A worker held inside its first job until the returned ``release`` is set."""
    worker: Worker[str] = Worker("test-worker", log.batch, on_error=log.errors.append)
    entered, release = threading.Event(), threading.Event()

    def hold() -> None:
        entered.set()
        assert release.wait(DEADLINE)

    worker.submit(hold)
    assert entered.wait(DEADLINE)
    return worker, entered, release


def test_items_handed_over_while_busy_run_as_one_batch_in_order() -> None:
    log = _Log()
    worker, _, release = _blocked_worker(log)
    for item in ("a", "b", "c"):
        worker.submit_item(item)
    worker.submit(log.done.set)
    release.set()
    assert log.done.wait(DEADLINE)
    assert log.events == [("batch", ["a", "b", "c"])]
    worker.close(DEADLINE)


def test_a_job_between_items_closes_the_batch_and_keeps_the_order() -> None:
    log = _Log()
    worker, _, release = _blocked_worker(log)
    worker.submit_item("a")
    worker.submit_item("b")
    worker.submit(log.job("start"))  # e.g. a new world's start: later states come after it
    worker.submit_item("c")
    worker.submit(log.job("tick"))
    worker.submit_item("d")
    worker.submit_item("e")
    worker.submit(log.done.set)
    release.set()
    assert log.done.wait(DEADLINE)
    assert log.events == [("batch", ["a", "b"]), ("job", "start"), ("batch", ["c"]),
                          ("job", "tick"), ("batch", ["d", "e"])]
    worker.close(DEADLINE)


def test_an_item_after_its_batch_started_waits_for_the_next_one() -> None:
    log = _Log()
    started, release = threading.Event(), threading.Event()

    def handle(items: list[str]) -> None:
        log.batch(items)
        if items == ["a"]:
            started.set()
            assert release.wait(DEADLINE)

    worker: Worker[str] = Worker("test-worker", handle, on_error=log.errors.append)
    worker.submit_item("a")
    assert started.wait(DEADLINE)
    worker.submit_item("b")  # the running batch is closed: "b" opens the next
    worker.submit_item("c")
    worker.submit(log.done.set)
    release.set()
    assert log.done.wait(DEADLINE)
    assert log.events == [("batch", ["a"]), ("batch", ["b", "c"])]
    worker.close(DEADLINE)


def test_a_failing_batch_is_reported_and_the_worker_goes_on() -> None:
    log = _Log()
    worker, _, release = _blocked_worker(log)
    worker.submit_item("fail")
    worker.submit(log.job("after"))
    worker.submit(log.done.set)
    release.set()
    assert log.done.wait(DEADLINE)
    assert [str(e) for e in log.errors] == ["handler failed"]
    assert log.events == [("batch", ["fail"]), ("job", "after")]
    worker.close(DEADLINE)
