"""The ``coordinator`` node: publishes worlds, collects results, writes experiment records.

Worlds come from a world file or a protocol's generator (``core.generate``). The campaign
itself - jobs, world order, result and oracle collection, the verdict on each job and the
records - is :class:`gaca_ros.lab.campaign.Campaign` (no rclpy); this node only moves messages
between it and the graph, times jobs out (``world_timeout``, ``oracle_timeout``) and draws
the routes for RViz. The process exits with 0 when every record converged, 1 otherwise, 2
on bad input.

Around the campaign this node keeps to the fleet it finds on the graph:

More (design notes, measurements): docs/modules.md, ``gaca_ros.ros.nodes.coordinator``.
"""

from __future__ import annotations

import colorsys
import json
import random
import secrets
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Point
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.task import Future
from std_msgs.msg import ColorRGBA, String
from visualization_msgs.msg import Marker, MarkerArray

from gaca_ros.wire import codec
from gaca_ros.lab.campaign import Campaign, Job, Traffic, job_run
from gaca_ros.wire.codec import CodecError, ResultMessage
from gaca_ros.core.generate import protocol_worlds
from gaca_ros.core.world import World, load_worlds
from gaca_ros.ros.nodes import startup
from gaca_ros.lab.experiment import parse_algorithms
from gaca_ros.lab.records import RecordWriter
from gaca_ros.ros.protocol import params, topics
from gaca_ros.ros.nodes import qos
from gaca_ros.ros.nodes.diagnostics import DEPTH as DIAGNOSTICS_DEPTH
from gaca_ros.ros.nodes.diagnostics import heard_peers, publish_status
from gaca_ros.ros.protocol.status import NodeStatus, deaf_robots
from gaca_ros.ros.protocol.rejects import log_rejected
from gaca_ros.service import ORACLE_LABEL, RunSettings
from gaca_ros.wire.trust import COORDINATOR_IDENTITY, UNAUTHENTICATED, Trust, TrustError
from gaca_ros.ros.protocol.rejects import warn_if_insecure
from gaca_ros.ros.runtime import start_process

__all__ = ["CoordinatorNode", "Job", "fleet_roles", "job_run", "main"]  # Job, job_run: tests

#: Seconds between two looks at the graph (node names, world publishers).
GRAPH_PERIOD = 0.5
#: Seconds a coordinator waits after another coordinator's world ended before publishing
#: its own, so the other one, whose next world is due at once, goes first.
TURN_BACKOFF = 1.0
#: Times a job superseded by other coordinators' worlds is run again before it is recorded
#: as failed for that reason.
MAX_ATTEMPTS = 5


def fleet_roles(names: list[tuple[str, str]], namespace: str) -> tuple[set[int], bool, int]:
    """(robot ids, whether the oracle is there, coordinators) among ``names``, the graph's
    (node name, namespace) pairs, counting only nodes in ``namespace``."""
    mine = [name for name, ns in names if ns == namespace]
    robots = {i for i in map(topics.robot_id_of, mine) if i is not None}
    return robots, topics.ORACLE_NODE in mine, mine.count(topics.COORDINATOR_NODE)


