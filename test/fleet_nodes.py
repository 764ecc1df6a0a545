"""A signed fleet robot node for in-process tests of what its handlers take and drop."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


@contextmanager
def signed_fleet_robot(ros_context: Any, directory: Path, *,
                       robots: int) -> Iterator[tuple[Any, Any, list[str]]]:
    """Fleet robot 0 of a ``robots``-strong fleet with a fresh keystore in ``directory``:
    yields (keystore, node, the texts it published on the state topic, captured instead of
    sent); the node has had a first pose at the origin and is destroyed on exit."""
    from geometry_msgs.msg import PoseStamped
    from rclpy.parameter import Parameter

    from gaca_ros.ros.nodes.fleet_robot import FleetRobotNode
    from gaca_ros.wire.trust import Keystore, create_keystore

    keys = Keystore.load(create_keystore(directory / "keys", robots=robots))
    node = FleetRobotNode(0, context=ros_context, parameter_overrides=[
        Parameter("keystore", value=str(keys.directory)),
        Parameter("fleet_size", value=robots)])
    sent: list[str] = []
    node._state_pub.publish = lambda msg: sent.append(msg.data)
    try:
        pose = PoseStamped()
        pose.header.frame_id = "map"
        node._on_pose(pose)
        yield keys, node, sent
    finally:
        node.destroy_node()
