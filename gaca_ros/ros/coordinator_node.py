"""The ``coordinator`` node: publishes worlds, collects results, writes experiment records.

Worlds come from a world file or the paper's generator. Each (world, algorithm label) pair
is one *job*: the world is published with its algorithm configuration, every agent's robot
answers with its result, the coordinator checks the allocation (every task exactly once,
robots agree on owners and on the stopping round) and turns the results into the very
:class:`~gaca_ros.records.Record` the in-process experiment writes (``transport="ros"``),
with the oracle's optimum attached once it arrives. Jobs run one after another; the oracle
works on earlier worlds meanwhile, so it never holds the robots up.

A robot that dies is not waited for: a job closes once every agent has either reported or
is named lost by a robot that did (it was silent for that robot's ``dropout_timeout`` when
the robot stopped), and the record names the lost robots in ``extra["lost"]`` as the
simulator's does. ``world_timeout`` bounds every job regardless.

The bookkeeping lives in :class:`Campaign` (no rclpy), the node only moves messages. The
process exits with 0 when every record converged, 1 otherwise, 2 on bad input.
"""

from __future__ import annotations

import argparse
import colorsys
import json
import secrets
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import rclpy
from geometry_msgs.msg import Point
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.task import Future
from std_msgs.msg import ColorRGBA, String
from visualization_msgs.msg import Marker, MarkerArray

from gaca_ros import codec
from gaca_ros.cli.solve import algorithm_options
from gaca_ros.codec import CodecError, OracleMessage, ResultMessage, WorldMessage
from gaca_ros.core.metrics import allocation_problems
from gaca_ros.core.simulator import RunResult
from gaca_ros.core.world import World, load_worlds
from gaca_ros.experiment import (Optimum, parse_algorithms, pending_work, protocol_worlds,
                                 run_settings)
from gaca_ros.records import ORACLE, Record, RecordWriter, parse_label, record_from_run
from gaca_ros.ros import params, qos, topics

#: Seconds between two log lines about the same kind of dropped message.
LOG_THROTTLE = 5.0


@dataclass
class Job:
    """One world run with one algorithm label (or, with label ``milp``, the oracle only)."""

    world: World
    label: str
    message: WorldMessage
    results: dict[int, ResultMessage] = field(default_factory=dict)
    published: float | None = None
    finished: float | None = None
    run: RunResult | None = None

    @property
    def robots(self) -> int:
        """Results this job waits for: every agent's robot, none for an oracle-only job."""
        return 0 if self.label == ORACLE else self.world.n_agents

    @property
    def lost(self) -> list[int]:
        """Agents a robot which did report names lost, unless they reported convergence
        themselves: the survivors finished without them (see the module docstring). A lost
        robot's own late, unconverged report (it came back after the others had stopped)
        does not count against the survivors' allocation."""
        named = {p for r in self.results.values() for p in r.counters.lost_peers}
        return sorted(i for i in named.intersection(range(self.robots))
                      if i not in self.results or not self.results[i].converged)

    @property
    def complete(self) -> bool:
        """Every agent has reported or is lost."""
        return len(self.results) + len(self.lost) >= self.robots


@dataclass
class WorldEntry:
    """One world of the campaign: its jobs, whether it needs the oracle, its optimum."""

    world: World
    jobs: list[Job]
    write_oracle: bool
    known: Optimum | None
    oracle: OracleMessage | None = None
    oracle_given_up: bool = False
    written: bool = False

    @property
    def needs_oracle(self) -> bool:
        return self.known is None and not self.oracle_given_up

    @property
    def ready(self) -> bool:
        jobs_done = all(job.run is not None for job in self.jobs)
        return jobs_done and not self.written and (self.oracle is not None
                                                   or not self.needs_oracle)


