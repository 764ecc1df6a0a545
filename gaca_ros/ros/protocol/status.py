"""What a node says about itself: one status that operators and tests read alike.

Pure (no rclpy): a node builds a :class:`NodeStatus` when asked (``node.status()``) and
publishes it every :data:`PERIOD` seconds as one ``diagnostic_msgs/DiagnosticStatus`` on
``/diagnostics`` (``ros/nodes/diagnostics.py``), where ``rqt_robot_monitor`` and the
diagnostic aggregator read it. Values are text, as ``diagnostic_msgs/KeyValue`` holds them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Mapping

#: Seconds between two publications on ``/diagnostics`` (diagnostic_updater's default).
PERIOD = 1.0
#: The reasons a node drops messages under, as keys: ``dropped.<reason>``.
DROPPED_PREFIX = "dropped."


@dataclass(frozen=True)
class NodeStatus:
    """One node's state. ``world`` is the experiment world's id or the fleet epoch
    (``"<number>/<proposer>"``); ``round`` counts its rounds; ``route_tasks`` is the length
    of the robot's current route in tasks (``None``: none yet)."""

    name: str
    robot_id: int | None = None
    phase: str = "idle"
    world: str | None = None
    round: int = 0
    received: int = 0
    sent: int = 0
    dropped: Mapping[str, int] = field(default_factory=dict)
    route_tasks: int | None = None
    #: the robots this one counts alive, itself included (``None``: not a fleet robot, or
    #: not localised yet); a start-up waits until every robot counts every other one
    peers: tuple[int, ...] | None = None

    def values(self) -> list[tuple[str, str]]:
        """Key/value pairs of the diagnostic message, in a fixed order."""
        out = [("robot_id", "" if self.robot_id is None else str(self.robot_id)),
               ("phase", self.phase), ("world", self.world or ""), ("round", str(self.round)),
               ("received", str(self.received)), ("sent", str(self.sent)),
               ("route_tasks", "" if self.route_tasks is None else str(self.route_tasks))]
        if self.peers is not None:
            out.append(("peers", ",".join(str(robot) for robot in self.peers)))
        out += [(DROPPED_PREFIX + reason, str(count))
                for reason, count in sorted(self.dropped.items()) if count]
        return out

    @property
    def message(self) -> str:
        """The one-line summary (``DiagnosticStatus.message``)."""
        where = f" in {self.world}, round {self.round}" if self.world else ""
        dropped = sum(self.dropped.values())
        return f"{self.phase}{where}" + (f", {dropped} dropped" if dropped else "")


def parse_peers(text: str) -> frozenset[int] | None:
    """The ``peers`` value of a status (:meth:`NodeStatus.values`) as ids; None if not one."""
    try:
        return frozenset(int(part) for part in text.split(",") if part)
    except ValueError:
        return None


def deaf_robots(initial: Iterable[int],
                peers: Mapping[int, frozenset[int]]) -> dict[int, list[int]]:
    """The initial robots that do not yet hear all the others (by their last ``peers``),
    each with the ones it misses; a robot that has said nothing misses them all."""
    everyone = set(initial)
    out = {robot: sorted(everyone - peers.get(robot, frozenset())) for robot in everyone}
    return {robot: missing for robot, missing in sorted(out.items()) if missing}
