"""The observer: what happened in a fleet run, as seen on the topics (and a bag of it).

It listens to every fleet topic and keeps the run as ``gaca online`` would log it: tasks
released (first announcement of each id), cancelled, robots killed and joined (the sim's
control), the robots' own online events (``/fleet/events``: done, started, assigned,
epoch, robot_lost; an epoch or a loss that several robots report is kept once, an epoch
with ``agreed``, when the last robot's routes took effect), and each
robot's driven path from its poses. Times are scenario times (ROS time since the sim's
start). With ``bag_path`` it also writes every message it hears to a rosbag2 directory
with MCAP storage (:mod:`.bag`).

It writes ``events_path`` (JSON: events, paths, message counts) and exits 0 when every
task announced is done or cancelled and nothing more is due, 3 when ``deadline`` passes
first (with ``serve``, only when stopped); ``gaca fleet`` turns that file into
``events.jsonl``, ``summary.json`` and figures. ``ready_path`` is written at the start.
"""

from __future__ import annotations

import json
import math
import sys
from functools import partial
from pathlib import Path as FsPath
from typing import Any, Callable

import rclpy
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Path
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from gaca_ros.wire.codec import CodecError
from gaca_ros.core.online.scenario import load_scenario
from gaca_ros.ros.protocol import params, topics
from gaca_ros.ros.nodes import qos
from gaca_ros.ros.nodes.diagnostics import publish_status
from gaca_ros.ros.protocol.status import NodeStatus
from gaca_ros.wire import fleet as wire
from gaca_ros.ros.protocol.fleet_params import OBSERVER
from gaca_ros.ros.nodes.fleet_robot import goal_task_id
from gaca_ros.ros.runtime import spin_until_shutdown as spin
from gaca_ros.ros.runtime import start_process
from gaca_ros.ros.nodes.fleet_sim import parse_start, parse_unheard
from gaca_ros.wire.trust import Trust, TrustError

#: Exit code when the deadline passed before every task was done.
DEADLINE_EXIT = 3


def fleet_topics(robots: list[int], *,
                 with_map: bool = False) -> dict[str, tuple[type, QoSProfile]]:
    """Every topic of a fleet run with these robots (and ``/map`` when the scenario has a
    map): its type (what a bag records) and the profile to read it with, the durability
    of its publishers, so what they keep for late readers (statuses, events, latched
    routes) reaches an observer that matched them late, as it reaches a dashboard."""
    volatile = qos.tasks()
    out: dict[str, tuple[type, QoSProfile]] = {
        topics.CLOCK: (Clock, volatile), topics.FLEET_TASKS: (String, volatile),
        topics.FLEET_CANCEL: (String, volatile), topics.GOAL_POSE: (PoseStamped, volatile),
        topics.FLEET_STATE: (String, volatile), topics.SIM_CONTROL: (String, volatile),
        topics.TASK_STATUS: (String, qos.task_status()),
        topics.FLEET_EVENTS: (String, qos.fleet_events()),
        topics.SIM_START: (String, qos.latched())}
    for robot in robots:
        out[topics.robot_topic(robot, topics.ROBOT_POSE)] = (PoseStamped, volatile)
        for name, msg_type in ((topics.ROBOT_ROUTE, Path), (topics.ROBOT_NEXT_GOAL, PoseStamped),
                               (topics.ROBOT_MARKERS, MarkerArray)):
            out[topics.robot_topic(robot, name)] = (msg_type, qos.latched())
    if with_map:
        out[topics.MAP] = (OccupancyGrid, qos.latched())
    return out


class EventLog:
    """The run's events from the robots' reports, each shared fact once (pure)."""

    def __init__(self) -> None:
        self.events: list[dict[str, Any]] = []
        self._epochs: dict[tuple[int, int], dict[str, Any]] = {}
        self._lost: dict[int, int] = {}  # robot -> index of its open loss
        self._released: set[str] = set()
        self._cancelled: set[str] = set()
        self.done: dict[str, int] = {}

    def released(self, task: str, position: tuple[float, float], time: float) -> None:
        if task not in self._released:
            self._released.add(task)
            self.events.append({"time": time, "event": "released", "task": task,
                                "position": list(position)})

    def cancelled(self, task: str, time: float) -> None:
        if task not in self._cancelled:
            self._cancelled.add(task)
            self.events.append({"time": time, "event": "cancelled", "task": task})

    def sim(self, event: dict[str, Any]) -> None:
        self.events.append(event)

    def robot(self, by: int, record: dict[str, Any]) -> None:
        """One robot's event; ``by`` reported it."""
        self._lost.pop(by, None)  # a robot that reports anything is not lost any more
        kind = record["event"]
        if kind == "epoch":
            key = (record["id"], record.get("proposer", -1))
            first = self._epochs.get(key)
            if first is not None:
                first["cpu"] = first.get("cpu", 0.0) + record.get("cpu", 0.0)
                first["agreed"] = max(first["agreed"], record["time"])
                return
            # 'agreed': when the last robot's new route took effect (reaction time)
            record = {**{k: v for k, v in record.items() if k != "robot"},
                      "agreed": record["time"]}
            self._epochs[key] = record
        elif kind == "robot_lost":
            if record["robot"] in self._lost:
                return
            self._lost[record["robot"]] = len(self.events)
            record = {k: v for k, v in record.items() if k != "by"}
        elif kind == "done":
            self.done.setdefault(record["task"], record["robot"])
        self.events.append(record)

    def settled(self) -> bool:
        """Every announced task done or cancelled."""
        return bool(self._released) and self._released <= set(self.done) | self._cancelled

    def ordered(self) -> list[dict[str, Any]]:
        return sorted(self.events, key=lambda e: e["time"])