class Campaign:
    """The jobs of one coordinator run and the records they make (pure bookkeeping).

    ``done`` are the records already in the output: finished (world, label) pairs are not
    run again, and a recorded oracle optimum is reused rather than solved again.
    """

    def __init__(self, worlds: Sequence[World], labels: Sequence[str], done: Sequence[Record],
                 *, settings: argparse.Namespace, run_id: str, use_oracle: bool) -> None:
        self.settings = settings
        self.entries: list[WorldEntry] = []
        self.jobs: list[Job] = []
        self._by_id: dict[str, Job] = {}
        order = {world.name: index for index, world in enumerate(worlds)}
        work = sorted(pending_work(worlds, labels, done), key=lambda t: order[t[0].name])
        for world, missing, known in work:
            index = order[world.name]
            wanted = use_oracle and known is None
            if not use_oracle:
                known = known or (None, False)
            robot_labels = [label for label in missing if label != ORACLE]
            write_oracle = ORACLE in missing and use_oracle
            jobs = [self._job(world, index, label, wanted, run_id)
                    for label in (robot_labels or ([ORACLE] if wanted else []))]
            if not jobs:
                continue
            self.entries.append(WorldEntry(world, jobs, write_oracle, known))
            self.jobs.extend(jobs)
        self._next = 0

    def _job(self, world: World, index: int, label: str, oracle: bool, run_id: str) -> Job:
        algorithm, refine, score = parse_label(label)
        s = self.settings
        options = algorithm_options(algorithm, argparse.Namespace(
            cbba_score=score or s.cbba_score)) if label != ORACLE else {}
        message = WorldMessage(
            world_id=f"{run_id}:{index}:{label}", world=world, algorithm=algorithm,
            options=options, topology=s.topology, loss=s.loss, seed=s.seed,
            max_rounds=s.max_rounds, refine=refine, oracle=oracle, label=label)
        job = Job(world, label, message)
        self._by_id[message.world_id] = job
        return job

    @property
    def worlds_by_id(self) -> dict[str, World]:
        """Every published world id -> world (what the codec checks answers against)."""
        return {wid: job.world for wid, job in self._by_id.items()}

    def next_job(self) -> Job | None:
        """The next job to publish, in world order; None when all were published."""
        if self._next >= len(self.jobs):
            return None
        job = self.jobs[self._next]
        self._next += 1
        return job

    def add_result(self, msg: ResultMessage, now: float) -> Job | None:
        """File a robot's result; returns its job (only results of published jobs count)."""
        job = self._by_id.get(msg.world_id)
        if job is None or job.published is None or job.run is not None:
            return None
        job.results.setdefault(msg.robot, msg)
        job.finished = now
        return job

    def finish(self, job: Job, now: float, *, timeout: float | None = None) -> RunResult:
        """Close ``job`` with the results it has (``timeout``: why some are missing)."""
        assert job.published is not None
        job.run = job_run(job, seconds=(job.finished or now) - job.published, timeout=timeout)
        return job.run

    def add_oracle(self, msg: OracleMessage) -> None:
        for entry in self.entries:
            if entry.world.name == msg.world and entry.oracle is None and entry.needs_oracle:
                entry.oracle = msg

    def awaiting_oracle(self) -> list[WorldEntry]:
        return [e for e in self.entries if not e.written and e.needs_oracle and e.oracle is None]

    def give_up_oracle(self) -> None:
        """Record the worlds still without an optimum as having none (the oracle is late)."""
        for entry in self.awaiting_oracle():
            entry.oracle_given_up = True

    def ready_records(self) -> list[list[Record]]:
        """The records of every world that has just become complete, each world together."""
        out = []
        for entry in self.entries:
            if entry.ready:
                entry.written = True
                out.append(self._records(entry))
        return out

    def _records(self, entry: WorldEntry) -> list[Record]:
        s = self.settings
        optimum, proven = entry.known or (None, False)
        oracle_run = None
        if entry.oracle is not None:
            oracle_run = oracle_as_run(entry.oracle, entry.world)
            optimum = oracle_run.cost
            proven = bool(entry.oracle.optimal) and optimum is not None
        records = []
        for job in entry.jobs:
            if job.label == ORACLE:
                continue
            assert job.run is not None
            score = parse_label(job.label)[2] or s.cbba_score
            records.append(record_from_run(
                entry.world, job.run, optimum=optimum, proven=proven, transport="ros",
                topology=s.topology, loss=s.loss,
                cbba_score=score if job.message.algorithm == "cbba" else None))
        if entry.write_oracle and oracle_run is not None and oracle_run.cost is not None:
            records.append(record_from_run(entry.world, oracle_run, optimum=optimum,
                                           proven=proven, transport="ros",
                                           topology=s.topology, loss=s.loss))
        return records

    @property
    def done(self) -> bool:
        return self._next >= len(self.jobs) and all(e.written for e in self.entries)


