"""What a client asks a fleet, checked before anything is sent (pure: no rclpy).

A refused request is a ``ValueError`` naming the field, so ``gaca task submit`` exits 2 with
it and a script sees at once which argument was wrong; nothing reaches the fleet.
"""

from __future__ import annotations

import math
import uuid
from dataclasses import dataclass
from typing import Any, Sequence

from gaca_ros.core.online.robot import DRAIN_POLICIES
from gaca_ros.core.online.scenario import NO_WINDOW, Task
from gaca_ros.wire import fleet as wire

#: The actions of ``robot_control.v1``.
ACTIONS = ("pause", "resume", "drain")
#: Longest task id the schema takes.
MAX_ID = 128


def _finite(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value):
        raise ValueError(f"{name}: must be a finite number, got {value!r}")
    return float(value)


def robot_id(value: Any, name: str = "robot") -> int:
    """A robot id: a non-negative integer."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{name}: must be a robot id (an integer >= 0), got {value!r}")
    return value


def task_id(value: Any) -> str:
    if not isinstance(value, str) or not 1 <= len(value) <= MAX_ID:
        raise ValueError(f"id: must be a string of 1..{MAX_ID} characters, got {value!r}")
    return value


@dataclass(frozen=True)
class TaskRequest:
    """A task to submit. ``position`` (x, y[, z]; the fleet plans in the plane, z is
    dropped), ``requires`` (capabilities), ``duration`` (seconds of work at the task),
    ``window`` (earliest start, deadline; seconds of the fleet's ROS time, as ``task.v1``
    says), ``priority`` (> 0), ``robot`` (pin to that robot),
    ``id`` (default: a fresh one)."""

    position: Sequence[float]
    requires: Sequence[str] = ()
    duration: float | None = None
    window: Sequence[float] | None = None
    priority: float | None = None
    robot: int | None = None
    id: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.position, (list, tuple)) or len(self.position) not in (2, 3):
            raise ValueError(f"position: must be X Y or X Y Z, got {self.position!r}")
        point = tuple(_finite("position", v) for v in self.position)
        object.__setattr__(self, "position", point)
        if isinstance(self.requires, str) or not all(
                isinstance(c, str) and c for c in self.requires):
            raise ValueError(f"requires: must be capability names, got {self.requires!r}")
        object.__setattr__(self, "requires", tuple(self.requires))
        if self.duration is not None and _finite("duration", self.duration) < 0:
            raise ValueError(f"duration: must not be negative, got {self.duration!r}")
        if self.window is not None:
            if not isinstance(self.window, (list, tuple)) or len(self.window) != 2:
                raise ValueError(f"window: must be two times A B, got {self.window!r}")
            start, end = (_finite("window", v) for v in self.window)
            if not 0 <= start <= end:
                raise ValueError(f"window: must have 0 <= A <= B, got {self.window!r}")
            object.__setattr__(self, "window", (start, end))
        if self.priority is not None and not _finite("priority", self.priority) > 0:
            raise ValueError(f"priority: must be positive, got {self.priority!r}")
        if self.robot is not None:
            robot_id(self.robot)
        object.__setattr__(self, "id", f"task-{uuid.uuid4().hex[:12]}" if self.id is None
                           else task_id(self.id))

    def encode(self) -> str:
        """The ``task.v1`` text of this one task."""
        assert self.id is not None  # set in __post_init__
        window = NO_WINDOW if self.window is None else (self.window[0], self.window[1])
        task = Task(self.id, (self.position[0], self.position[1]), 0.0,
                    frozenset(self.requires), self.duration or 0.0, window,
                    1.0 if self.priority is None else self.priority, robot=self.robot)
        return wire.encode_tasks([task])


def control(robot: int, action: str, policy: str = "reassign") -> wire.RobotControl:
    """A checked ``robot_control.v1`` request."""
    robot_id(robot)
    if action not in ACTIONS:
        raise ValueError(f"action: must be one of {', '.join(ACTIONS)}, got {action!r}")
    if policy not in DRAIN_POLICIES:
        raise ValueError(f"policy: must be one of {', '.join(DRAIN_POLICIES)}, got {policy!r}")
    return wire.RobotControl(robot, action, policy)
