"""``fleet_sim``: the simulated fleet that stands in for Nav2 and the robots' bodies.

Point robots drive, each at its own speed (the scenario's), along the routes their fleet
robots publish (``/robot_<id>/gaca/route``; a leg that would cross an obstacle of the
scenario's map, published on ``/map``, along its grid path) and hold at a task that takes time
(learnt from ``/fleet/tasks``) until the robot's route moves on. Poses go out on
``/robot_<id>/pose`` at ``pose_rate`` and at every arrival; ``/clock`` advances by
``time_scale`` simulated seconds per wall second (every other node runs on ``use_sim_time``).
A robot whose state has not been heard for ``stall_timeout`` holds still. The scenario
starts once every initial robot has been heard and says on ``/diagnostics`` (its ``peers``)
that it hears every other one, so the first epoch has the whole roster.

More (design notes, measurements): docs/modules.md, ``gaca_ros.ros.nodes.fleet_sim``.
"""

from __future__ import annotations

import json
import os
import signal
import time
from functools import partial
from pathlib import Path as FsPath
from typing import Any, Iterable

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid as GridMsg
from nav_msgs.msg import Path
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import String

from gaca_ros.wire.codec import CodecError
from gaca_ros.core.maps import MapError
from gaca_ros.core.online.scenario import Point, Scenario, Task, load_scenario
from gaca_ros.ros.protocol import params, topics
from gaca_ros.ros.nodes import qos
from gaca_ros.ros.nodes.diagnostics import heard_peers, publish_status
from gaca_ros.ros.protocol.fleet_params import FLEET_SIM, profile_parameters
from gaca_ros.ros.protocol.motion import Body
from gaca_ros.ros.protocol.status import NodeStatus, deaf_robots
from gaca_ros.ros.nodes.poses import pose_stamped
from gaca_ros.ros.nodes.fleet_robot import STATE_FLEET
from gaca_ros.ros.nodes.maps import occupancy_msg
from gaca_ros.ros.runtime import spin_until_shutdown as spin
from gaca_ros.ros.runtime import start_process
from gaca_ros.wire.fleet import decode_state, decode_tasks
from gaca_ros.wire.trust import body_of


def robot_groups(scenario: Scenario, per_process: int) -> list[list[int]]:
    """Robot ids per process: initial robots of one profile (a process has one speed,
    capabilities and capacity) in groups of ``per_process`` (those the scenario kills
    alone, so a kill takes no other robot along), each joining robot alone."""
    if per_process < 1:
        raise ValueError("robots_per_process must be at least 1")
    killed = {k.robot for k in scenario.kills}
    alike: dict[Any, list[int]] = {}
    for r, _ in scenario.robots:
        if r not in killed:
            alike.setdefault(scenario.profile(r), []).append(r)
    groups = [same[k:k + per_process] for same in alike.values()
              for k in range(0, len(same), per_process)]
    groups += [[r] for r, _ in scenario.robots if r in killed]
    groups += [[j.robot] for j in scenario.joins]
    return sorted(groups)


def start_message(start: float, unheard: Iterable[int] = ()) -> str:
    """The sim's start (ROS time) and the initial robots it never heard (started without)."""
    return json.dumps({"kind": "sim_start", "time": start, "unheard": sorted(unheard)})


def _robot_of(status: DiagnosticStatus) -> int | None:
    """A fleet robot's id from its status (hardware id ``robot_<id>``), else None."""
    return topics.robot_id_of(status.hardware_id)


def parse_unheard(text: str) -> list[int]:
    """The robots a ``/fleet/sim/start`` message says the sim never heard (else none)."""
    try:
        return [int(r) for r in json.loads(text).get("unheard", [])]
    except (ValueError, TypeError, AttributeError):
        return []


def parse_start(text: str) -> float | None:
    """The sim's start time from a ``/fleet/sim/start`` message (None if not one)."""
    try:
        data = json.loads(text)
        return float(data["time"]) if data.get("kind") == "sim_start" else None
    except (ValueError, TypeError, KeyError, AttributeError):
        return None