def job_run(job: Job, *, seconds: float, timeout: float | None = None) -> RunResult:
    """The robots' results of one job as the simulator's :class:`RunResult`.

    Mirrors ``core.simulator``: converged only if every surviving robot stopped on
    convergence, all at the same round, agreeing on every owner, none of them a lost robot,
    with a valid allocation.
    """
    world, msg = job.world, job.message
    n = world.n_agents
    lost = job.lost
    results = {i: r for i, r in job.results.items() if i not in lost}
    routes = [list(results[i].route) if i in results else [] for i in range(n)]
    iterations = sorted({r.iterations for r in results.values() if r.iterations is not None})
    converged = bool(results) and all(r.converged for r in results.values())
    reason = next((r.reason for r in results.values() if r.reason), None)
    missing = [i for i in range(n) if i not in results and i not in lost]
    if missing:
        converged = False
        reason = f"no result from robot(s) {missing[:10]} within {timeout} s"
    elif len(iterations) > 1:
        converged, reason = False, f"robots stopped at different rounds {iterations}"
    elif converged:
        owners = [r.owners for _, r in sorted(results.items())]
        if any(o != owners[0] for o in owners[1:]):
            converged, reason = False, "agents disagree on task owners"
        elif set(owners[0]) & set(lost):
            converged, reason = False, f"tasks still held by lost robots {lost}"
        elif problems := allocation_problems(world, routes):
            converged, reason = False, "; ".join(problems)
    if converged:
        reason = None
    counters = [r.counters for r in job.results.values()]  # every robot that reported
    dropped: dict[str, int] = {}
    for c in counters:
        for key, value in c.dropped.items():
            dropped[key] = dropped.get(key, 0) + value
    extra: dict[str, Any] = {"lost": lost} if lost else {}
    extra["ros"] = {
        "world_id": msg.world_id,
        "rounds": max((r.rounds for r in results.values()), default=0),
        "messages": sum(c.sent for c in counters),
        "bytes": sum(c.sent_bytes for c in counters),
        "resends": sum(c.resends for c in counters),
        "timeouts": sum(c.timeouts for c in counters),
        "catch_ups": sum(c.catch_ups for c in counters),
        "lost_peers": sorted({p for c in counters for p in c.lost_peers}),
        "dropped": dropped,
    }
    return RunResult(world.name, msg.algorithm,
                     world.allocation_cost(routes) if converged else None, routes,
                     iterations[-1] if iterations else None, converged, seconds, msg.refine,
                     reason=reason, extra=extra)


def oracle_as_run(msg: OracleMessage, world: World) -> RunResult:
    """The oracle's answer as ``OracleResult.as_run`` makes it in-process."""
    routes = [list(r) for r in msg.routes] or [[] for _ in range(world.n_agents)]
    return RunResult(world.name, ORACLE, msg.cost, routes, iterations=None,
                     converged=msg.cost is not None, seconds=msg.seconds, reason=msg.error,
                     extra={"optimal": msg.optimal, "gap": msg.gap})


def summarize(records: Sequence[Record], *, jobs: int, seconds: float) -> dict[str, Any]:
    """The run's summary: counts, failures and ROS wall time per world."""
    failed = [f"{r.world} {r.algorithm}: {r.reason}" for r in records if not r.converged]
    walls = [r.seconds for r in records if r.algorithm != ORACLE and r.converged]
    return {
        "jobs": jobs, "records": len(records), "failed": len(failed),
        "failures": failed[:20], "seconds": round(seconds, 3),
        "world_seconds_mean": round(sum(walls) / len(walls), 4) if walls else None,
        "world_seconds_max": round(max(walls), 4) if walls else None,
    }


