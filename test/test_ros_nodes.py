"""Each node in-process: private rclpy contexts, one executor, the session's DDS isolation."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Callable

import pytest
import yaml

rclpy = pytest.importorskip("rclpy")

from nav_msgs.msg import Path as PathMsg  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from gaca_ros import codec  # noqa: E402
from gaca_ros.codec import WorldMessage  # noqa: E402
from gaca_ros.core.algorithms import ALGORITHMS  # noqa: E402
from gaca_ros.core.generate import random_world  # noqa: E402
from gaca_ros.core.simulator import simulate  # noqa: E402
from gaca_ros.core.world import dump_worlds  # noqa: E402
from gaca_ros.records import read_records  # noqa: E402
from gaca_ros.ros import params, qos, topics  # noqa: E402
from gaca_ros.ros.coordinator_node import CoordinatorNode  # noqa: E402
from gaca_ros.ros.oracle_node import OracleNode  # noqa: E402
from gaca_ros.ros.robot_node import RobotNode, make_robots  # noqa: E402

CONFIG = Path(__file__).resolve().parents[1] / "config"
#: Parameters every rclpy node declares by itself.
BUILT_IN = {"use_sim_time", "start_type_description_service"}
#: Upper bound on any wait below: a hang guard, never a performance assertion.
HANG_GUARD = 60.0


def overrides(**values) -> list[Parameter]:
    return [Parameter(k, value=v) for k, v in values.items()]


def spin_until(executor: SingleThreadedExecutor, done: Callable[[], bool]) -> None:
    deadline = time.monotonic() + HANG_GUARD
    while not done():
        assert time.monotonic() < deadline, "the nodes did not get there"
        executor.spin_once(timeout_sec=0.05)


@pytest.fixture
def executor(ros_context):
    ex = SingleThreadedExecutor(context=ros_context)
    yield ex
    for node in ex.get_nodes():
        node.destroy_node()
    ex.shutdown()


def add(executor, *nodes):
    for node in nodes:
        executor.add_node(node)
    return nodes


class Listener:
    """A test node recording every message of some topics."""

    def __init__(self, executor, ros_context, subscriptions) -> None:
        self.node = rclpy.create_node("listener", context=ros_context)
        executor.add_node(self.node)
        self.got: dict[str, list] = {}
        for topic, kind, profile in subscriptions:
            self.got[topic] = []
            self.node.create_subscription(kind, topic, self.got[topic].append, profile)

    def publisher(self, topic, profile):
        return self.node.create_publisher(String, topic, profile)


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_robots_coordinator_and_oracle_allocate_like_the_simulator(
        executor, ros_context, tmp_path, algorithm):
    worlds = [random_world(3, 7, seed=s, name=f"nodes-{s}") for s in range(2)]
    (tmp_path / "worlds.json").write_text(dump_worlds(worlds))
    listener = Listener(executor, ros_context, [
        (topics.MARKERS, MarkerArray, qos.latched()),
        *((topics.route_topic(i), PathMsg, qos.latched()) for i in range(3))])
    robots = add(executor, *(RobotNode(i, context=ros_context) for i in range(3)))
    add(executor, OracleNode(context=ros_context, parameter_overrides=overrides(
        log_path=str(tmp_path / "oracle.jsonl"), nice=0)))
    coordinator, = add(executor, CoordinatorNode(
        context=ros_context, parameter_overrides=overrides(
            worlds_file=str(tmp_path / "worlds.json"), out=str(tmp_path / "r.jsonl"),
            algorithms=algorithm, summary_path=str(tmp_path / "summary.json"))))
    spin_until(executor, coordinator.done.done)
    assert coordinator.exit_code == 0
    records = read_records(tmp_path / "r.jsonl")
    assert (tmp_path / "r.csv").exists()
    by_label = {(r.world, r.algorithm): r for r in records}
    for world in worlds:
        sim = simulate(world, algorithm)
        ros = next(r for (w, label), r in by_label.items()
                   if w == world.name and label != "milp")
        assert (ros.routes, ros.iterations, ros.converged) == \
            (sim.routes, sim.iterations, sim.converged)
        assert ros.cost == pytest.approx(sim.cost, abs=1e-9)
        assert ros.transport == "ros" and ros.proven and ros.optimum <= ros.cost + 1e-9
        assert by_label[(world.name, "milp")].cost == pytest.approx(ros.optimum)
    log = [json.loads(line) for line in (tmp_path / "oracle.jsonl").read_text().splitlines()]
    assert {entry["world"] for entry in log} == {w.name for w in worlds}
    assert json.loads((tmp_path / "summary.json").read_text())["failed"] == 0
    spin_until(executor, lambda: listener.got[topics.MARKERS] and all(
        listener.got[topics.route_topic(i)] for i in range(3)))
    last = worlds[-1]
    for robot in robots:
        path = listener.got[topics.route_topic(robot.robot_id)][-1]
        route = by_label[(last.name, ros.algorithm)].routes[robot.robot_id]
        assert path.header.frame_id == topics.FRAME_ID
        assert [(p.pose.position.x, p.pose.position.y) for p in path.poses] == \
            [tuple(last.tasks[t]) for t in route]
    markers = listener.got[topics.MARKERS][-1].markers
    assert len([m for m in markers if m.ns == "routes"]) == 3


def test_robot_drops_bad_messages_counts_them_and_reports_a_lost_peer(executor, ros_context):
    world = random_world(3, 6, seed=8, name="lossy")  # robot 2 never comes
    fast = overrides(round_timeout=0.3, dropout_timeout=1.5, resend_period=0.1)
    add(executor, *(RobotNode(i, context=ros_context, parameter_overrides=fast)
                    for i in range(2)))
    listener = Listener(executor, ros_context, [(topics.RESULT, String, qos.result())])
    world_pub = listener.publisher(topics.WORLD, qos.world())
    state_pub = listener.publisher(topics.STATE, qos.state(3))
    msg = WorldMessage("lossy:1", world, "cbba", max_rounds=6)
    world_pub.publish(String(data=codec.encode_world(msg)))
    world_pub.publish(String(data="{broken"))  # a bad world is dropped, the run goes on
    template = json.loads(codec.encode_state(
        codec.StateMessage("lossy:1", 1, _cbba_state(world, 1), conv=(True,)),
        n_agents=3, n_tasks=6))
    bad = ["not json", json.dumps({**template, "kind": "world"}),
           json.dumps({**template, "s": [None, 0.0, 0.0]}),
           json.dumps({**template, "sender": 9}), json.dumps({**template, "z": [0]})]
    deadline = time.monotonic() + 0.3
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)
    for text in bad:
        state_pub.publish(String(data=text))
    spin_until(executor, lambda: len(listener.got[topics.RESULT]) == 2)
    results = [codec.decode_result(m.data, worlds={"lossy:1": world})
               for m in listener.got[topics.RESULT]]
    for result in results:
        assert not result.converged and result.iterations == 6
        assert result.counters.lost_peers == (2,)
        assert result.counters.timeouts >= 1
        assert {"json", "kind", "nan", "sender", "length"} <= set(result.counters.dropped)


def _cbba_state(world, sender):
    from gaca_ros.core.algorithms import make_allocator

    agent = make_allocator("cbba", world, sender)
    agent.local_step()
    return agent.outgoing_state()


def test_robot_ids_run_several_robots_in_one_process(executor, ros_context):
    nodes = make_robots(context=ros_context, parameter_overrides=overrides(robot_ids=[2, 5]))
    add(executor, *nodes)
    assert [(n.get_name(), n.robot_id, n.get_parameter("robot_id").value) for n in nodes] == \
        [("robot_2", 2, 2), ("robot_5", 5, 5)]
    single = make_robots(context=ros_context, parameter_overrides=overrides(robot_id=4))
    add(executor, *single)
    assert [(n.get_name(), n.robot_id) for n in single] == [("robot", 4)]


def test_robot_outside_the_world_stays_idle(executor, ros_context):
    robot, = add(executor, RobotNode(7, context=ros_context))
    listener = Listener(executor, ros_context, [(topics.STATE, String, qos.state(4))])
    pub = listener.publisher(topics.WORLD, qos.world())
    pub.publish(String(data=codec.encode_world(
        WorldMessage("idle:1", random_world(3, 4, seed=0), "cbba"))))
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    assert robot._world is None and listener.got[topics.STATE] == []


def test_oracle_solves_each_requested_world_once_and_logs_it(executor, ros_context, tmp_path):
    add(executor, OracleNode(context=ros_context, parameter_overrides=overrides(
        log_path=str(tmp_path / "o.jsonl"), nice=0)))
    listener = Listener(executor, ros_context, [(topics.ORACLE, String, qos.oracle())])
    pub = listener.publisher(topics.WORLD, qos.world())
    world = random_world(2, 4, seed=1, name="oracle-world")
    for world_id, oracle in (("o:1", False), ("o:2", True), ("o:3", True)):
        pub.publish(String(data=codec.encode_world(
            WorldMessage(world_id, world, "cbba", oracle=oracle))))
        executor.spin_once(timeout_sec=0.05)
    spin_until(executor, lambda: listener.got[topics.ORACLE])
    deadline = time.monotonic() + 0.5
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    answers = [codec.decode_oracle(m.data, worlds={"o:2": world, "o:3": world})
               for m in listener.got[topics.ORACLE]]
    assert [(a.world_id, a.optimal) for a in answers] == [("o:2", True)]
    assert answers[0].cost == pytest.approx(world.allocation_cost(answers[0].routes))
    assert len((tmp_path / "o.jsonl").read_text().splitlines()) == 1


def test_coordinator_records_missing_robots_as_a_failed_world(executor, ros_context, tmp_path):
    (tmp_path / "w.json").write_text(dump_worlds([random_world(2, 3, seed=0, name="nobody")]))
    coordinator, = add(executor, CoordinatorNode(
        context=ros_context, parameter_overrides=overrides(
            worlds_file=str(tmp_path / "w.json"), out=str(tmp_path / "r.jsonl"),
            algorithms="cbba", use_oracle=False, startup_timeout=0.1,
            world_timeout=0.5)))
    spin_until(executor, coordinator.done.done)
    assert coordinator.exit_code == 1
    record, = read_records(tmp_path / "r.jsonl")
    assert not record.converged and "no result from robot(s) [0, 1]" in record.reason


@pytest.mark.parametrize("node_class, table, config", [
    (RobotNode, params.ROBOT, "robot.yaml"),
    (CoordinatorNode, params.COORDINATOR, "coordinator.yaml"),
    (OracleNode, params.ORACLE, "oracle.yaml"),
])
def test_config_files_hold_the_declared_defaults(ros_context, tmp_path, monkeypatch,
                                                 node_class, table, config):
    monkeypatch.chdir(tmp_path)  # the coordinator opens its default output file
    # the oracle would renice the whole test process: that one parameter is overridden
    changed = {"nice": 0} if node_class is OracleNode else {}
    node = node_class(context=ros_context, parameter_overrides=overrides(**changed))
    try:
        names = set(node.list_parameters([], 0).names) - BUILT_IN
        assert names == {p.name for p in table}
        declared = {}
        for name in names:
            value = node.get_parameter_or(name, Parameter(name, value=[])).value
            declared[name] = value if isinstance(value, (bool, int, float, str)) \
                else list(value)
            assert node.describe_parameter(name).description, f"{name} is undocumented"
        assert declared == {**params.defaults(table), **changed}
    finally:
        node.destroy_node()
    (section,) = yaml.safe_load((CONFIG / config).read_text()).values()
    assert section["ros__parameters"] == params.defaults(table)
