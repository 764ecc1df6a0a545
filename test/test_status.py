"""A node's public status as ``/diagnostics`` carries it (``ros/protocol/status.py``)."""

from __future__ import annotations

from gaca_ros.ros.protocol.status import DROPPED_PREFIX, NodeStatus


def test_a_status_lists_its_values_in_order_and_only_the_reasons_that_dropped_something():
    status = NodeStatus("robot_3", 3, "running", "run:2:gaca", 4, received=9, sent=5,
                        dropped={"stale": 2, "json": 0, "duplicate": 1}, route_tasks=None)
    assert status.values() == [
        ("robot_id", "3"), ("phase", "running"), ("world", "run:2:gaca"), ("round", "4"),
        ("received", "9"), ("sent", "5"), ("route_tasks", ""),
        (DROPPED_PREFIX + "duplicate", "1"), (DROPPED_PREFIX + "stale", "2")]
    assert status.message == "running in run:2:gaca, round 4, 3 dropped"


def test_an_idle_status_says_so():
    status = NodeStatus("robot_0", 0)
    assert status.message == "idle" and ("world", "") in status.values()