class CoordinatorNode(Node):
    """Runs the campaign over the ROS graph (see the module docstring)."""

    def __init__(self, **kwargs) -> None:
        super().__init__("gaca_coordinator", **kwargs)
        self.params = p = params.declare(self, params.COORDINATOR)
        worlds = self._worlds()
        settings = run_settings(topology=p.topology, loss=p.loss, seed=p.seed,
                                max_rounds=p.max_rounds or None)
        labels = [label for label in parse_algorithms(p.algorithms, settings)
                  if p.use_oracle or label != ORACLE]
        self._writer = RecordWriter(p.out)
        self.campaign = Campaign(worlds, labels, self._writer.records, settings=settings,
                                 run_id=p.run_id or secrets.token_hex(4),
                                 use_oracle=p.use_oracle)
        self._worlds_by_id = self.campaign.worlds_by_id
        biggest = max((w.n_agents for w in worlds), default=0)
        self._expected = p.expected_nodes or biggest + int(p.use_oracle)
        self._world_pub = self.create_publisher(String, topics.WORLD, qos.world())
        self._marker_pub = self.create_publisher(MarkerArray, topics.MARKERS, qos.latched())
        self._result_sub = self.create_subscription(String, topics.RESULT, self._on_result,
                                                    qos.result())
        self._oracle_sub = self.create_subscription(String, topics.ORACLE, self._on_oracle,
                                                    qos.oracle())
        self._timer = self.create_timer(0.1, self._on_tick)
        self.done = Future()
        self.exit_code = 0
        self.summary: dict[str, Any] = {}
        self._job: Job | None = None
        self._started = time.monotonic()
        self._oracle_progress = self._started
        self._written: list[Record] = []
        self._running = False
        self._first_job_at: float | None = None
        self.get_logger().info(f"{len(self.campaign.jobs)} job(s) over "
                               f"{len(self.campaign.entries)} world(s); waiting for "
                               f"{self._expected} world subscriber(s)")

    def _worlds(self) -> list[World]:
        p = self.params
        limits = {"max_agents": p.max_agents, "max_tasks": p.max_tasks}
        if p.worlds_file:
            return load_worlds(p.worlds_file, **limits)
        if p.protocol == "paper":
            from gaca_ros.core.generate import paper_worlds

            return list(paper_worlds(p.per_size, sizes=tuple(p.sizes), seed=p.world_seed))
        return protocol_worlds(p.protocol, per_size=p.per_size, per_cell=p.per_cell,
                               seed=p.world_seed)

    # -------------------------------------------------------------- callbacks

    def _on_tick(self) -> None:
        now = time.monotonic()
        if not self._running:
            ready = self._fleet_discovered()
            if ready or now - self._started > self.params.startup_timeout:
                if not ready:
                    self.get_logger().warning(
                        f"starting with {self.count_subscribers(topics.WORLD)} of "
                        f"{self._expected} expected world subscribers")
                self._running = True
                self._first_job_at = time.time()
                self._publish_next(now)
            return
        job = self._job
        if job is not None and job.published is not None and \
                now - job.published > self.params.world_timeout:
            self._close(job, now, timeout=self.params.world_timeout)
        if self._job is None and self.campaign.awaiting_oracle():
            if now - self._oracle_progress > self.params.oracle_timeout:
                self.get_logger().error(f"no oracle answer for {self.params.oracle_timeout} "
                                        "s; recording the remaining worlds without optimum")
                self.campaign.give_up_oracle()
        self._write_ready()

    def _fleet_discovered(self) -> bool:
        """Every expected node subscribes to the worlds, and the robots' state endpoints are
        known too (robots discover each other at about the same time, so the first world
        does not pay for discovery)."""
        robots = self._expected - int(self.params.use_oracle)
        return self.count_subscribers(topics.WORLD) >= self._expected and \
            self.count_publishers(topics.STATE) >= robots and \
            self.count_subscribers(topics.STATE) >= robots

    def _on_result(self, msg: String) -> None:
        try:
            result = codec.decode_result(msg.data, worlds=self._worlds_by_id)
        except CodecError as exc:
            self._reject("result", exc)
            return
        now = time.monotonic()
        job = self.campaign.add_result(result, now)
        if job is not None and job is self._job and job.complete:
            self._close(job, now)

    def _on_oracle(self, msg: String) -> None:
        try:
            answer = codec.decode_oracle(msg.data, worlds=self._worlds_by_id)
        except CodecError as exc:
            self._reject("oracle", exc)
            return
        self._oracle_progress = time.monotonic()
        self.campaign.add_oracle(answer)
        self._write_ready()

    # ---------------------------------------------------------------- helpers

    def _publish_next(self, now: float) -> None:
        self._job = job = self.campaign.next_job()
        if job is None:
            self._oracle_progress = max(self._oracle_progress, now)
            self._write_ready()
            return
        job.published = now
        self._world_pub.publish(String(data=codec.encode_world(job.message)))
        if job.complete:  # an oracle-only job has no robots to wait for
            self._close(job, now)

    def _close(self, job: Job, now: float, *, timeout: float | None = None) -> None:
        run = self.campaign.finish(job, now, timeout=timeout)
        if job.label != ORACLE:
            self._publish_markers(job)
            done = sum(j.run is not None for j in self.campaign.jobs)
            status = f"cost {run.cost:.3f}" if run.cost is not None else f"FAILED: {run.reason}"
            self.get_logger().info(
                f"[{done}/{len(self.campaign.jobs)}] {job.world.name} {job.label}: {status}, "
                f"iterations {run.iterations}, {run.seconds:.3f} s")
        self._publish_next(now)

    def _write_ready(self) -> None:
        for records in self.campaign.ready_records():
            self._writer.write(records)
            self._written.extend(records)
        if self.campaign.done and not self.done.done():
            self._finish()

    def _finish(self) -> None:
        self.summary = summarize(self._written, jobs=len(self.campaign.jobs),
                                 seconds=time.monotonic() - self._started)
        self.summary["first_job_at"] = self._first_job_at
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

    def _reject(self, kind: str, exc: CodecError) -> None:
        self.get_logger().warning(f"dropped a {kind} message ({exc})",
                                  throttle_duration_sec=LOG_THROTTLE)

    def destroy_node(self) -> None:
        self._writer.close()  # the CSV copy, also after Ctrl-C
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    rclpy.init(args=args)
    try:
        node = CoordinatorNode()
    except (ValueError, OSError) as exc:  # bad world file, labels or output: usage error
        print(f"coordinator: error: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    code = 130
    try:
        rclpy.spin_until_future_complete(node, node.done)
        code = node.exit_code if node.done.done() else 130
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    node.destroy_node()
    rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
