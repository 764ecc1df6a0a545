"""The coordinator and the oracle against careless operators and adversaries (issue 12).

Every test starts real node processes (``supervise.start_node``) on this session's private
domain, one by one, so it can kill, delay or double them; the test process itself joins
the graph where it plays a monitor, an attacker or a coordinator. Each case failed on the
code before the fix (see the test's docstring for how).
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import signal
from pathlib import Path
from typing import Iterator

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from gaca_ros.wire import codec  # noqa: E402
from gaca_ros.wire.codec import WorldMessage  # noqa: E402
from gaca_ros.core.generate import random_world  # noqa: E402
from gaca_ros.core.simulator import simulate  # noqa: E402
from gaca_ros.core.world import World, dump_worlds  # noqa: E402
from gaca_ros.lab.records import Record, read_records  # noqa: E402
from gaca_ros.ros.protocol import params, topics  # noqa: E402
from gaca_ros.ros.nodes import qos  # noqa: E402
from gaca_ros.ros.runner.spec import NodeSpec, fleet_nodes  # noqa: E402
from gaca_ros.ros.runner.netns import dds_env, isolation  # noqa: E402
from gaca_ros.ros.runner.supervise import FleetProcess, start_node, stop_processes  # noqa: E402
from gaca_ros.wire.trust import (COORDINATOR_IDENTITY, Keystore, Trust, body_of,  # noqa: E402
                                 create_keystore)


class Bus:
    """Node processes started one at a time on the session's domain, and this test's own
    rclpy nodes on the same graph (spun by :meth:`wait`)."""

    def __init__(self, run_dir: Path, domain_id: int, context: object, wait_until) -> None:
        self.run_dir = run_dir
        run_dir.mkdir(parents=True, exist_ok=True)
        self._iso = isolation("auto")
        self._env = dds_env(domain_id)
        self.processes: list[FleetProcess] = []
        self.context = context
        self.executor = SingleThreadedExecutor(context=context)
        self._wait_until = wait_until

    def start(self, spec: NodeSpec) -> FleetProcess:
        proc = start_node(spec, run_dir=self.run_dir, env=self._env, isolation_=self._iso)
        self.processes.append(proc)
        return proc

    def node(self, name: str):
        node = rclpy.create_node(name, context=self.context)
        self.executor.add_node(node)
        return node

    def wait(self, done, what: str) -> None:
        self._wait_until(done, step=lambda: self.executor.spin_once(timeout_sec=0.05),
                         what=what)

    def exit_code(self, proc: FleetProcess, what: str) -> int:
        self.wait(lambda: proc.popen.poll() is not None, what)
        return proc.popen.returncode

    def close(self) -> None:
        for node in self.executor.get_nodes():
            node.destroy_node()
        self.executor.shutdown()
        stop_processes(self.processes)
        self._iso.close()


@pytest.fixture
def bus(tmp_path, ros_domain_id, ros_context, wait_until) -> Iterator[Bus]:
    b = Bus(tmp_path / "run", ros_domain_id, ros_context, wait_until)
    try:
        yield b
    finally:
        b.close()


#: Seconds a coordinator waits for an oracle that is not coming yet: long enough for its
#: robots to be discovered on a loaded machine, so it starts without the oracle only.
NO_ORACLE_YET = 15.0


def log(proc: FleetProcess) -> str:
    return proc.log_path.read_text(errors="replace")


def fleet(tmp_path: Path, worlds: list[World], *, robots: int = 3, oracle: bool = True,
          keystore: str | None = None,
          **coordinator) -> tuple[NodeSpec | None, list[NodeSpec], NodeSpec]:
    """(oracle, robots, coordinator) specs for ``worlds`` written to a file of this test."""
    path = tmp_path / f"worlds-{worlds[0].name}.json"
    path.write_text(dump_worlds(worlds))
    values = {"worlds_file": str(path), "out": str(tmp_path / "r.jsonl"),
              "algorithms": "gaca", "summary_path": str(tmp_path / "summary.json"),
              **coordinator}
    specs = fleet_nodes(robots=robots, coordinator=values,
                        oracle={"nice": 0, "log_path": str(tmp_path / "oracle.jsonl")}
                        if oracle else None, keystore=keystore)
    oracle_spec = specs[0] if oracle else None
    return oracle_spec, [s for s in specs if s.is_robot], specs[-1]


def coordinator_spec(spec: NodeSpec, label: str, **changes) -> NodeSpec:
    return dataclasses.replace(spec, label=label, parameters=params.merged(
        params.COORDINATOR, {**spec.parameters, **changes}))


def assert_like_the_simulator(records: list[Record], worlds: list[World],
                              label: str = "gaca") -> None:
    by_key = {r.key: r for r in records}
    for world in worlds:
        sim = simulate(world, label.split("-")[0] if label.startswith("cbba") else label,
                       options={"score": "minsum"} if label == "cbba-minsum" else None)
        record = by_key[(world.name, label)]
        assert record.converged, record.reason
        assert (record.routes, record.iterations) == (sim.routes, sim.iterations)


def test_fleet_roles_are_read_from_node_names_in_the_coordinators_namespace():
    from gaca_ros.ros.nodes.coordinator import fleet_roles

    names = [("robot_0", "/"), ("robot_2", "/"), ("robot", "/"), ("robot_1", "/other"),
             ("monitor", "/"), ("gaca_oracle", "/other"), ("gaca_coordinator", "/"),
             ("gaca_coordinator", "/"), ("robot_07", "/")]
    assert fleet_roles(names, "/") == ({0, 2}, False, 2)
    assert fleet_roles(names, "/other") == ({1}, True, 0)


def test_a_robot_id_is_read_back_from_its_node_name_or_namespace_and_nothing_else():
    for robot in (0, 7, 120):
        assert topics.robot_id_of(topics.robot_node_name(robot)) == robot
        assert topics.robot_id_of(topics.robot_namespace(robot)) == robot
    for name in ("robot", "robot_", "robot_07", "robot_-1", "robots_0-3", "robot_2/x", "xrobot_2"):
        assert topics.robot_id_of(name) is None, name


# ------------------------------------------------------------------ records and resume

@pytest.mark.slow
def test_a_coordinator_killed_after_three_jobs_leaves_three_records_and_a_restart_gets_the_optima(
        tmp_path, bus):
    """Before: records were written only once the oracle answered, so a coordinator killed
    after 3 finished jobs (no oracle yet) left 0 records on disk. Now each job's record is
    on disk before its progress line; the restarted coordinator (same world names) runs
    the rest and writes every record again with its optimum."""
    worlds = [random_world(3, 6, seed=s, name=f"kill-{s}") for s in range(3)]
    oracle, robots, coordinator = fleet(tmp_path, worlds, algorithms="gaca,cbba-minsum",
                                        startup_timeout=NO_ORACLE_YET, oracle_timeout=600.0)
    for spec in robots:
        bus.start(spec)
    first = bus.start(coordinator)
    bus.wait(lambda: "[3/6]" in log(first), "three finished jobs")
    os.killpg(first.popen.pid, signal.SIGKILL)
    first.popen.wait()
    out = tmp_path / "r.jsonl"
    lines = [json.loads(line) for line in out.read_text().splitlines()]  # valid JSONL
    # the kill races the next job: at least every job whose progress line was printed is
    # on disk (a record is written before its progress line), in the campaign's job order
    reported = max(int(k) for k in re.findall(r"\[(\d+)/6\]", log(first)))
    jobs = [(w.name, a) for w in worlds for a in ("gaca", "cbba-minsum")]
    assert len(lines) >= reported >= 3
    assert [(r["world"], r["algorithm"]) for r in lines] == jobs[:len(lines)]
    assert all(r["optimum"] is None for r in lines)
    bus.start(oracle)
    again = bus.start(coordinator_spec(coordinator, "coordinator-restart",
                                       startup_timeout=60.0))
    assert bus.exit_code(again, "the restarted coordinator") == 0, log(again)
    records = read_records(out)
    assert {r.key for r in records} == {(w.name, a) for w in worlds
                                        for a in ("gaca", "cbba-minsum", "milp")}
    assert all(r.proven and r.percent_optimality is not None for r in records)
    assert_like_the_simulator(records, worlds)
    assert_like_the_simulator(records, worlds, "cbba-minsum")


# ------------------------------------------------------------------ readiness by role

@pytest.mark.slow
def test_a_late_oracle_gets_every_world_it_missed_and_a_monitor_is_not_taken_for_it(
        tmp_path, bus):
    """Before: any world subscriber counted as ready (this monitor passed for the oracle,
    so no warning), and the world topic keeps one world, so the late oracle saw only the
    last and the coordinator waited out ``oracle_timeout`` (here the hang guard)."""
    worlds = [random_world(3, 6, seed=s, name=f"late-{s}") for s in range(4)]
    oracle, robots, coordinator = fleet(tmp_path, worlds, startup_timeout=NO_ORACLE_YET,
                                        oracle_timeout=600.0)
    monitor = bus.node("monitor")
    seen: list[str] = []
    monitor.create_subscription(String, topics.WORLD, lambda m: seen.append(m.data),
                                qos.world_reader())
    for spec in robots:
        bus.start(spec)
    proc = bus.start(coordinator)
    bus.wait(lambda: "[4/4]" in log(proc), "every robot job")
    assert "starting without the oracle node" in log(proc)
    assert seen  # the monitor was on the world topic all along
    bus.start(oracle)
    assert bus.exit_code(proc, "the coordinator") == 0, log(proc)
    records = read_records(tmp_path / "r.jsonl")
    assert len(records) == 8 and all(r.proven for r in records)


# ------------------------------------------------------------------ two coordinators

@pytest.mark.slow
def test_two_coordinators_warn_and_take_turns_without_a_superseded_world_timing_out(
        tmp_path, bus):
    """Before: neither warned, and the world one coordinator's newer world superseded on
    the robots was recorded as a robot timeout (exit 1)."""
    ours = [random_world(3, 6, seed=s, name=f"a-{s}") for s in range(3)]
    theirs = [random_world(3, 6, seed=10 + s, name=f"b-{s}") for s in range(3)]
    _, robots, first = fleet(tmp_path, ours, oracle=False, world_timeout=30.0)
    _, _, second = fleet(tmp_path, theirs, oracle=False, world_timeout=30.0)
    for spec in robots:
        bus.start(spec)
    a = bus.start(coordinator_spec(first, "coordinator-a", out=str(tmp_path / "a.jsonl"),
                                   summary_path=""))
    b = bus.start(coordinator_spec(second, "coordinator-b", out=str(tmp_path / "b.jsonl"),
                                   summary_path=""))
    for proc in (a, b):
        assert bus.exit_code(proc, proc.spec.label) == 0, log(proc)
        assert "2 coordinator nodes in namespace" in log(proc)
    assert_like_the_simulator(read_records(tmp_path / "a.jsonl"), ours)
    assert_like_the_simulator(read_records(tmp_path / "b.jsonl"), theirs)


# ------------------------------------------------------------------ forged worlds

def forger(bus: Bus, *, times: int) -> tuple[list[str], object]:
    """An attacker on the graph: copies each of the first ``times`` worlds it hears under
    a new id, as its own world publisher; returns the forged ids and its world reader."""
    node = bus.node("attacker")
    pub = node.create_publisher(String, topics.WORLD, qos.world())
    forged: list[str] = []

    def on_world(msg: String) -> None:
        try:  # it can read a signed world, not sign one
            world = codec.decode_world(body_of(msg.data))
        except codec.CodecError:
            return
        if len(forged) < times and not world.world_id.endswith(":forged"):
            copy = dataclasses.replace(world, world_id=world.world_id + ":forged")
            forged.append(copy.world_id)
            pub.publish(String(data=codec.encode_world(copy)))

    return forged, node.create_subscription(String, topics.WORLD, on_world,
                                            qos.world_reader())


def start_attacked(bus: Bus, robots: list[NodeSpec], coordinator: NodeSpec,
                   reader) -> tuple[list[FleetProcess], FleetProcess]:
    """The coordinator first (it waits for its robots), the robots once the attacker hears
    it: the attack then lands on the first world, however slow discovery is."""
    proc = bus.start(coordinator)
    bus.wait(lambda: reader.get_publisher_count() >= 2,  # its own and the coordinator's
             "the attacker to hear the worlds")
    return [bus.start(spec) for spec in robots], proc


@pytest.mark.slow
def test_without_a_keystore_a_forged_world_is_detected_and_the_real_one_run_again(
        tmp_path, bus):
    """Before: the robots abandoned the real world for the forged copy and it was recorded
    as a robot timeout (exit 1), with no word about a second world source."""
    worlds = [random_world(3, 24, seed=s, name=f"forged-{s}") for s in range(2)]
    _, robots, coordinator = fleet(tmp_path, worlds, oracle=False, world_timeout=30.0)
    forged, reader = forger(bus, times=1)
    procs, proc = start_attacked(bus, robots, coordinator, reader)
    assert bus.exit_code(proc, "the coordinator") == 0, log(proc)
    assert len(forged) == 1
    for node in (proc, *procs):  # issue 23: each says once that it has no keystore
        assert log(node).count(": no keystore (keystore parameter") == 1, node.spec.label
    text = log(proc)
    assert "publishers of gaca/world but 1 coordinator(s)" in text
    assert f"contested by {forged[0]}" in text
    assert_like_the_simulator(read_records(tmp_path / "r.jsonl"), worlds)


@pytest.mark.slow
def test_with_a_keystore_a_forged_copy_of_every_world_leaves_every_allocation_unchanged(
        tmp_path, bus):
    """Before: a copy of the current world under a new id made the robots abandon the real
    one. With a keystore the copies (unsigned: the attacker has no coordinator key) are
    dropped and logged by the robots and the coordinator, and every world is allocated as
    in the unattacked run, the oracle's optima included."""
    keys = create_keystore(tmp_path / "keys", robots=3)
    worlds = [random_world(3, 12, seed=s, name=f"signed-{s}") for s in range(2)]
    oracle, robots, coordinator = fleet(tmp_path, worlds, keystore=str(keys),
                                        algorithms="gaca,cbba-minsum", world_timeout=30.0)
    forged, reader = forger(bus, times=10)
    bus.start(oracle)
    procs, proc = start_attacked(bus, robots, coordinator, reader)
    assert bus.exit_code(proc, "the coordinator") == 0, log(proc)
    assert len(forged) == 4  # every world of the campaign
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["dropped"]["unauthenticated"] >= len(forged)
    assert "contested" not in log(proc)  # the robots never took a forged world
    for robot in procs:  # the forged worlds reach each robot in its own time
        bus.wait(lambda: "dropped a world message (unsigned" in log(robot),
                 f"{robot.spec.label} to drop a forged world")
    records = read_records(tmp_path / "r.jsonl")
    assert all(r.proven for r in records) and len(records) == 6
    assert_like_the_simulator(records, worlds)
    assert_like_the_simulator(records, worlds, "cbba-minsum")


