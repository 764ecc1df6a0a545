"""The robot in fleet mode: a thin adapter around one :class:`OnlineRobot`.

``ros2 run gaca_ros fleet_robot --ros-args -r __ns:=/robot_3 -p robot_id:=3 -p
fleet_size:=6`` (the whole fleet: at most once counts a quorum of it). Following Nav2's
multi-robot convention the robot lives in its namespace and uses relative names for its own
topics (``pose`` in; ``gaca/route``, ``gaca/next_goal``, ``gaca/markers`` out, frame ``map``)
and absolute fleet-wide topics (:mod:`gaca_ros.ros.protocol.topics`) for what the fleet shares.
Time is the node's ROS clock, so ``use_sim_time`` runs the whole fleet on ``/clock``.

Until its first pose the robot says so (throttled) and sends nothing, so nobody counts it
in a roster and it bids for nothing. Every rule (epochs, rosters, who keeps which task,
when a task is done) lives in :class:`~gaca_ros.core.online.OnlineRobot`; this node turns
messages into its inputs, paces its rounds (:class:`~.gate.RoundGate`) and publishes what
it answers. A bad message is logged, counted and dropped. With a ``map`` (YAML, or ``topic``:
``/map``, awaited) epochs and routes go through the building; docs/fleet_mode.md has the rest.
"""

from __future__ import annotations

import math
import time
from collections import Counter, deque
from functools import lru_cache
from typing import Any, Callable, Sequence

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid as GridMsg
from nav_msgs.msg import Path
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from gaca_ros.wire.codec import CodecError
from gaca_ros.core.maps import CostModel, EuclideanCosts, GridCosts, MapError, map_cost_model
from gaca_ros.core.online.delivery import waiting_line
from gaca_ros.core.online.epoch import EpochKey, StartReport, epoch_world
from gaca_ros.core.online.robot import OnlineRobot, OnlineSettings, RobotState
from gaca_ros.core.world import World
from gaca_ros.core.online.scenario import Task
from gaca_ros.ros.nodes import startup
from gaca_ros.ros.protocol import params, topics
from gaca_ros.ros.nodes import qos
from gaca_ros.wire import fleet as wire
from gaca_ros.ros.protocol.fleet_params import FLEET_ROBOT, fleet_options, robot_profile
from gaca_ros.ros.protocol.gate import RoundGate
from gaca_ros.ros.nodes.poses import pose_reader, pose_stamped, route_markers, route_path
from gaca_ros.ros.nodes.diagnostics import publish_status
from gaca_ros.ros.nodes.pulse import Pulse
from gaca_ros.ros.nodes.maps import grid_of
from gaca_ros.ros.protocol.status import NodeStatus
from gaca_ros.ros.runtime import spin_until_shutdown, start_process
from gaca_ros.ros.protocol.rejects import FloodMeter, SenderBudget, warn_if_insecure
from gaca_ros.wire.trust import Trust, TrustError, robot_identity

#: Fleet size the state topic's history is sized for (``qos.state``: four states per
#: robot, 64 here). Each slot keeps the largest state it ever held, and states carry the
#: fleet's whole task knowledge, so a deeper history is memory a long shift pays for.
STATE_FLEET = 16
#: Seconds between two log lines about the same kind of trouble.
LOG_THROTTLE = 5.0
#: Own state texts remembered to recognise their echo on the shared topic.
ECHO_MEMORY = 16
#: Seconds of ROS time between two publications of an unchanged route without a map (its
#: first pose, the robot's, moves).
PATH_PERIOD = 1.0
#: States a robot takes per claimed sender and round time (honest: one a round, one per task
#: done, and a backlog a stalled receiver takes at once; the history holds 4 per robot).
STATES_PER_ROUND = 8
#: Event kind -> task status it announces.
_STATUS_OF = {"assigned": "assigned", "started": "active", "done": "done"}


@lru_cache(maxsize=16)
def _decode_state(text: str, max_bytes: int) -> RobotState:
    """Decoded states are immutable: robots sharing a process decode each one once (a
    state is delivered to them one after the other, so a short memory does; each entry
    holds the whole task knowledge, measured 107 kB at 400 tasks, so a long one does not:
    256 entries grew a robot process from 89 to 121 MB over a 30-minute shift)."""
    return wire.decode_state(text, max_bytes=max_bytes)


