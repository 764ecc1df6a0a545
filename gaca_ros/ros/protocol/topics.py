"""Every topic name of the fleet, in one place.

Names are relative, so pushing a whole fleet into a namespace (launch ``PushRosNamespace`` or
``--ros-args -r __ns:=/fleet1``) keeps its robots, coordinator and oracle on one bus and
apart from another fleet's. All shared topics carry ``std_msgs/String`` holding JSON of the
matching schema in ``msg_schemas/`` (see ``gaca_ros.wire.codec``).
"""

from __future__ import annotations

import re

#: Worlds to allocate (``world.v1``), coordinator -> robots and oracle.
WORLD = "gaca/world"
#: Robot states, one per robot per round (``state.v1``), robot -> robots.
STATE = "gaca/state"
#: Final result of each robot for each world (``result.v1``), robot -> coordinator.
RESULT = "gaca/result"
#: The MILP oracle's optimum for each world asked for (``oracle.v1``), oracle -> coordinator.
OPTIMUM = "gaca/optimum"
#: Worlds the oracle is asked to solve (``world.v1`` with ``oracle`` set), coordinator ->
#: oracle. A topic of its own with a deep history: the world topic keeps only the current
#: world, so a late oracle would miss the others, and re-sending one there would make the
#: robots abandon the world they are running.
ORACLE_REQUEST = "gaca/oracle_request"
#: ``visualization_msgs/MarkerArray`` of every route of the last world, for RViz.
MARKERS = "gaca/markers"

#: Node names the coordinator recognises its fleet by (with ``robot_<id>``), in its namespace.
COORDINATOR_NODE = "gaca_coordinator"
ORACLE_NODE = "gaca_oracle"

#: Frame of the route ``nav_msgs/Path`` and the markers: world coordinates are planar.
FRAME_ID = "map"


def robot_node_name(robot_id: int) -> str:
    """Node name of robot ``robot_id`` (also the namespace of its own topics)."""
    return f"robot_{robot_id}"


_ROBOT_NAME = re.compile(r"/?robot_(0|[1-9][0-9]*)")


def robot_id_of(name: str) -> int | None:
    """The id in a robot's node name or namespace (``robot_3``, ``/robot_3``), the inverse
    of :func:`robot_node_name`; None for any other name (``robot_03`` included: no robot
    is named so)."""
    match = _ROBOT_NAME.fullmatch(name)
    return None if match is None else int(match.group(1))


def route_topic(robot_id: int) -> str:
    """Robot ``robot_id``'s route as ``nav_msgs/Path`` (poses at its tasks, in order), the
    type a navigation stack's path follower consumes."""
    return f"{robot_node_name(robot_id)}/route"


# ---------------------------------------------------------------- fleet mode
# Fleet-wide topics are absolute, so robots that live in their own namespaces (Nav2's
# multi-robot convention: ``/robot_3/...``) share them; per-robot topics are relative and
# resolve inside the robot's namespace.

#: Tasks announced by anyone (``task.v1``), any node -> robots.
FLEET_TASKS = "/fleet/tasks"
#: Task cancellations (``cancel.v1``), any node -> robots.
FLEET_CANCEL = "/fleet/cancel"
#: An operator's word on one robot (``robot_control.v1``: pause, resume, drain), any task
#: source -> robots.
FLEET_ROBOT_CONTROL = "/fleet/robot_control"
#: RViz's "2D Goal Pose" default topic: a ``geometry_msgs/PoseStamped`` becomes a task.
GOAL_POSE = "/goal_pose"
#: Online robot states (``fleet_state.v1``), robot -> robots.
FLEET_STATE = "/fleet/state"
#: What each robot says about each task (``task_status.v1``), reliable + transient local.
TASK_STATUS = "/fleet/task_status"
#: Robots' online events (``fleet_event.v1``), for observers and bags.
FLEET_EVENTS = "/fleet/events"
#: The simulated fleet's control (kills, joins) and its start time (``std_msgs/String``).
SIM_CONTROL = "/fleet/sim/control"
SIM_START = "/fleet/sim/start"
#: Simulated time (``rosgraph_msgs/Clock``).
CLOCK = "/clock"
#: The occupancy map (``nav_msgs/OccupancyGrid``, transient local), as Nav2's map_server
#: publishes it: fleet robots cost their tasks on it; ``gaca fleet``'s sim publishes it.
MAP = "/map"
#: ``diagnostic_msgs/DiagnosticArray``: every node's public status (``protocol.status``).
DIAGNOSTICS = "/diagnostics"

#: Per-robot, relative: the pose in (type by parameter), the remaining route as
#: ``nav_msgs/Path`` from the pose, the next goal for a Nav2 client, RViz markers.
ROBOT_POSE = "pose"
ROBOT_ROUTE = "gaca/route"
ROBOT_NEXT_GOAL = "gaca/next_goal"
ROBOT_MARKERS = "gaca/markers"


def robot_namespace(robot_id: int) -> str:
    """Namespace of robot ``robot_id`` in fleet mode (``/robot_3``)."""
    return f"/{robot_node_name(robot_id)}"


def robot_topic(robot_id: int, relative: str) -> str:
    """Absolute name of robot ``robot_id``'s ``relative`` topic (for the sim, observers)."""
    return f"{robot_namespace(robot_id)}/{relative}"