class CoordinatorNode(Node):
    """Runs the campaign over the ROS graph (see the module docstring)."""

    def __init__(self, **kwargs) -> None:
        super().__init__(topics.COORDINATOR_NODE, **kwargs)
        self.params = p = params.declare(self, params.COORDINATOR)
        self._trust = Trust.from_parameter(p.keystore, COORDINATOR_IDENTITY)
        warn_if_insecure(self._trust, "coordinator", node=self)
        worlds = self._worlds()
        settings = RunSettings(topology=p.topology, loss=p.loss, seed=p.seed,
                               max_rounds=p.max_rounds or None)
        labels = [label for label in parse_algorithms(p.algorithms, settings)
                  if p.use_oracle or label != ORACLE_LABEL]
        self._writer = RecordWriter(p.out)
        self.campaign = Campaign(worlds, labels, self._writer.records, settings=settings,
                                 run_id=p.run_id or secrets.token_hex(4),
                                 use_oracle=p.use_oracle, max_bytes=p.max_message_bytes)
        #: Agent ids of the campaign's worlds (the robot nodes it can use), and how many of
        #: them to wait for (a late robot is not among them).
        self._agents = max((w.n_agents for w in worlds), default=0)
        self._robots = (p.expected_nodes - int(p.use_oracle)) if p.expected_nodes \
            else self._agents
        self._world_pub = self.create_publisher(String, topics.WORLD, qos.world())
        self._request_pub = self.create_publisher(String, topics.ORACLE_REQUEST, qos.oracle())
        self._marker_pub = self.create_publisher(MarkerArray, topics.MARKERS, qos.latched())
        self._result_sub = self.create_subscription(String, topics.RESULT, self._on_result,
                                                    qos.result())
        self._oracle_sub = self.create_subscription(String, topics.OPTIMUM, self._on_oracle,
                                                    qos.oracle())
        self._world_sub = self.create_subscription(String, topics.WORLD, self._on_world,
                                                   qos.world_reader())
        self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics,
                                 DIAGNOSTICS_DEPTH)
        self._timer = self.create_timer(0.1, self._on_tick)
        self.done = Future()
        self.exit_code = 0
        self.summary: dict[str, Any] = {}
        self.dropped: Counter[str] = Counter()
        self.received = 0  # results and oracle answers heard (before any check)
        self.sent = 0  # worlds and oracle requests published
        self._job: Job | None = None
        self._started = time.monotonic()
        self._oracle_progress = self._started
        self._running = False
        self._first_job_at: float | None = None
        self._traffic = Traffic(timeout=p.world_timeout, backoff=TURN_BACKOFF)
        self._graph_at = -GRAPH_PERIOD
        self._robots_present: set[int] = set()
        self._peers: dict[int, frozenset[int]] = {}  # robot -> the robots it hears (status)
        self._coordinators = 1
        self._start_at: float | None = None
        self._oracle_present = False
        self._warned: set[str] = set()
        #: World name -> the job whose message asked the oracle for it.
        self._requested: dict[str, Job] = {}
        publish_status(self, self.status)
        signing = "signing as coordinator" if self._trust.enabled else "signing off"
        self.get_logger().info(f"{len(self.campaign.jobs)} job(s) over "
                               f"{len(self.campaign.entries)} world(s); waiting for "
                               f"{self._robots} of robot nodes robot_0..robot_"
                               f"{max(self._agents, self._robots) - 1}"
                               f"{' and the oracle node' if p.use_oracle else ''}; {signing}")

    def status(self) -> NodeStatus:
        """The coordinator's public status (also on ``/diagnostics``): ``discovering`` the
        fleet, ``running`` its campaign (``world``: the job out now), then ``done``."""
        job = self._job
        phase = "done" if self.done.done() else "running" if self._running else "discovering"
        return NodeStatus(self.get_name(), phase=phase,
                          world=None if job is None else job.message.world_id,
                          received=self.received, sent=self.sent, dropped=dict(self.dropped))

    def _worlds(self) -> list[World]:
        p = self.params
        limits = {"max_agents": p.max_agents, "max_tasks": p.max_tasks}
        if p.worlds_file:
            return load_worlds(p.worlds_file, **limits)
        return protocol_worlds(p.protocol, per_size=p.per_size, per_cell=p.per_cell,
                               sizes=tuple(p.sizes), seed=p.world_seed)

    # -------------------------------------------------------------- callbacks

    def _on_tick(self) -> None:
        now = time.monotonic()
        if now - self._graph_at >= GRAPH_PERIOD:
            self._graph_at = now
            self._look_at_graph()
        if not self._running:
            ready = self._fleet_discovered()
            if ready or now - self._started > self.params.startup_timeout:
                if not ready:
                    self.get_logger().warning(f"starting without {self._missing()} after "
                                              f"{self.params.startup_timeout} s")
                if self._coordinators > 1 and self._start_at is None:
                    # coordinators started together would publish together: draw turns
                    self._start_at = now + random.uniform(0.0, 2 * TURN_BACKOFF)
                if self._start_at is None or now >= self._start_at:
                    self._running = True
                    self._first_job_at = time.time()
                    if self.params.started_path:
                        Path(self.params.started_path).write_text(
                            f"{self._first_job_at}\n", encoding="utf-8")
                    self._publish_next(now)
            return
        job = self._job
        if job is None and self.campaign.pending:
            self._publish_next(now)  # waiting for another coordinator's turn to end
        elif job is not None and job.published is not None and \
                now - job.published > self.params.world_timeout:
            if job.contested_by is not None:
                self._supersede(job, now)
            else:
                self._close(job, now, timeout=self.params.world_timeout)
        if self._job is None and self.campaign.awaiting_oracle():
            if now - self._oracle_progress > self.params.oracle_timeout:
                self.get_logger().error(f"no oracle answer for {self.params.oracle_timeout} "
                                        "s; recording the remaining worlds without optimum")
                self.campaign.give_up_oracle()
        self._write_ready()

    def _look_at_graph(self) -> None:
        """Note the fleet's nodes; re-send requests to an oracle that (re)appeared; warn
        once about another coordinator or another world publisher."""
        robots, oracle, coordinators = fleet_roles(self.get_node_names_and_namespaces(),
                                                   self.get_namespace())
        # a robot counts once its state endpoints are seen too, not its name alone
        self._robots_present = robots & startup.robots_heard(self)
        self._coordinators = coordinators
        if oracle and not self._oracle_present and self._running:
            self._oracle_progress = time.monotonic()
            waiting = [self._requested[e.world.name] for e in self.campaign.awaiting_oracle()
                       if e.world.name in self._requested]
            if waiting:
                self.get_logger().info(f"oracle node appeared: sending it the {len(waiting)} "
                                       "world(s) still without an optimum")
                for job in waiting:
                    self._request_pub.publish(String(data=self._seal(job)))
        self._oracle_present = oracle
        if coordinators > 1:
            self._warn_once("coordinator", f"{coordinators} coordinator nodes in namespace "
                            f"'{self.get_namespace()}': their worlds supersede each other's "
                            "on the robots; taking turns (a superseded world is run again)")
        publishers = self.count_publishers(topics.WORLD)
        if publishers > coordinators:
            self._warn_once("publisher", f"{publishers} publishers of {topics.WORLD} but "
                            f"{coordinators} coordinator(s): another node publishes worlds"
                            + ("" if self._trust.enabled else
                               " (without a keystore robots cannot tell them apart)"))

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().warning(text)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        prefix = self.get_namespace().rstrip("/") + "/"

        def robot_of(status: DiagnosticStatus) -> int | None:
            name = status.name.removeprefix(prefix) if status.name.startswith(prefix) else ""
            return topics.robot_id_of(name)

        self._peers.update(heard_peers(msg, robot_of))

    def _fleet_discovered(self) -> bool:
        """Every expected robot node and the oracle node are on the graph with their state
        endpoints, and every robot says (its ``peers`` on ``/diagnostics``) that it has
        matched every other one (:meth:`_missing`): what the coordinator sees is not what
        the robots see, and a first world run before they match pays rounds of timeouts."""
        robots = self._robots
        return not self._missing() and self.count_publishers(topics.STATE) >= robots and \
            self.count_subscribers(topics.STATE) >= robots

    def _missing(self) -> str:
        """The roles not yet heard on the graph, for the log, by name (empty: none)."""
        ids = range(max(self._agents, self._robots))
        count = len(self._robots_present.intersection(ids))
        unheard = ", ".join(topics.robot_node_name(i) for i in ids
                            if i not in self._robots_present)
        out = [] if count >= self._robots else [f"{self._robots - count} of "
                                                f"{self._robots} robot node(s) (not heard: "
                                                f"{unheard})"]
        if self.params.use_oracle and not self._oracle_present:
            out.append("the oracle node")
        name = topics.robot_node_name
        deaf = deaf_robots(self._robots_present, self._peers)
        if deaf:
            out.append("the robots' matching of each other (" + "; ".join(
                f"{name(r)} not hearing {', '.join(name(m) for m in missing)}"
                for r, missing in deaf.items()) + ")")
        return " and ".join(out)

    def _open(self, kind: str, text: str) -> tuple[str | None, str] | None:
        """(signer, body) of a received text whose signature is good (or signing is off);
        None for a text dropped as ``unauthenticated`` (counted, logged)."""
        self.received += 1
        try:
            signer, body = self._trust.open(text)
        except TrustError as exc:
            self._unauthenticated(kind, exc)
            return None
        return signer, body if isinstance(body, str) else body.decode()

    def _admit(self, kind: str, signer: str | None, fields: dict[str, Any]) -> bool:
        """Whether ``signer`` may send this; else it is dropped (counted, logged)."""
        try:
            self._trust.admit(signer, kind, fields)
        except TrustError as exc:
            self._unauthenticated(kind, exc)
            return False
        return True

    def _unauthenticated(self, kind: str, exc: TrustError) -> None:
        self.dropped[UNAUTHENTICATED] += 1
        log_rejected(kind, exc, node=self)

    def _on_world(self, msg: String) -> None:
        """Another coordinator's (or node's) world: its turn on the robots."""
        opened = self._open("world", msg.data)
        if opened is None:
            return
        signer, body = opened
        try:
            world = codec.decode_world_within(body, self.params)
        except CodecError as exc:
            log_rejected("world", exc, node=self)
            return
        if self.campaign.owns(world.world_id) or not self._admit("world", signer, {}) or \
                world.algorithm == ORACLE_LABEL:
            return
        now = time.monotonic()
        if not self._traffic.world(world.world_id, world.world, now):
            return
        self._warn_once("foreign", f"world {world.world_id} is not this coordinator's: "
                        "another coordinator shares these robots")
        job = self._job
        if job is not None and job.published is not None and job.run is None:
            job.contested_by = world.world_id
            self.get_logger().warning(f"world {job.message.world_id} contested by "
                                      f"{world.world_id} on the robots")

    def _on_result(self, msg: String) -> None:
        opened = self._open("result", msg.data)
        if opened is None:
            return
        signer, body = opened
        now = time.monotonic()
        try:
            result = self.campaign.decode_result(body)
        except CodecError as exc:
            if exc.reason == "world_id":
                self._foreign_result(signer, body, now)
            else:
                log_rejected("result", exc, node=self)
            return
        if not self._admit("result", signer, {"robot": result.robot}):
            return
        job = self._job
        if _superseded(result):  # the robot left our world for another coordinator's
            if job is not None and job.message.world_id == result.world_id:
                job.contested_by = job.contested_by or "a newer world"
            return
        job = self.campaign.add_result(result, now)
        if job is not None and job is self._job:
            if job.complete:
                self._close(job, now)
            elif job.deserted:  # its lost robots ran the other world: run ours again
                self._supersede(job, now)

    def _foreign_result(self, signer: str | None, body: str, now: float) -> None:
        """A robot's result about another coordinator's world: it may end our contest."""
        current = self._traffic.current
        if current is None:
            return
        try:
            result = codec.default_codec().decode_result(
                body, worlds={current.world_id: current.world},
                max_bytes=self.params.max_message_bytes)
        except CodecError:
            return  # about none of the worlds this coordinator knows: routine
        if not self._admit("result", signer, {"robot": result.robot}):
            return
        if self._traffic.result(current.world_id, result.robot, now,
                                result.counters.lost_peers):
            job = self._job
            if job is not None and job.contested_by is not None and job.run is None:
                self._supersede(job, now)

    def _on_oracle(self, msg: String) -> None:
        opened = self._open("oracle", msg.data)
        if opened is None:
            return
        signer, body = opened
        try:
            answer = self.campaign.decode_oracle(body)
        except CodecError as exc:
            log_rejected("oracle", exc, node=self)
            return
        if not self._admit("oracle", signer, {}):
            return
        self._oracle_progress = time.monotonic()
        self.campaign.add_oracle(answer)
        self._write_ready()

    # ---------------------------------------------------------------- helpers

    def _seal(self, job: Job) -> str:
        return self._trust.seal(codec.encode_world(job.message))

    def _publish_next(self, now: float) -> None:
        """Publish the next job, unless another coordinator's world has the robots."""
        self._job = None
        if self._traffic.busy(now):
            return
        self._job = job = self.campaign.next_job()
        if job is None:
            self._oracle_progress = max(self._oracle_progress, now)
            self._write_ready()
            return
        job.published = now
        if job.message.oracle and job.world.name not in self._requested:
            self._requested[job.world.name] = job
            self._request_pub.publish(String(data=self._seal(job)))
            self.sent += 1
        if job.label != ORACLE_LABEL:  # an oracle-only job has no robots to wait for
            self._world_pub.publish(String(data=self._seal(job)))
            self.sent += 1
        if job.complete:
            self._close(job, now)

    def _supersede(self, job: Job, now: float) -> None:
        """Another coordinator's world took the robots from ``job``: run it again later
        (or, after :data:`MAX_ATTEMPTS`, record why it has no verdict)."""
        if job.attempts >= MAX_ATTEMPTS:
            self._close(job, now, why=f"superseded on the robots by other coordinators' "
                                      f"worlds {job.attempts} times")
            return
        self.get_logger().warning(f"world {job.message.world_id} superseded on the robots by "
                                  f"{job.contested_by}; running it again")
        self.campaign.requeue(job)
        self._publish_next(now)

    def _close(self, job: Job, now: float, *, timeout: float | None = None,
               why: str | None = None) -> None:
        self.campaign.finish(job, now, timeout=timeout, why=why)
        self._write_ready()  # the record is on disk before it is reported, or a world goes
        if job.label != ORACLE_LABEL:
            self._publish_markers(job)
            self.get_logger().info(self.campaign.progress(job))
        self._publish_next(now)

    def _write_ready(self) -> None:
        for records in self.campaign.ready_records():
            self._writer.write(records)
        if self.campaign.done and not self.done.done():
            self._finish()

    def _finish(self) -> None:
        self.summary = self.campaign.summary(seconds=time.monotonic() - self._started)
        self.summary["first_job_at"] = self._first_job_at
        self.summary["dropped"] = dict(self.dropped)
        self.exit_code = 1 if self.summary["failed"] else 0
        text = json.dumps(self.summary)
        self.get_logger().info(f"summary: {text}")
        print(text, flush=True)
        if self.params.summary_path:
            Path(self.params.summary_path).write_text(text + "\n", encoding="utf-8")
        self._writer.close()
        self.done.set_result(self.exit_code)

    def _publish_markers(self, job: Job) -> None:
        """Every route of the job as a line strip from the robot's start, for RViz."""
        world = job.world
        stamp = self.get_clock().now().to_msg()
        markers = [Marker(action=Marker.DELETEALL)]
        tasks = Marker(ns="tasks", id=0, type=Marker.POINTS, action=Marker.ADD)
        tasks.scale.x = tasks.scale.y = 0.6
        tasks.color = ColorRGBA(r=0.2, g=0.2, b=0.2, a=1.0)
        tasks.points = [Point(x=float(x), y=float(y)) for x, y in world.tasks]
        markers.append(tasks)
        for robot, result in sorted(job.results.items()):
            line = Marker(ns="routes", id=robot, type=Marker.LINE_STRIP, action=Marker.ADD)
            line.scale.x = 0.25
            r, g, b = colorsys.hsv_to_rgb(robot / max(1, world.n_agents), 0.9, 0.9)
            line.color = ColorRGBA(r=r, g=g, b=b, a=1.0)
            points = [world.agents[robot], *(world.tasks[t] for t in result.route)]
            line.points = [Point(x=float(x), y=float(y)) for x, y in points]
            markers.append(line)
        for marker in markers:
            marker.header.frame_id = topics.FRAME_ID
            marker.header.stamp = stamp
        self._marker_pub.publish(MarkerArray(markers=markers))

    def destroy_node(self) -> None:
        self._writer.close()  # the CSV copy, also after Ctrl-C
        super().destroy_node()


def _superseded(result: ResultMessage) -> bool:
    """A robot's report that it left the world for a newer one (no verdict on the world)."""
    return not result.converged and (result.reason or "").startswith("superseded")


def main(args: list[str] | None = None) -> int:
    start_process("coordinator", args)
    try:
        node = CoordinatorNode()
    except (ValueError, OSError) as exc:  # bad world file, labels or output: usage error
        print(f"coordinator: error: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    try:
        startup.announce_heard([node])
        rclpy.spin_until_future_complete(node, node.done)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return node.exit_code if node.done.done() else 130


if __name__ == "__main__":
    sys.exit(main())
