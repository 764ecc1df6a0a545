"""Pose inputs and route outputs of a fleet robot: ROS messages <-> planar points.

The robot takes its position from whatever localisation the fleet runs: a
``geometry_msgs/PoseStamped`` (the default, and what the simulated fleet publishes),
``nav_msgs/Odometry`` or ``geometry_msgs/PoseWithCovarianceStamped`` (AMCL's
``amcl_pose``). Allocation is planar, so only ``x`` and ``y`` of the position are used.
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from nav_msgs.msg import Odometry, Path
from visualization_msgs.msg import Marker, MarkerArray

from gaca_ros.ros.protocol import topics
from gaca_ros.ros.protocol.fleet_params import POSE_TYPES

Point = tuple[float, float]


def _from_pose_stamped(msg: PoseStamped) -> Point:
    return (msg.pose.position.x, msg.pose.position.y)


def _from_covariance(msg: PoseWithCovarianceStamped | Odometry) -> Point:
    return (msg.pose.pose.position.x, msg.pose.pose.position.y)


_READERS: dict[str, tuple[type, Callable[[Any], Point]]] = {
    "pose_stamped": (PoseStamped, _from_pose_stamped),
    "odometry": (Odometry, _from_covariance),
    "pose_with_covariance": (PoseWithCovarianceStamped, _from_covariance),
}
assert set(_READERS) == set(POSE_TYPES)


def pose_reader(pose_type: str) -> tuple[type, Callable[[Any], Point]]:
    """The message type to subscribe to and how to read a point from it."""
    try:
        return _READERS[pose_type]
    except KeyError:
        raise ValueError(f"pose_type must be one of {', '.join(POSE_TYPES)}, got "
                         f"{pose_type!r}") from None


def pose_stamped(point: Point, stamp: Any, frame_id: str = topics.FRAME_ID) -> PoseStamped:
    """A planar point as a pose in ``frame_id`` (identity orientation)."""
    msg = PoseStamped()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    msg.pose.position.x, msg.pose.position.y = float(point[0]), float(point[1])
    msg.pose.orientation.w = 1.0
    return msg


def route_path(points: Sequence[Point], stamp: Any) -> Path:
    """The remaining route as ``nav_msgs/Path``: the pose first, then the tasks in order."""
    path = Path()
    path.header.frame_id = topics.FRAME_ID
    path.header.stamp = stamp
    path.poses = [pose_stamped(p, stamp) for p in points]
    return path


def route_markers(robot: int, points: Sequence[Point], stamp: Any) -> MarkerArray:
    """RViz markers of one robot's remaining route: a line from its pose through its tasks
    and a sphere per task, coloured by robot; an empty route deletes both."""
    from geometry_msgs.msg import Point as RosPoint

    hue = (robot * 0.61803398875) % 1.0  # golden-ratio hues: neighbours look different
    red, green, blue = (abs(((hue * 6 + shift) % 6) - 3) - 1 for shift in (0, 4, 2))
    out = MarkerArray()
    for kind, marker_id, scale in ((Marker.LINE_STRIP, 0, 0.1), (Marker.SPHERE_LIST, 1, 0.4)):
        marker = Marker()
        marker.header.frame_id = topics.FRAME_ID
        marker.header.stamp = stamp
        marker.ns = f"robot_{robot}"
        marker.id = marker_id
        marker.type = kind
        usable = points if kind == Marker.LINE_STRIP else points[1:]
        marker.action = Marker.ADD if len(usable) >= (2 if marker_id == 0 else 1) \
            else Marker.DELETE
        marker.scale.x = marker.scale.y = marker.scale.z = scale
        marker.pose.orientation.w = 1.0
        marker.color.r, marker.color.g, marker.color.b = (
            float(min(1.0, max(0.0, c))) for c in (red, green, blue))
        marker.color.a = 1.0
        marker.points = [RosPoint(x=float(x), y=float(y), z=0.0) for x, y in usable]
        out.markers.append(marker)
    return out
