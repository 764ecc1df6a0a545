"""A node's public status as ``/diagnostics`` carries it (``ros/protocol/status.py``)."""

from __future__ import annotations

from gaca_ros.ros.protocol.status import DROPPED_PREFIX, NodeStatus, parse_peers


def test_a_status_lists_its_values_in_order_and_only_the_reasons_that_dropped_something():
    status = NodeStatus("robot_3", 3, "running", "run:2:gaca", 4, received=9, sent=5,
                        dropped={"stale": 2, "json": 0, "duplicate": 1}, route_tasks=None)
    assert status.values() == [
        ("robot_id", "3"), ("phase", "running"), ("world", "run:2:gaca"), ("round", "4"),
        ("received", "9"), ("sent", "5"), ("route_tasks", ""),
        (DROPPED_PREFIX + "duplicate", "1"), (DROPPED_PREFIX + "stale", "2")]
    assert status.message == "running in run:2:gaca, round 4, 3 dropped"


def test_a_fleet_robot_status_names_the_robots_it_hears():
    status = NodeStatus("robot_1", 1, "idle", peers=(0, 1, 4))
    assert status.values()[-1] == ("peers", "0,1,4")
    assert parse_peers("0,1,4") == {0, 1, 4} and parse_peers("") == frozenset()
    assert parse_peers("0,x") is None
    assert "peers" not in dict(NodeStatus("robot_1", 1).values())  # not localised yet


def test_an_idle_status_says_so():
    status = NodeStatus("robot_0", 0)
    assert status.message == "idle" and ("world", "") in status.values()


def test_drop_counts_can_be_read_while_another_thread_counts_new_reasons():
    """Before: ``/diagnostics`` read the synchroniser's counter with a Python-level loop
    while the allocation worker added reasons to it, and the status timer died with
    "dictionary changed size during iteration" (seen in the fuzz flood test)."""
    import threading
    from collections import Counter
    from types import SimpleNamespace

    from gaca_ros.ros.nodes.robot import WorldRun

    run = WorldRun(world=None, started=0.0)  # type: ignore[arg-type]
    run.dropped["bad_json"] = 1
    counter: Counter[str] = Counter()
    run.sync = SimpleNamespace(counters=SimpleNamespace(dropped=counter))  # type: ignore
    stop = threading.Event()

    def count() -> None:
        k = 0
        while not stop.is_set():
            counter[f"reason-{k % 50_000}"] += 1
            k += 1

    worker = threading.Thread(target=count)
    worker.start()
    try:
        for _ in range(100):
            counts = run.drop_counts()
            assert counts["bad_json"] == 1
    finally:
        stop.set()
        worker.join()
    assert run.drop_counts()["bad_json"] == 1 and len(run.drop_counts()) > 1