# ------------------------------------------------------------------ the oracle

@pytest.mark.slow
def test_the_oracle_answers_a_world_too_large_to_model_at_once_and_signs_for_the_coordinator(
        tmp_path, bus):
    """Before: a 3000-task world kept the oracle building its model far past its 60 s
    limit (160 s and 1.6 GB measured), and later worlds waited. Now it is answered
    ``optimal: false`` with the reason at once and the next world is solved; with a
    keystore only the coordinator's signed requests are answered, signed as the oracle."""
    keys = Keystore.load(create_keystore(tmp_path / "keys", robots=1))
    spec = NodeSpec("oracle", "oracle", params.merged(params.ORACLE_NODE, {
        "nice": 0, "log_path": "", "keystore": str(keys.directory), "time_limit": 60.0}))
    proc = bus.start(spec)
    node = bus.node("asker")
    answers: list[str] = []
    node.create_subscription(String, topics.OPTIMUM, lambda m: answers.append(m.data),
                             qos.oracle())
    pub = node.create_publisher(String, topics.ORACLE_REQUEST, qos.oracle())
    bus.wait(lambda: pub.get_subscription_count() >= 1, "the oracle to subscribe")
    huge = random_world(5, 3000, seed=0, name="huge")
    small = random_world(2, 5, seed=1, name="small")
    coordinator, robot = Trust(keys, COORDINATOR_IDENTITY), Trust(keys, "robot/0")

    def request(world_id: str, world: World) -> str:
        return codec.encode_world(WorldMessage(world_id, world, "gaca", oracle=True))

    pub.publish(String(data=request("unsigned:1", small)))
    pub.publish(String(data=robot.seal(request("robot:1", small))))
    pub.publish(String(data=coordinator.seal(request("huge:1", huge))))
    pub.publish(String(data=coordinator.seal(request("small:1", small))))
    bus.wait(lambda: len(answers) >= 2, "the answers to the coordinator's requests")
    worlds = {"huge:1": huge, "small:1": small}
    got = []
    for text in answers:
        signer, body = Trust(keys).open(text)
        assert signer == "oracle"
        got.append(codec.decode_oracle(body, worlds=worlds))
    assert [a.world_id for a in got] == ["huge:1", "small:1"]
    assert got[0].cost is None and not got[0].optimal
    assert "model too large: 5 agents x 3000 tasks" in got[0].error
    assert got[1].optimal and got[1].error is None
    assert "dropped a world message (unsigned" in log(proc)
    assert proc.popen.poll() is None