class ObserverNode(Node):
    """See the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("fleet_observer", **kwargs)
        self.params = params.declare(self, OBSERVER)
        self.trust = Trust.from_parameter(self.params.keystore, None)  # checks, never seals
        self.scenario = load_scenario(self.params.scenario_file)
        self.robots = [r for r, _ in self.scenario.robots] + [j.robot for j in self.scenario.joins]
        self.log = EventLog()
        self.start: float | None = None
        self.unheard: list[int] = []  # initial robots the sim started without
        self.paths: dict[int, list[tuple[float, float, float]]] = {}
        self.state_messages = 0
        self.state_bytes = 0
        self.statuses = 0
        #: (task, reason) of every ``waiting`` status: what a partition held back
        self.waiting: set[tuple[str, str]] = set()
        self.exit_code: int | None = None
        #: robot events heard before the sim's start (times not yet scenario times)
        self._early: list[tuple[int, dict[str, Any]]] = []
        self._settled_at: float | None = None
        self._last = 0.0  # scenario time of the last timer call
        self._last_due = max([0.0, *(t.release for t in self.scenario.tasks),
                              *(k.time for k in self.scenario.kills),
                              *(j.time for j in self.scenario.joins)])
        self.bag = None
        if self.params.bag_path:
            from gaca_ros.ros.runner.bag import BagWriter

            self.bag = BagWriter(self.params.bag_path)
        handlers: dict[str, Callable[[Any], None]] = {
            topics.SIM_START: self._on_start, topics.FLEET_TASKS: self._on_tasks,
            topics.FLEET_CANCEL: self._on_cancel, topics.SIM_CONTROL: self._on_control,
            topics.FLEET_EVENTS: self._on_event, topics.FLEET_STATE: self._on_state,
            topics.TASK_STATUS: self._on_status, topics.GOAL_POSE: self._on_goal}
        for robot in self.robots:
            handlers[topics.robot_topic(robot, topics.ROBOT_POSE)] = partial(self._on_pose,
                                                                             robot)
        for name, (msg_type, profile) in fleet_topics(
                self.robots, with_map=self.scenario.map is not None).items():
            if self.bag is not None:
                self.bag.add_topic(name, msg_type)
            if self.bag is None and name not in handlers:
                continue
            self.create_subscription(msg_type, name, partial(
                self._on_raw, name, msg_type, handlers.get(name)), profile, raw=True)
        self.create_timer(0.1, self._on_timer)
        publish_status(self, self.status)

    def status(self) -> NodeStatus:
        """The observer's public status (also on ``/diagnostics``): ``waiting`` for the
        start, ``observing``, then ``done`` with its verdict written."""
        phase = ("waiting" if self.start is None else
                 "observing" if self.exit_code is None else "done")
        return NodeStatus(self.get_name(), phase=phase, world=self.scenario.name,
                          received=self.state_messages + self.statuses + len(self.log.events))

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _time(self) -> float:
        return self._now() - (self.start if self.start is not None else self._now())

    def _on_raw(self, name: str, msg_type: type, handler: Callable[[Any], None] | None,
                raw: bytes) -> None:
        if self.bag is not None:
            self.bag.write(name, raw, self.get_clock().now().nanoseconds)
        if handler is not None:
            handler(deserialize_message(raw, msg_type))

    # ----------------------------------------------------------------- topics

    def _on_start(self, msg: String) -> None:
        start = parse_start(msg.data)
        if start is not None and self.start is None:
            self.start = start
            self.unheard = parse_unheard(msg.data)
            for by, record in self._early:
                self._log_robot(by, record, start)
            self._early.clear()
            if self.params.ready_path:
                FsPath(self.params.ready_path).write_text(json.dumps(
                    {"start": start, "unheard": self.unheard}), encoding="utf-8")
            if self.unheard:  # this log is what ``gaca fleet`` shows as it runs
                self.get_logger().warning(
                    f"the scenario starts without robot(s) {self.unheard}: started but "
                    "never heard on the state topic (see the fleet_sim log)")

    def _on_tasks(self, msg: String) -> None:
        try:
            tasks = wire.decode_tasks(self.trust.open_as(msg.data, "task"), now=self._time())
        except (CodecError, TrustError):  # what the robots drop too
            return
        for task in tasks:
            self.log.released(task.id, task.position, self._time())

    def _on_goal(self, msg: PoseStamped) -> None:
        if msg.header.frame_id in ("", topics.FRAME_ID) and not self.trust.enabled:
            # what the robots accept: no goal pose when the fleet is signed
            self.log.released(goal_task_id(msg), (msg.pose.position.x, msg.pose.position.y),
                              self._time())

    def _on_cancel(self, msg: String) -> None:
        try:
            ids = wire.decode_cancel(self.trust.open_as(msg.data, "cancel"))
        except (CodecError, TrustError):
            return
        for task in ids:
            self.log.cancelled(task, self._time())

    def _on_control(self, msg: String) -> None:
        try:
            data = json.loads(msg.data)
        except ValueError:
            return
        if not isinstance(data, dict):
            return
        if "kill" in data:
            self.log.sim({"time": self._time(), "event": "killed", "robot": data["kill"]})
        elif isinstance(data.get("join"), dict):
            self.log.sim({"time": self._time(), "event": "robot_joined",
                          "robot": data["join"].get("id"),
                          "position": data["join"].get("start")})

    def _on_event(self, msg: String) -> None:
        try:
            by, record = wire.decode_event(msg.data)
        except CodecError:
            return
        if self.start is None:  # kept events can be delivered before the start is
            self._early.append((by, record))
            return
        self._log_robot(by, record, self.start)

    def _log_robot(self, by: int, record: dict[str, Any], start: float) -> None:
        """One robot event, its ROS time made scenario time (since the sim's ``start``)."""
        self.log.robot(by, {**record, "time": record["time"] - start})

    def _on_state(self, msg: String) -> None:
        self.state_messages += 1
        self.state_bytes += len(msg.data)

    def _on_status(self, msg: String) -> None:
        self.statuses += 1
        if '"waiting"' not in msg.data:  # the one status the observer reads
            return
        try:
            status = wire.decode_status(msg.data)
        except CodecError:
            return
        if status.status == "waiting" and status.reason is not None:
            self.waiting.add((status.id, status.reason))

    def _on_pose(self, robot: int, msg: PoseStamped) -> None:
        if self.start is None:
            return
        point = (msg.pose.position.x, msg.pose.position.y)
        path = self.paths.setdefault(robot, [])
        if not path or path[-1][1:] != point:
            path.append((self._time(), *point))

    # ------------------------------------------------------------------- end

    def _on_timer(self) -> None:
        if self.start is None or self.exit_code is not None:
            return
        now = self._last = self._time()
        if self.params.serve:
            return  # a serving fleet ends when it is stopped
        if self.log.settled() and now > self._last_due:
            if self._settled_at is None:
                self._settled_at = now
            if now - self._settled_at >= self.params.settle:
                self.finish(0)
        else:
            self._settled_at = None
            if self.params.deadline > 0 and now > self.params.deadline:
                self.get_logger().warning(f"deadline {self.params.deadline} s passed with "
                                          "tasks not done")
                self.finish(DEADLINE_EXIT)

    def finish(self, code: int) -> None:
        """Write what was observed, close the bag, and stop spinning with ``code``."""
        self.exit_code = code
        out = {"scenario": self.scenario.name, "start": self.start, "end": self._last,
               "events": self.log.ordered(),
               "paths": {str(r): p for r, p in sorted(self.paths.items())},
               "distance": {str(r): path_length(p) for r, p in sorted(self.paths.items())},
               "messages": self.state_messages, "bytes": self.state_bytes,
               "statuses": self.statuses,
               "waiting": [list(item) for item in sorted(self.waiting)],
               "unheard": self.unheard, "exit": code}
        FsPath(self.params.events_path).write_text(json.dumps(out), encoding="utf-8")
        if self.bag is not None:
            self.bag.close()
        rclpy.try_shutdown()


def path_length(path: list[tuple[float, float, float]]) -> float:
    """Length of a sampled path of (t, x, y)."""
    return sum(math.dist(a[1:], b[1:]) for a, b in zip(path, path[1:]))


def main(args: list[str] | None = None) -> None:
    start_process("fleet_observer", args)
    node = ObserverNode()
    try:
        spin([node])
    finally:
        if node.exit_code is None:  # stopped from outside: keep what was seen
            node.finish(130)
    sys.exit(node.exit_code)


if __name__ == "__main__":
    main()