def goal_task_id(msg: PoseStamped) -> str:
    """The id of the task an RViz goal pose becomes: the same on every robot that hears
    it (stamp and position), so the fleet learns one task, not one per robot."""
    stamp = msg.header.stamp
    return (f"goal-{stamp.sec}.{stamp.nanosec:09d}@{msg.pose.position.x:.3f},"
            f"{msg.pose.position.y:.3f}")


class FleetRobotNode(Node):
    """One fleet robot (see the module docstring). ``robot_id`` overrides the parameter and
    puts the node in namespace ``/robot_<id>`` (several robots per process)."""

    def __init__(self, robot_id: int | None = None, **kwargs: Any) -> None:
        if robot_id is not None:
            kwargs["parameter_overrides"] = [*kwargs.get("parameter_overrides", ()),
                                             Parameter("robot_id", value=robot_id)]
            kwargs.setdefault("namespace", topics.robot_namespace(robot_id))
        super().__init__("gaca_robot", **kwargs)
        self.params = params.declare(self, FLEET_ROBOT)
        p = self.params
        self.robot_id: int = p.robot_id
        self.trust = Trust.from_parameter(p.keystore, robot_identity(self.robot_id))
        warn_if_insecure(self.trust, f"robot {self.robot_id}", node=self)
        self.settings = OnlineSettings(round_time=p.round_time, dropout=p.dropout_timeout,
                                       heartbeat=p.heartbeat,
                                       discovery_rounds=p.discovery_rounds,
                                       tolerance=p.goal_tolerance, reallocate=p.reallocate,
                                       objective=p.objective, delivery=p.delivery,
                                       fleet_size=p.fleet_size)
        if p.delivery == "at_most_once" and p.fleet_size < 1:
            raise ValueError("fleet_size: set it to the robots of the fleet (delivery "
                             "at_most_once counts a quorum of them), or delivery to "
                             "at_least_once")
        self.profile = robot_profile(p.speed, p.capabilities, p.capacity)
        pose_type, self._read_pose = pose_reader(p.pose_type)
        self.robot: OnlineRobot | None = None  # created at the first pose
        self.gate = RoundGate(p.round_timeout)
        self._pending: list[tuple[str, Any]] = []  # inputs heard before the first pose
        self._announced: set[str] = set()  # tasks this robot said are pending
        self._due = 0.0
        self._published_at = -math.inf
        self._sent_in: tuple[int, int] | None = None  # epoch of the last state sent
        self._echoes: deque[str] = deque(maxlen=ECHO_MEMORY)
        self._route_shown: tuple[str, ...] | None = None
        self._plan: list[Any] = []  # the points of the route last shown
        self._shown_at = -math.inf
        self._goal_shown: tuple[float, float] | None | bool = False
        self.dropped: Counter[str] = Counter()
        self._flood = FloodMeter()
        self._budget = SenderBudget(STATES_PER_ROUND / p.round_time)
        self.sent = 0
        self.received = 0
        #: what epochs are costed with and routes drawn on (None: waiting for /map)
        self.costs: CostModel | None = EuclideanCosts()
        if p.map == "topic":
            self.costs = None
            self.create_subscription(GridMsg, topics.MAP, self._on_map, qos.latched())
        elif p.map:
            self.costs = map_cost_model(p.map, p.inflation_radius)

        self.create_subscription(pose_type, p.pose_topic, self._on_pose, qos.sensor_reader())
        self.create_subscription(String, topics.FLEET_TASKS, self._on_tasks, qos.tasks())
        self.create_subscription(String, topics.FLEET_CANCEL, self._on_cancel, qos.tasks())
        self.create_subscription(String, topics.FLEET_ROBOT_CONTROL, self._on_control,
                                 qos.tasks())
        self.create_subscription(PoseStamped, topics.GOAL_POSE, self._on_goal, qos.tasks())
        self.create_subscription(String, topics.FLEET_STATE, self._on_state,
                                 qos.state(fleet_size=STATE_FLEET))
        self._state_pub = self.create_publisher(String, topics.FLEET_STATE,
                                                qos.state(fleet_size=STATE_FLEET))
        self._status_pub = self.create_publisher(String, topics.TASK_STATUS, qos.task_status())
        self._event_pub = self.create_publisher(String, topics.FLEET_EVENTS, qos.fleet_events())
        self._route_pub = self.create_publisher(Path, topics.ROBOT_ROUTE, qos.latched())
        self._goal_pub = self.create_publisher(PoseStamped, topics.ROBOT_NEXT_GOAL,
                                               qos.latched())
        self._marker_pub = self.create_publisher(MarkerArray, topics.ROBOT_MARKERS,
                                                 qos.latched())
        self.create_timer(min(p.round_time, p.heartbeat) / 2, self._on_timer)
        #: keeps the robot heard while an epoch computes (``Compute`` of the online robot)
        self.pulse = Pulse(self, p.heartbeat, lambda: self._published_at, self._beat)
        publish_status(self, self.status)

    def destroy_node(self) -> None:
        self.pulse.close()
        super().destroy_node()

    def status(self) -> NodeStatus:
        """This robot's public status (also on ``/diagnostics``): ``unlocalised`` until its
        first pose, then the online robot's phase and epoch (``<number>/<proposer>``)."""
        name = topics.robot_node_name(self.robot_id)
        robot = self.robot
        if robot is None:
            return NodeStatus(name, self.robot_id, "unlocalised", received=self.received,
                              sent=self.sent, dropped=dict(self.dropped))
        spec = robot.spec
        return NodeStatus(name, self.robot_id, robot.phase,
                          None if spec is None else f"{spec.number}/{spec.proposer}",
                          robot.rounds, self.received, self.sent, dict(self.dropped),
                          len(robot.route()), robot.peers(self._now()))

    # ------------------------------------------------------------------ inputs

    def _now(self) -> float:
        """ROS time, never before the pulse's (a heartbeat sent while computing is not
        followed by an older state while this node's clock catches up)."""
        return max(self.get_clock().now().nanoseconds * 1e-9, self.pulse.now())

    def _beat(self, now: float) -> None:
        """A heartbeat while an epoch computes (the pulse thread; see :mod:`.pulse`)."""
        assert self.robot is not None
        self._publish(self.robot.announce(now))

    def _on_map(self, msg: GridMsg) -> None:
        """A map on /map: the next epoch is costed on it (a bad one is dropped)."""
        try:
            costs = GridCosts(grid_of(msg), self.params.inflation_radius)
        except MapError as exc:
            self.dropped["map"] += 1
            self.get_logger().warning(f"robot {self.robot_id}: map on {topics.MAP} dropped "
                                      f"({exc})", throttle_duration_sec=LOG_THROTTLE)
            return
        self.costs = costs
        self.get_logger().info(f"robot {self.robot_id}: map {costs.grid.width} x "
                               f"{costs.grid.height} at {costs.grid.resolution:g} m from "
                               f"{topics.MAP}")

    def _epoch_world(self, key: EpochKey, reports: Sequence[StartReport],
                     tasks: Sequence[Task], objective: str) -> World:
        assert self.costs is not None  # the robot exists only once it has its costs
        return epoch_world(key, reports, tasks, objective, self.costs)

    def _on_pose(self, msg: Any) -> None:
        point = self._read_pose(msg)
        now = self._now()
        if self.robot is None and self.costs is None:
            self.get_logger().info(f"robot {self.robot_id}: no map yet on {topics.MAP}; "
                                   "not bidding", throttle_duration_sec=LOG_THROTTLE)
            return
        if self.robot is None:
            self.robot = OnlineRobot(self.robot_id, point, algorithm=self.params.algorithm,
                                     options=fleet_options(self.params.exchange),
                                     settings=self.settings, world_factory=self._epoch_world,
                                     profile=self.profile, compute=self.pulse)
            self.get_logger().info(f"robot {self.robot_id}: first pose ({point[0]:.2f}, "
                                   f"{point[1]:.2f}); joining the fleet")
            for kind, item in self._pending:
                self._apply(kind, item, now)
            self._pending.clear()
        self._pose(point, now)

    def _pose(self, point: tuple[float, float], now: float) -> None:
        assert self.robot is not None
        before = (len(self.robot.route()), self.robot.holding)
        self.robot.pose(point, now)
        if (len(self.robot.route()), self.robot.holding) != before:
            # a task done, or reached and waiting for a quorum: told at once, between rounds
            self._publish(self.robot.announce(now))
        self._after(now)

    def _on_tasks(self, msg: String) -> None:
        try:
            tasks = wire.decode_tasks(self.trust.open_as(msg.data, "task"), now=self._now(),
                                      max_bytes=self.params.max_message_bytes)
        except (CodecError, TrustError) as exc:
            self._reject("task", exc)
            return
        self._input("tasks", tasks)

    def _opened(self, msg: String, kind: str, decode: Callable[..., Any]) -> Any:
        """``decode`` of a task source's ``kind`` message, or None (rejected, counted)."""
        try:
            return decode(self.trust.open_as(msg.data, kind),
                          max_bytes=self.params.max_message_bytes)
        except (CodecError, TrustError) as exc:
            self._reject(kind.replace("_", " "), exc)
            return None

    def _on_cancel(self, msg: String) -> None:
        ids = self._opened(msg, "cancel", wire.decode_cancel)
        if ids is not None:
            self._input("cancel", ids)

    def _on_control(self, msg: String) -> None:
        control = self._opened(msg, "robot_control", wire.decode_control)
        if control is not None and control.robot == self.robot_id:
            self._input("control", control)

    def _on_goal(self, msg: PoseStamped) -> None:
        if self.trust.enabled:  # a PoseStamped carries no seal: anyone could have sent it
            self._reject("goal pose", TrustError("unsigned", "a goal pose cannot be signed; "
                                                 "send a signed task instead"))
            return
        point = (msg.pose.position.x, msg.pose.position.y)
        if msg.header.frame_id not in ("", topics.FRAME_ID):
            self.dropped["frame"] += 1
            self.get_logger().warning(f"goal pose in frame {msg.header.frame_id!r} ignored: "
                                      f"tasks are in {topics.FRAME_ID!r}",
                                      throttle_duration_sec=LOG_THROTTLE)
            return
        self._input("tasks", [Task(goal_task_id(msg), point, self._now())])

    def _input(self, kind: str, item: Any) -> None:
        if self.robot is None:
            self._pending.append((kind, item))
            return
        now = self._now()
        self._apply(kind, item, now)
        self._after(now)

    def _apply(self, kind: str, item: Any, now: float) -> None:
        assert self.robot is not None
        if kind == "tasks":
            for task in filter(self._placeable, item):
                self.robot.task_released(task, now)
                if task.id not in self._announced:
                    self._announced.add(task.id)
                    self._status(task.id, "pending", None, None, now)
        elif kind == "control":
            self.robot.set_mode(item.mode, now, item.policy)
            self.get_logger().info(f"robot {self.robot_id}: {item.mode} ({item.action})")
            self._publish(self.robot.announce(now))  # the fleet learns it at once
        else:
            for task_id in item:
                self.robot.task_cancelled(task_id, now)
                self._status(task_id, "cancelled", None, None, now)

    def _on_state(self, msg: String) -> None:
        if msg.data in self._echoes or self.trust.sealed_here(msg.data):
            return
        self.received += 1
        try:
            signer, body = self.trust.open(msg.data)
            state = _decode_state(body, self.params.max_message_bytes)
            self.trust.admit(signer, "fleet_state", {"sender": state.sender})
        except (CodecError, TrustError) as exc:
            self._reject("state", exc)
            return
        if state.sender == self.robot_id:
            self.dropped["spoofed"] += 1
            return
        if self.robot is None:
            return  # not in the fleet yet: the first states after the first pose will do
        if not self._budget.admit(state.sender, self._now()):
            self._drop("rate")  # faster than any honest robot: a forger under its id
            return
        self.gate.offer(state, self._now())
        self._step(self._now())  # a round may be complete: go on without a timer wait

    def _on_timer(self) -> None:
        if self.robot is None:
            self.get_logger().info(f"robot {self.robot_id}: no pose yet on "
                                   f"{self.resolve_topic_name(self.params.pose_topic)}; "
                                   "not bidding", throttle_duration_sec=LOG_THROTTLE)
            return
        finish = self.robot.work_finish()
        if finish is not None and self._now() >= finish:
            self._pose(self.robot.position, self._now())  # the work is over: done now
        self._step(self._now())

    # ------------------------------------------------------------------ rounds

    def _step(self, now: float) -> None:
        """Tick when the round allows it: inside allocation when the round is complete;
        right after allocation started or an epoch was adopted (its start report goes out
        at once, not a timer period later); otherwise when the robot's wake-up is due."""
        robot = self.robot
        assert robot is not None
        if self.gate.allocating(robot):
            if not self.gate.complete(robot, now):
                if now - self._published_at >= self.settings.heartbeat:
                    self._publish(robot.announce(now))  # waiting, but alive: say so
                return
            now = self._receive(self.gate.take(robot), now)
            self._tick(now)
        else:
            states = self.gate.take(robot)
            if states:
                now = self._receive(states, now)
            adopted = robot.phase == "gather" and robot.spec is not None \
                and robot.spec.key != self._sent_in
            if robot.phase == "alloc" or adopted or now >= self._due:
                self._tick(now)
        self._after(now)

    def _receive(self, states: Sequence[RobotState], now: float) -> float:
        """Hand ``states`` to the robot; the time after (an epoch's computation may have
        taken a while, heartbeats went out meanwhile: what is sent next is newer)."""
        assert self.robot is not None
        try:
            self.robot.receive(states, now)
        except Exception as exc:  # noqa: BLE001 - a state the allocator refuses
            self.dropped["refused"] += 1
            self.get_logger().error(f"robot {self.robot_id}: states refused: {exc!r}",
                                    throttle_duration_sec=LOG_THROTTLE)
        return self._now()

    def _tick(self, now: float) -> None:
        assert self.robot is not None
        state = self.robot.tick(now)
        self._sent_in = self.robot.spec.key if self.robot.spec is not None else None
        if self._publish(state):
            self.gate.sent(state, state.time)  # computing may have taken a while

    def _publish(self, state: RobotState) -> bool:
        try:
            text = self.trust.seal_to_fleet(wire.encode_state(state))
        except CodecError as exc:
            self.get_logger().error(f"robot {self.robot_id}: own state refused by its "
                                    f"schema: {exc}", throttle_duration_sec=LOG_THROTTLE)
            return False
        self._state_pub.publish(String(data=text))
        self._echoes.append(text)
        self._published_at = state.time
        self.sent += 1
        return True

    def _after(self, now: float) -> None:
        """Publish what changed: events (and the statuses they imply), route, goal."""
        robot = self.robot
        assert robot is not None
        for event in robot.drain_events():
            self._event_pub.publish(String(data=wire.encode_event(self.robot_id, event)))
            status = _STATUS_OF.get(event["event"])
            if status is not None:
                finish = event["time"] if status == "done" else None
                expected = None if finish is not None else \
                    robot.expected_finishes(now).get(event["task"])
                self._status(event["task"], status, event["robot"], event.get("epoch"), now,
                             expected, finish)
            elif event["event"] == "silent":
                self.get_logger().warning(
                    f"robot {self.robot_id}: silent for {event['seconds']:.1f} s of ROS time, "
                    "past the dropout timeout (stopped or hung): its tasks are someone else's "
                    "now; rejoining the fleet")
            elif event["event"] == "waiting":
                self.get_logger().warning(f"robot {self.robot_id}: {waiting_line(event)}",
                                          throttle_duration_sec=LOG_THROTTLE)
                if "task" in event:  # a task held back by a partition says so
                    self._status(event["task"], "waiting", event["robot"],
                                 event.get("epoch"), now, reason=event["reason"])
            elif event["event"] == "robot_lost":
                self.get_logger().warning(f"robot {self.robot_id}: robot {event['robot']} "
                                          "lost; its tasks go back to the fleet")
        self._due = robot.next_wakeup(now)
        self._show(now)

    def _show(self, now: float) -> None:
        robot = self.robot
        assert robot is not None
        route = tuple(robot.driving())
        stamp = self.get_clock().now().to_msg()
        # on every change, and now and then (late subscribers, a bag); not on every pose,
        # which would be a message storm between the robot and its driver. Without a map a
        # refresh starts at the moving pose; on a map it repeats the plan as made: a path
        # planned again from a pose the driver has left behind starts at a corner behind
        # it, and the driver turned back to it every period (46.9 m driven against 41.7 m
        # in the simulator). The driver ignores a plan it already has.
        changed = route != self._route_shown
        if changed or now - self._shown_at >= PATH_PERIOD:
            if changed or not isinstance(self.costs, GridCosts):
                self._plan = self._drivable([self._plan_start(route),
                                             *(robot.task(t).position for t in route)])
            self._route_shown, self._shown_at = route, now
            self._route_pub.publish(route_path(self._plan, stamp))
            self._marker_pub.publish(route_markers(self.robot_id, self._plan, stamp))
        goal = robot.goal()
        if goal != self._goal_shown and goal is not None:
            self._goal_pub.publish(pose_stamped(goal, stamp))
        self._goal_shown = goal

    def _plan_start(self, route: tuple[str, ...]) -> Any:
        """Where a new plan starts: the pose, or on a map, when a task was done and nothing
        else changed, that task, which the driver is at (a grid path from another cell may
        go round an obstacle the other way: the driver turned back)."""
        assert self.robot is not None
        shown = self._route_shown or ()
        if isinstance(self.costs, GridCosts) and route and len(route) < len(shown) and \
                shown[-len(route):] == route:
            return self.robot.task(shown[-len(route) - 1]).position
        return self.robot.position

    def _placeable(self, task: Task) -> bool:
        """A task off the map or in a blocked cell is dropped (counted ``blocked``): no
        robot could drive there, and every epoch world holding it would be refused."""
        if not isinstance(self.costs, GridCosts):
            return True
        try:
            self.costs.nodes(np.array([task.position]), [f"task {task.id}"], "tasks")
        except MapError as exc:
            self.dropped["blocked"] += 1
            self.get_logger().warning(f"robot {self.robot_id}: {exc}; task dropped",
                                      throttle_duration_sec=LOG_THROTTLE)
            return False
        return True

    def _drivable(self, points: list[Any]) -> list[Any]:
        """The route as the robot drives it: round obstacles on a map (straight lines if
        the pose itself is off the map or blocked, logged)."""
        assert self.costs is not None
        try:
            return self.costs.through(points)
        except MapError as exc:
            self.get_logger().warning(f"robot {self.robot_id}: route not planned on the map "
                                      f"({exc})", throttle_duration_sec=LOG_THROTTLE)
            return points

    def _status(self, task_id: str, status: str, robot: int | None, epoch: int | None,
                now: float, expected_finish: float | None = None,
                finish: float | None = None, reason: str | None = None) -> None:
        """One task's status; ``expected_finish`` (assigned, active: this robot's estimate,
        driving on from its pose now), ``finish`` (done) and ``reason`` (waiting) when
        known."""
        self._status_pub.publish(String(data=wire.encode_status(wire.TaskStatus(
            task_id, status, robot, epoch, max(0.0, now), self.robot_id, expected_finish,
            finish, reason))))

    def _reject(self, kind: str, exc: CodecError | TrustError) -> None:
        self._drop(exc.reason)
        self.get_logger().warning(f"dropped a {kind} message ({exc})",
                                  throttle_duration_sec=LOG_THROTTLE)

    def _drop(self, reason: str) -> None:
        """Count a dropped message; a hundred in a few seconds: say the robot is flooded."""
        self.dropped[reason] += 1
        if (flooded := self._flood.dropped(reason, time.monotonic())) is not None:
            self.get_logger().warning(f"robot {self.robot_id}: {flooded}")


