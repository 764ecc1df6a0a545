"""A node's :class:`~gaca_ros.ros.protocol.status.NodeStatus` on ``/diagnostics``, as the
ROS diagnostics tools expect it: one ``DiagnosticArray`` per period, level OK."""

from __future__ import annotations

from typing import Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from gaca_ros.ros.protocol import topics
from gaca_ros.ros.protocol.status import PERIOD, NodeStatus, parse_peers

#: Messages ``/diagnostics`` keeps per publisher (its readers take them at once).
DEPTH = 10


def diagnostic_array(status: NodeStatus, node: Node) -> DiagnosticArray:
    """``status`` as the message: name and hardware id from the node, values from it."""
    array = DiagnosticArray()
    array.header.stamp = node.get_clock().now().to_msg()
    array.status = [DiagnosticStatus(
        level=DiagnosticStatus.OK, name=f"{node.get_fully_qualified_name()}",
        message=status.message, hardware_id=status.name,
        values=[KeyValue(key=k, value=v) for k, v in status.values()])]
    return array


def publish_status(node: Node, status: Callable[[], NodeStatus],
                   period: float = PERIOD) -> None:
    """Publish ``status()`` of ``node`` on ``/diagnostics`` every ``period`` seconds."""
    publisher = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, DEPTH)
    node.create_timer(period, lambda: publisher.publish(diagnostic_array(status(), node)))


def heard_peers(array: DiagnosticArray, robot_of: Callable[[DiagnosticStatus], int | None]
                ) -> dict[int, frozenset[int]]:
    """The ``peers`` each robot's status in ``array`` names, by robot id; ``robot_of``
    says which robot a status is from (None: not one the reader follows)."""
    out: dict[int, frozenset[int]] = {}
    for status in array.status:
        robot = robot_of(status)
        peers = next((parse_peers(v.value) for v in status.values if v.key == "peers"), None)
        if robot is not None and peers is not None:
            out[robot] = peers
    return out