class FleetSimNode(Node):
    """The simulated fleet (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("fleet_sim", **kwargs)
        self.params = params.declare(self, FLEET_SIM)
        p = self.params
        if p.time_scale <= 0 or p.clock_rate <= 0 or p.pose_rate <= 0:
            raise ValueError("time_scale, clock_rate and pose_rate must be positive")
        self.scenario = load_scenario(p.scenario_file)
        self.now = 0.0
        self.start: float | None = None
        self.bodies: dict[int, Body] = {}
        self.heard: dict[int, float] = {}
        self.received = 0  # robot states heard
        self._wall_heard: dict[int, float] = {}
        self._peers: dict[int, frozenset[int]] = {}  # robot -> whom it hears, by its status
        self._all_heard_at: float | None = None
        self._next_pose = 0.0
        self._joins = {j.robot: j for j in self.scenario.joins}
        self._joined: set[int] = set()
        self._created = time.monotonic()
        self._pose_pubs: dict[int, Publisher] = {}
        self._route_subs: list[Subscription] = []
        self._plans: dict[int, list[tuple[float, float]]] = {}  # robot -> route driven
        self.processes: dict[str, Any] = {}
        self._process_of: dict[int, str] = {}
        self._clock_pub = self.create_publisher(ClockMsg, topics.CLOCK, qos.sensor())
        self._start_pub = self.create_publisher(String, topics.SIM_START, qos.latched())
        self.costs = self.scenario.cost_model()
        if self.scenario.map is not None:
            self._map_pub = self.create_publisher(GridMsg, topics.MAP, qos.latched())
            self._map_pub.publish(occupancy_msg(self.costs.grid, _stamp(0.0)))
        for robot, _ in self.scenario.robots:
            self._wire_robot(robot)
        for robot in self._joins:
            self._wire_robot(robot)
        self._tasks: dict[Point, list[Task]] = {}  # known tasks by position
        for robot, start in self.scenario.robots:
            self.bodies[robot] = self._body(robot, start)
        self.create_subscription(String, topics.FLEET_STATE, self._on_state,
                                 qos.state(fleet_size=STATE_FLEET))
        self.create_subscription(String, topics.FLEET_TASKS, self._on_tasks, qos.tasks())
        self.create_subscription(String, topics.SIM_CONTROL, self._on_control, qos.tasks())
        self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics, 10)
        if p.run_dir:
            self._start_robots(FsPath(p.run_dir))
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0 / p.clock_rate, self._on_tick, clock=self._wall)
        publish_status(self, self.status)

    def status(self) -> NodeStatus:
        """The sim's public status (also on ``/diagnostics``): ``waiting`` for the initial
        robots to hear each other, then ``running`` the scenario."""
        return NodeStatus(self.get_name(), phase="waiting" if self.start is None else "running",
                          world=self.scenario.name, received=self.received)

    # ----------------------------------------------------------------- wiring

    def _wire_robot(self, robot: int) -> None:
        self._pose_pubs[robot] = self.create_publisher(
            PoseStamped, topics.robot_topic(robot, topics.ROBOT_POSE), qos.sensor())
        self._route_subs.append(self.create_subscription(
            Path, topics.robot_topic(robot, topics.ROBOT_ROUTE),
            partial(self._on_route, robot), qos.latched()))

    def _start_robots(self, run_dir: FsPath) -> None:
        from gaca_ros.ros.runner.fleet_mode import robot_spec
        from gaca_ros.ros.runner.netns import Isolation
        from gaca_ros.ros.runner.supervise import start_node

        run_dir.mkdir(parents=True, exist_ok=True)
        extra = json.loads(self.params.robot_parameters or "{}")
        for ids in robot_groups(self.scenario, self.params.robots_per_process):
            spec = robot_spec(ids, {**extra,
                                    **profile_parameters(self.scenario.profile(ids[0]))})
            # SIGKILL if the sim dies first: nobody drives the robots then, and one inside
            # an epoch's computation outlived its test by 30 minutes on SIGTERM
            self.processes[spec.label] = start_node(spec, run_dir=run_dir, env=os.environ,
                                                    isolation_=Isolation("inherited"),
                                                    death_signal=signal.SIGKILL)
            for robot in ids:
                self._process_of[robot] = spec.label
        (run_dir / "robots.json").write_text(json.dumps(
            {label: proc.popen.pid for label, proc in self.processes.items()}), "utf-8")

    def stop_robots(self) -> None:
        from gaca_ros.ros.runner.supervise import stop_processes

        stop_processes(list(self.processes.values()))

    # ------------------------------------------------------- bodies and work

    def _body(self, robot: int, start: Point) -> Body:
        """Robot ``robot``'s body at ``start``: its own speed, holding where there is work."""
        return Body(robot, start, self.scenario.profile(robot).speed, stops=self._works_at)

    def _on_tasks(self, msg: String) -> None:
        """Learn what the tasks announced take (unchecked: the robots check what they take)."""
        try:
            tasks = decode_tasks(body_of(msg.data), now=self.now)
        except CodecError:
            return
        for task in tasks:
            here = self._tasks.setdefault(task.position, [])
            if all(t.id != task.id for t in here):
                here.append(task)

    def _works_at(self, point: Point) -> bool:
        """A body arriving at ``point`` holds: a task there takes time or has not opened."""
        return any(t.duration > 0 or t.window[0] > self.now for t in self._tasks.get(point, ()))

    # -------------------------------------------------------------- callbacks

    def _on_state(self, msg: String) -> None:
        try:
            state = decode_state(body_of(msg.data))  # unchecked: the sim, not a robot
        except CodecError:
            return  # the robots count and log bad states; the sim only needs who is alive
        self.received += 1
        self.heard[state.sender] = self.now
        self._wall_heard.setdefault(state.sender, time.monotonic())

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        self._peers.update(heard_peers(msg, _robot_of))

    def _on_route(self, robot: int, msg: Path) -> None:
        body = self.bodies.get(robot)
        if body is None:
            return
        plan = [(p.pose.position.x, p.pose.position.y) for p in msg.poses[1:]]
        if plan == self._plans.get(robot):
            return  # the robot showing its route again: the body is on it already
        self._plans[robot] = plan
        heading = body.waypoints[:1]
        body.follow(plan)
        self._round_obstacles(body)
        if body.waypoints[:1] != heading:
            self._publish_pose(body)  # where it turns, so observed paths are exact

    def _round_obstacles(self, body: Body) -> None:
        """Legs that would cross an obstacle become their grid paths (straight lines stay
        as they are without a map); a route leading off the map is not driven."""
        try:
            body.waypoints = self.costs.through([body.position, *body.waypoints])[1:]
        except MapError as exc:
            body.waypoints = []
            self.get_logger().warning(f"robot {body.robot}: route refused ({exc}); holding",
                                      throttle_duration_sec=5.0)

    def _on_control(self, msg: String) -> None:
        try:
            data = json.loads(msg.data)
        except ValueError:
            self.get_logger().warning("control message is not JSON; ignored")
            return
        if not isinstance(data, dict):
            return
        if "kill" in data:
            self.kill(int(data["kill"]))
        elif "join" in data and isinstance(data["join"], dict):
            self.join(int(data["join"].get("id", -1)))

    def kill(self, robot: int) -> None:
        """The robot stops for good: its body and pose go, its process is SIGKILLed."""
        if self.bodies.pop(robot, None) is None:
            return  # already gone (a restarted feeder replays past events)
        label = self._process_of.get(robot)
        proc = self.processes.get(label) if label else None
        if proc is not None and proc.popen.poll() is None:
            os.kill(proc.popen.pid, signal.SIGKILL)
        self.get_logger().info(f"robot {robot} killed at t={self._scenario_time():.2f}")

    def join(self, robot: int) -> None:
        """The joining robot's body appears at its start and its first pose goes out."""
        join = self._joins.get(robot)
        if join is None or robot in self.bodies or robot in self._joined:
            return
        self._joined.add(robot)
        body = self.bodies[robot] = self._body(robot, join.start)
        self._publish_pose(body)
        self.get_logger().info(f"robot {robot} joined at t={self._scenario_time():.2f}")

    def _on_tick(self) -> None:
        dt = self.params.time_scale / self.params.clock_rate
        self.now += dt
        self._clock_pub.publish(ClockMsg(clock=_stamp(self.now)))
        self._maybe_start()
        for body in self.bodies.values():
            if self.now - self.heard.get(body.robot, self.now) > self.params.stall_timeout:
                continue  # its computer hangs: the robot holds still
            for point in body.advance(dt):
                self._publish_pose(body, point)
        if self.now >= self._next_pose:
            self._next_pose = self.now + 1.0 / self.params.pose_rate
            for body in self.bodies.values():
                self._publish_pose(body)

    def _maybe_start(self) -> None:
        if self.start is not None:
            return
        initial = {r for r, _ in self.scenario.robots}
        unheard = initial - set(self._wall_heard)
        deaf = deaf_robots(initial - unheard, self._peers)
        wall = time.monotonic()
        if not unheard and not deaf:
            if self._all_heard_at is None:
                self._all_heard_at = wall
            ready = wall - self._all_heard_at >= self.params.start_margin
        else:
            ready = wall - self._created > self.params.wait_timeout
            if ready:
                name = topics.robot_node_name
                self.get_logger().warning(
                    f"within wait_timeout {self.params.wait_timeout} s: never heard "
                    f"{[name(r) for r in sorted(unheard)]}; not hearing all the others "
                    f"{ {name(r): [name(m) for m in missing] for r, missing in deaf.items()} }"
                    "; starting anyway")
        if ready:
            self.start = self.now
            self._start_pub.publish(String(data=start_message(self.start, unheard)))
            self.get_logger().info(f"scenario {self.scenario.name!r} starts at ROS time "
                                   f"{self.start:.3f}")

    def _scenario_time(self) -> float:
        return self.now - (self.start if self.start is not None else self.now)

    def _publish_pose(self, body: Body, point: tuple[float, float] | None = None) -> None:
        """The body's pose, or ``point`` it passed through during this step (an arrival)."""
        where = body.position if point is None else point
        self._pose_pubs[body.robot].publish(pose_stamped(where, _stamp(self.now)))


def _stamp(seconds: float) -> Time:
    nanos = int(round(seconds * 1e9))
    return Time(sec=nanos // 1_000_000_000, nanosec=nanos % 1_000_000_000)


def main(args: list[str] | None = None) -> None:
    start_process("fleet_sim", args)
    node = FleetSimNode()
    try:
        spin([node])
    finally:
        node.stop_robots()


if __name__ == "__main__":
    main()