def requested_mode(args: Sequence[str] | None = None) -> tuple[str, list[int]]:
    """The ``mode`` and ``robot_ids`` parameters of this process (``args`` as ``rclpy.init``
    got them), read without a node, so ``robot`` can pick its kind of node before making
    any (see :func:`gaca_ros.ros.nodes.robot.requested_parameter` for why no probe node).
    """
    given = startup.process_parameters(args)
    return str(given.get("mode", "")), [int(i) for i in given.get("robot_ids", [])]


def make_fleet_robots(ids: Sequence[int], **node_kwargs: Any) -> list[FleetRobotNode]:
    """The fleet robots of this process: one per id, else one for ``robot_id``."""
    if not ids:
        return [FleetRobotNode(**node_kwargs)]
    if len(set(ids)) != len(ids):
        raise ValueError(f"robot_ids {list(ids)} repeats an id")
    return [FleetRobotNode(robot_id, **node_kwargs) for robot_id in ids]


def main(args: list[str] | None = None, robot_ids: Sequence[int] | None = None) -> None:
    """Entry point of ``fleet_robot``; the old ``robot`` with ``mode:=fleet`` lands here after
    ``rclpy.init``, with the ids it read."""
    if not rclpy.ok():
        start_process("fleet_robot", args)
    spin_until_shutdown(make_fleet_robots(requested_mode(args)[1] if robot_ids is None
                                          else robot_ids))


if __name__ == "__main__":
    main()
