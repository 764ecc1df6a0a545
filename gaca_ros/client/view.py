"""What a client knows of a fleet, folded from its topics (pure: no rclpy).

The fleet has no server to ask: every robot says what it knows of each task on the status
topic (``task_status.v1``, several robots per task), its own state on the state topic and
its events on the event topic. :class:`FleetView` turns those into one answer per task
and per robot, the answer of ``gaca task status``, ``gaca robots`` and the dashboard: a
task's status is its first final word (done, cancelled), else the newest word of a robot
that holds it (assigned, active), else unassignable when an epoch found nobody able to do
it, else pending; a robot is lost when an event says so after its last state.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from gaca_ros.core.online.robot import RobotState
from gaca_ros.core.online.scenario import Point, Task
from gaca_ros.wire.fleet import TaskStatus

#: Statuses that end a task.
FINAL = ("done", "cancelled")
#: Of two words about a task at one time, the later stage wins.
_STAGE = {"pending": 0, "assigned": 1, "active": 2, "waiting": 2}
#: Events the view keeps for the dashboard's log.
EVENT_MEMORY = 200


@dataclass(frozen=True)
class TaskInfo:
    """One task as the fleet says it is (``gaca task status``)."""

    id: str
    status: str
    robot: int | None
    expected_finish: float | None
    finish: float | None
    position: Point | None
    time: float  # ROS time of the word this comes from

    @property
    def final(self) -> bool:
        return self.status in FINAL

    def line(self) -> dict[str, Any]:
        return {"id": self.id, "status": self.status, "robot": self.robot,
                "expected_finish": self.expected_finish, "finish": self.finish}


@dataclass(frozen=True)
class RobotInfo:
    """One robot as its last state says (``gaca robots``)."""

    id: int
    pose: Point
    route: tuple[str, ...]
    capabilities: tuple[str, ...]
    state: str  # active | paused | draining | lost
    time: float  # ROS time of its last state

    def line(self) -> dict[str, Any]:
        return {"id": self.id, "pose": list(self.pose), "route": list(self.route),
                "capabilities": list(self.capabilities), "state": self.state}


@dataclass
class FleetView:
    """See the module docstring. ``version`` grows with every change (for pollers)."""

    version: int = 0
    _words: dict[str, TaskStatus] = field(default_factory=dict)
    _positions: dict[str, Point] = field(default_factory=dict)
    _states: dict[int, RobotState] = field(default_factory=dict)
    _lost: dict[int, float] = field(default_factory=dict)
    _unassignable: dict[str, float] = field(default_factory=dict)  # task -> when said
    events: deque[dict[str, Any]] = field(default_factory=lambda: deque(maxlen=EVENT_MEMORY))

    # ------------------------------------------------------------------ inputs
    def announced(self, tasks: list[Task]) -> None:
        """Tasks seen on the task topic (their positions; anyone's)."""
        for task in tasks:
            if task.id not in self._positions:
                self._positions[task.id] = task.position
                self.version += 1

    def status(self, word: TaskStatus) -> None:
        """One robot's word on one task."""
        current = self._words.get(word.id)
        if current is not None and (current.status in FINAL or word.status == "pending"):
            return
        if current is None or word.status in FINAL or current.status == "pending" \
                or (word.time, _STAGE[word.status]) >= (current.time, _STAGE[current.status]):
            self._words[word.id] = word
            self.version += 1

    def state(self, state: RobotState) -> None:
        """A robot's state (its pose, route and mode); its open tasks' positions."""
        known = self._states.get(state.sender)
        if known is not None and known.time > state.time:
            return
        self._states[state.sender] = state
        for task in state.knowledge.tasks.values():
            self._positions.setdefault(task.id, task.position)
        self.version += 1

    def event(self, by: int, record: dict[str, Any]) -> None:
        """A robot's event (``fleet_event.v1``): the log, and robots lost."""
        if record.get("event") == "robot_lost":
            robot = int(record["robot"])
            self._lost[robot] = max(self._lost.get(robot, -math.inf), float(record["time"]))
        elif record.get("event") == "unassignable":
            task = str(record["task"])
            self._unassignable[task] = max(self._unassignable.get(task, -math.inf),
                                           float(record["time"]))
        self.events.append({**record, "by": by})
        self.version += 1

    # ----------------------------------------------------------------- answers
    def task(self, task_id: str) -> TaskInfo | None:
        word = self._words.get(task_id)
        said = self._unassignable.get(task_id)
        if word is None and said is None:
            return None
        if word is None or (word.status == "pending" and said is not None
                            and said >= word.time):
            assert said is not None
            return TaskInfo(task_id, "unassignable", None, None, None,
                            self._positions.get(task_id), said)
        finish = word.finish if word.finish is not None else \
            word.time if word.status == "done" else None
        return TaskInfo(task_id, word.status, word.robot, word.expected_finish, finish,
                        self._positions.get(task_id), word.time)

    def tasks(self) -> list[TaskInfo]:
        """Every task some robot spoke of, by id."""
        ids = sorted(set(self._words) | set(self._unassignable))
        return [info for info in map(self.task, ids) if info is not None]

    def robot(self, robot_id: int) -> RobotInfo | None:
        state = self._states.get(robot_id)
        if state is None:
            return None
        lost = self._lost.get(robot_id, -math.inf) > state.time
        return RobotInfo(robot_id, state.position, state.route,
                         tuple(sorted(state.capabilities)), "lost" if lost else state.mode,
                         state.time)

    def robots(self) -> list[RobotInfo]:
        """Every robot heard, by id."""
        return [info for info in map(self.robot, sorted(self._states)) if info is not None]

    def named(self) -> set[int]:
        """Robots the heard states name in their epochs' rosters (heard or not yet)."""
        return {r for state in self._states.values() if state.epoch is not None
                for r in state.epoch.roster}

    def position(self, task_id: str) -> Point | None:
        return self._positions.get(task_id)
