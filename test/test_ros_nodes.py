"""Each node in-process: private rclpy contexts, one executor, the session's DDS isolation."""

from __future__ import annotations

import json
import threading
from collections import Counter
from pathlib import Path
from typing import Callable

import pytest
import yaml

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from nav_msgs.msg import Path as PathMsg  # noqa: E402
from rclpy.exceptions import InvalidParameterValueException  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rcl_interfaces.msg import Log  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from gaca_ros.wire import codec  # noqa: E402
from gaca_ros.wire.codec import WorldMessage  # noqa: E402
from gaca_ros.core.algorithms import ALGORITHMS  # noqa: E402
from gaca_ros.core.generate import hetero_world, random_world  # noqa: E402
from gaca_ros.core.schedule import objective_value  # noqa: E402
from gaca_ros.core.simulator import simulate  # noqa: E402
from gaca_ros.core.world import dump_worlds  # noqa: E402
from gaca_ros.lab.records import read_records  # noqa: E402
from gaca_ros.ros.protocol import params, topics  # noqa: E402
from gaca_ros.ros.nodes import qos  # noqa: E402
from gaca_ros.ros.nodes.coordinator import CoordinatorNode  # noqa: E402
from gaca_ros.ros.nodes.oracle import OracleNode  # noqa: E402
from gaca_ros.ros.nodes import robot as robot_node  # noqa: E402
from gaca_ros.ros import runtime  # noqa: E402
from gaca_ros.ros.nodes.fault_robot import FaultRobotNode  # noqa: E402
from gaca_ros.ros.nodes.fleet_robot import requested_mode  # noqa: E402
from gaca_ros.ros.nodes.robot import RobotNode, make_robots  # noqa: E402
from gaca_ros.wire.trust import (COORDINATOR_IDENTITY, KEYSTORE_ENV, Keystore, Trust,  # noqa: E402
                                 create_keystore)

CONFIG = Path(__file__).resolve().parents[1] / "config"
#: Parameters every rclpy node declares by itself.
BUILT_IN = {"use_sim_time", "start_type_description_service"}


def overrides(**values) -> list[Parameter]:
    return [Parameter(k, value=v) for k, v in values.items()]


@pytest.fixture
def executor(ros_context):
    ex = SingleThreadedExecutor(context=ros_context)
    yield ex
    for node in ex.get_nodes():
        node.destroy_node()
    ex.shutdown()


@pytest.fixture
def spin_until(executor, wait_until) -> Callable[..., None]:
    """Spin the executor until a condition holds (with the session's hang guard)."""
    def spin(done: Callable[[], object], what: str = "the nodes to get there") -> None:
        wait_until(done, step=lambda: executor.spin_once(timeout_sec=0.05), what=what)
    return spin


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


def _run_team(executor, spin_until, ros_context, tmp_path, worlds, algorithm):
    """Three robot nodes, an oracle and a coordinator allocate ``worlds``: the robots and
    the records by (world, label)."""
    (tmp_path / "worlds.json").write_text(dump_worlds(worlds))
    robots = add(executor, *(RobotNode(i, context=ros_context) for i in range(3)))
    add(executor, OracleNode(context=ros_context, parameter_overrides=overrides(
        log_path=str(tmp_path / "oracle.jsonl"), nice=0)))
    coordinator, = add(executor, CoordinatorNode(
        context=ros_context, parameter_overrides=overrides(
            worlds_file=str(tmp_path / "worlds.json"), out=str(tmp_path / "r.jsonl"),
            algorithms=algorithm, summary_path=str(tmp_path / "summary.json"))))
    spin_until(coordinator.done.done)
    assert coordinator.exit_code == 0
    return robots, {(r.world, r.algorithm): r for r in read_records(tmp_path / "r.jsonl")}


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_robots_coordinator_and_oracle_allocate_like_the_simulator(
        executor, spin_until, ros_context, tmp_path, algorithm):
    worlds = [random_world(3, 7, seed=s, name=f"nodes-{s}") for s in range(2)]
    listener = Listener(executor, ros_context, [
        (topics.MARKERS, MarkerArray, qos.latched()),
        *((topics.route_topic(i), PathMsg, qos.latched()) for i in range(3))])
    robots, by_label = _run_team(executor, spin_until, ros_context, tmp_path, worlds,
                                 algorithm)
    assert (tmp_path / "r.csv").exists()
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
    last = worlds[-1]
    routes = by_label[(last.name, ros.algorithm)].routes

    def poses(robot: int) -> list[tuple[float, float]] | None:
        got = listener.got[topics.route_topic(robot)]
        return [(p.pose.position.x, p.pose.position.y) for p in got[-1].poses] if got else None

    # a robot publishes its route after its result: the last world's may still be on its
    # way when the coordinator is done (the first world's paths alone do not say it came)
    spin_until(lambda: listener.got[topics.MARKERS] and all(
        poses(i) == [tuple(last.tasks[t]) for t in routes[i]] for i in range(3)),
        "every robot's path of the last world")
    for robot in robots:
        assert listener.got[topics.route_topic(robot.robot_id)][-1].header.frame_id == \
            topics.FRAME_ID
    markers = listener.got[topics.MARKERS][-1].markers
    assert len([m for m in markers if m.ns == "routes"]) == 3


def test_robots_sharing_a_process_decode_each_state_once(executor, spin_until, ros_context,
                                                         tmp_path, monkeypatch):
    """Issue 22: of three robots on one executor, two take every state each, but the
    process decodes and checks each text once; the allocation is still the simulator's."""
    decoded: Counter[str] = Counter()
    real = codec.decode_state

    def counting(text, **kwargs):
        decoded[text] += 1
        return real(text, **kwargs)

    monkeypatch.setattr(codec, "decode_state", counting)
    world = random_world(3, 7, seed=21, name="decode-once")
    _, by_label = _run_team(executor, spin_until, ros_context, tmp_path, [world], "gaca")
    sim = simulate(world, "gaca")
    ros = by_label[(world.name, "gaca")]
    assert (ros.routes, ros.iterations, ros.converged) == \
        (sim.routes, sim.iterations, sim.converged)
    assert len(decoded) >= 3 * ros.iterations and set(decoded.values()) == {1}


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_robots_allocate_heterogeneous_worlds_like_the_simulator(
        executor, spin_until, ros_context, tmp_path, algorithm):
    worlds = [hetero_world(3, objective, seed=5, index=k, name=f"het-{objective}-{k}")
              for k, objective in enumerate(("distance", "time", "makespan"))]
    _, by_label = _run_team(executor, spin_until, ros_context, tmp_path, worlds, algorithm)
    for world in worlds:
        sim = simulate(world, algorithm)
        ros = next(r for (w, label), r in by_label.items()
                   if w == world.name and label != "milp")
        assert sim.converged and (ros.routes, ros.iterations, ros.converged) == \
            (sim.routes, sim.iterations, sim.converged)
        assert sim.cost == objective_value(world, sim.routes)
        assert ros.cost == pytest.approx(sim.cost, abs=1e-8)  # records keep 9 decimals


def test_robot_drops_bad_messages_counts_them_and_reports_a_lost_peer(executor, spin_until,
                                                                    ros_context):
    world = random_world(3, 6, seed=8, name="lossy")  # robot 2 never comes
    fast = overrides(round_timeout=0.3, dropout_timeout=1.5, resend_period=0.1)
    robots = add(executor, *(RobotNode(i, context=ros_context, parameter_overrides=fast)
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
    spin_until(lambda: all(r.status().phase in ("running", "done") for r in robots),
               "both robots to start")
    for text in bad:
        state_pub.publish(String(data=text))
    spin_until(lambda: len(listener.got[topics.RESULT]) == 2)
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


def test_robots_with_a_keystore_sign_and_take_only_what_the_signer_may_send(
        executor, spin_until, ros_context, tmp_path, monkeypatch):
    """Robot 0 gets the keystore as a parameter, robot 1 from $GACA_KEYSTORE; the world is
    the coordinator's. An unsigned world is ignored; an unsigned state, and one signed by
    robot 1 under robot 0's id, are dropped as unauthenticated by both robots."""
    keystore = create_keystore(tmp_path / "keys", robots=2)
    monkeypatch.setenv(KEYSTORE_ENV, str(keystore))
    robots = add(executor, RobotNode(0, context=ros_context, parameter_overrides=overrides(
        keystore=str(keystore))), RobotNode(1, context=ros_context))
    listener = Listener(executor, ros_context, [(topics.RESULT, String, qos.result())])
    world_pub = listener.publisher(topics.WORLD, qos.world())
    state_pub = listener.publisher(topics.STATE, qos.state(2))
    keys = Keystore.load(keystore)
    coordinator, insider = Trust(keys, COORDINATOR_IDENTITY), Trust(keys, "robot/1")
    world = random_world(2, 6, seed=2, name="signed")
    spin_until(lambda: world_pub.get_subscription_count() >= 2, "the robots to subscribe")
    world_pub.publish(String(data=codec.encode_world(WorldMessage("plain:1", world, "cbba"))))
    msg = WorldMessage("signed:1", world, "cbba")
    world_pub.publish(String(data=coordinator.seal(codec.encode_world(msg))))
    spin_until(lambda: len(listener.got[topics.RESULT]) == 2, "both results")
    results = {}
    for text in (m.data for m in listener.got[topics.RESULT]):
        signer, body = coordinator.open(text)
        result = codec.decode_result(body, worlds={"signed:1": world})
        coordinator.admit(signer, "result", {"robot": result.robot})
        results[result.robot] = result
    sim = simulate(world, "cbba")
    assert [list(results[i].route) for i in range(2)] == sim.routes
    assert all(r.converged and r.iterations == sim.iterations for r in results.values())
    forged = codec.encode_state(codec.StateMessage("signed:1", 1, _cbba_state(world, 0),
                                                   conv=(True,)), n_agents=2, n_tasks=6)
    state_pub.publish(String(data=forged))
    state_pub.publish(String(data=insider.seal(forged)))
    spin_until(lambda: all(r.status().dropped.get("unauthenticated") == 2 for r in robots),
               "both forgeries to be dropped by both robots")


def test_a_robot_takes_a_world_while_its_allocator_is_busy(executor, spin_until,
                                                           ros_context):
    """Allocation runs on the robot's worker thread: while a step is still computing (here
    one that waits to be released), the executor thread goes on taking messages; the world
    is then allocated like the simulator. Before, a long step blocked every callback."""
    robot, = add(executor, RobotNode(0, context=ros_context))
    listener = Listener(executor, ros_context, [(topics.RESULT, String, qos.result())])
    release = threading.Event()
    robot._worker.submit(release.wait)
    world = random_world(1, 5, seed=1, name="solo")
    listener.publisher(topics.WORLD, qos.world()).publish(String(data=codec.encode_world(
        WorldMessage("busy:1", world, "gaca"))))
    spin_until(lambda: robot.status().world == "busy:1", "the world to be taken")
    assert robot.status().phase == "matching" and not listener.got[topics.RESULT]  # not built
    release.set()
    spin_until(lambda: listener.got[topics.RESULT], "the result")
    result = codec.decode_result(listener.got[topics.RESULT][0].data, worlds={"busy:1": world})
    assert result.converged and [list(result.route)] == simulate(world, "gaca").routes


def test_a_robot_publishes_its_public_status_on_diagnostics(executor, spin_until,
                                                            ros_context):
    """Operators (``/diagnostics``) and tests (``status()``) read the same status."""
    robot, = add(executor, RobotNode(0, context=ros_context))
    listener = Listener(executor, ros_context, [(topics.RESULT, String, qos.result()),
                                                (topics.DIAGNOSTICS, DiagnosticArray, 10)])
    assert robot.status().phase == "idle" and robot.status().world is None
    world = random_world(1, 5, seed=1, name="solo")
    listener.publisher(topics.WORLD, qos.world()).publish(String(data=codec.encode_world(
        WorldMessage("status:1", world, "gaca"))))
    spin_until(lambda: listener.got[topics.RESULT], "the result")
    status = robot.status()
    assert (status.phase, status.world, status.robot_id, status.route_tasks) == \
        ("done", "status:1", 0, 5) and status.round >= 1

    def published():
        return [s for a in listener.got[topics.DIAGNOSTICS] for s in a.status
                if s.hardware_id == "robot_0" and any(
                    v.key == "phase" and v.value == "done" for v in s.values)]
    spin_until(published, "robot 0's status on /diagnostics")
    sent = published()[-1]
    assert [(v.key, v.value) for v in sent.values] == robot.status().values()
    assert ("world", "status:1") in robot.status().values() and sent.message == status.message


def test_every_node_publishes_its_public_status_on_diagnostics(executor, spin_until,
                                                               ros_context, tmp_path):
    """Issue 18: not only robots; the coordinator, the oracle and fleet mode's sim, feeder
    and observer say what they are doing where operators look (``/diagnostics``)."""
    from gaca_ros.ros.nodes.fleet_observer import ObserverNode
    from gaca_ros.ros.nodes.fleet_sim import FleetSimNode
    from gaca_ros.ros.nodes.task_feeder import FeederNode

    (tmp_path / "worlds.json").write_text(dump_worlds([random_world(2, 3, seed=1)]))
    scenario = tmp_path / "scenario.json"
    scenario.write_text(json.dumps({"name": "quiet", "robots": [{"id": 0, "start": [0, 0]}],
                                    "tasks": [{"id": "a", "position": [1, 1]}]}))
    listener = Listener(executor, ros_context, [(topics.DIAGNOSTICS, DiagnosticArray, 10)])
    nodes = add(executor,
                CoordinatorNode(context=ros_context, parameter_overrides=overrides(
                    worlds_file=str(tmp_path / "worlds.json"), out=str(tmp_path / "r.jsonl"),
                    startup_timeout=600.0)),
                OracleNode(context=ros_context),
                FleetSimNode(context=ros_context,
                             parameter_overrides=overrides(scenario_file=str(scenario))),
                FeederNode(context=ros_context,
                           parameter_overrides=overrides(scenario_file=str(scenario))),
                ObserverNode(context=ros_context, parameter_overrides=overrides(
                    scenario_file=str(scenario), events_path=str(tmp_path / "events.json"))))
    expected = {"gaca_coordinator": "discovering", "gaca_oracle": "idle",
                "fleet_sim": "waiting", "task_feeder": "waiting", "fleet_observer": "waiting"}
    assert {n.get_name(): n.status().phase for n in nodes} == expected

    def published() -> dict[str, str]:
        return {s.hardware_id: dict((v.key, v.value) for v in s.values)["phase"]
                for a in listener.got[topics.DIAGNOSTICS] for s in a.status}
    spin_until(lambda: expected.items() <= published().items(), "every node's status")
    assert nodes[0].status().world is None and nodes[2].status().world == "quiet"


def test_an_observer_that_matches_late_still_logs_what_the_robots_kept(executor, spin_until,
                                                                      ros_context, tmp_path):
    """CI under load: the observer matched a robot after it had reported a task
    unassignable and done another, and never logged either (it read the kept topics as
    volatile). It reads each topic as its publishers keep it, and places events heard
    before the sim's start once the start is known."""
    from gaca_ros.ros.nodes.fleet_observer import ObserverNode
    from gaca_ros.ros.nodes.fleet_sim import start_message
    from gaca_ros.wire.fleet import TaskStatus, encode_event, encode_status

    scenario = tmp_path / "scenario.json"
    scenario.write_text(json.dumps({"name": "late", "robots": [{"id": 0, "start": [0, 0]}],
                                    "tasks": [{"id": "a", "position": [1, 1]}]}))
    robot = Listener(executor, ros_context, [])
    robot.publisher(topics.FLEET_EVENTS, qos.fleet_events()).publish(String(data=encode_event(
        0, {"time": 7.0, "event": "unassignable", "task": "a", "reason": "no robot has 'x'"})))
    robot.publisher(topics.TASK_STATUS, qos.task_status()).publish(String(data=encode_status(
        TaskStatus("a", "waiting", None, 1, 7.0, 0, reason="quorum"))))
    start = robot.publisher(topics.SIM_START, qos.latched())
    observer, = add(executor, ObserverNode(context=ros_context, parameter_overrides=overrides(
        scenario_file=str(scenario), events_path=str(tmp_path / "events.json"))))
    spin_until(lambda: observer.waiting and observer._early, "the kept event and status")
    start.publish(String(data=start_message(2.0)))
    spin_until(lambda: observer.log.events, "the event placed after the start")
    assert observer.waiting == {("a", "quorum")}
    assert observer.log.events == [{"time": 5.0, "event": "unassignable", "task": "a",
                                    "reason": "no robot has 'x'"}]


def test_robot_ids_run_several_robots_in_one_process(executor, ros_context):
    nodes = make_robots(context=ros_context, parameter_overrides=overrides(robot_ids=[2, 5]))
    add(executor, *nodes)
    assert [(n.get_name(), n.robot_id, n.get_parameter("robot_id").value) for n in nodes] == \
        [("robot_2", 2, 2), ("robot_5", 5, 5)]
    single = make_robots(context=ros_context, parameter_overrides=overrides(robot_id=4))
    add(executor, *single)
    assert [(n.get_name(), n.robot_id) for n in single] == [("robot_4", 4)]


def test_a_robot_process_builds_no_node_but_its_robots(executor, ros_context, monkeypatch,
                                                       tmp_path):
    """Issue 24: a probe node created and destroyed before the robots (to read their ids)
    left robots unheard at start-up. The ids now come from the process's arguments."""
    built = []
    real_init = rclpy.node.Node.__init__

    def recording(self, node_name, *args, **kwargs):
        built.append(node_name)
        real_init(self, node_name, *args, **kwargs)

    monkeypatch.setattr(rclpy.node.Node, "__init__", recording)
    params_file = tmp_path / "robots.params.yaml"
    params_file.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"robot_ids": [3, 6]}},
                                           "/robot_6": {"ros__parameters": {"robot_ids": [9]}}}))
    argv = ["robot", "--ros-args", "-p", "robot_ids:=[1]", "--params-file", str(params_file)]
    add(executor, *make_robots(args=argv, context=ros_context))
    add(executor, *make_robots(args=["robot", "--ros-args", "-p", "robot_id:=8"],
                               context=ros_context))
    assert built == ["robot_3", "robot_6", "robot_8"]
    assert requested_mode(["robot", "--ros-args", "-p", "mode:=fleet", "-p",
                           "robot_ids:=[4, 5]"]) == ("fleet", [4, 5])
    with pytest.raises(ValueError, match="robot_ids must be a list of integers"):
        make_robots(args=["robot", "--ros-args", "-p", "robot_ids:=[a]"], context=ros_context)
    assert built == ["robot_3", "robot_6", "robot_8"]


def test_a_finished_robot_answers_a_laggard_with_its_final_state(executor, spin_until,
                                                                 wait_until, ros_context):
    """Issue 24 (``test_injected_loss_is_recovered_by_resends`` failing under load): a
    robot that missed the deciding round's states and every final state resends its own,
    and a robot that has stopped must answer with its final state (``RoundSync`` does);
    the node used to drop states of a finished world unread, so the laggard waited for
    round timeouts and reported other iterations than the simulator."""
    world = random_world(2, 4, seed=3)
    add(executor, *(RobotNode(i, context=ros_context) for i in range(2)))
    listener = Listener(executor, ros_context, [(topics.STATE, String, qos.state(2)),
                                                (topics.RESULT, String, qos.result())])
    listener.publisher(topics.WORLD, qos.world()).publish(String(data=codec.encode_world(
        WorldMessage("lag:1", world, "gaca"))))
    spin_until(lambda: len(listener.got[topics.RESULT]) == 2, "both robots' results")

    def states():
        return [(m.data, codec.decode_state(m.data, world_id="lag:1", algorithm="gaca",
                                            n_agents=2, n_tasks=4))
                for m in listener.got[topics.STATE]]

    lagging = next(text for text, s in reversed(states()) if s.sender == 1 and not s.final)
    finals = sum(s.final for _, s in states() if s.sender == 0)
    laggard = listener.publisher(topics.STATE, qos.state(2))

    def resend() -> None:  # as the laggard does while stuck (answers are rate-limited)
        laggard.publish(String(data=lagging))
        executor.spin_once(timeout_sec=0.05)

    wait_until(lambda: sum(s.final for _, s in states() if s.sender == 0) > finals,
               step=resend, what="robot 0 to answer the laggard with its final state")


def test_robot_outside_the_world_stays_idle(executor, spin_until, ros_context):
    """The robot must be seen to receive the world and decide to stay idle (its log line on
    ``/rosout``), so the test cannot pass because the world never arrived."""
    robot, = add(executor, RobotNode(7, context=ros_context))
    listener = Listener(executor, ros_context, [(topics.STATE, String, qos.state(4)),
                                                ("/rosout", Log, qos.result())])
    pub = listener.publisher(topics.WORLD, qos.world())
    pub.publish(String(data=codec.encode_world(
        WorldMessage("idle:1", random_world(3, 4, seed=0), "cbba"))))
    spin_until(lambda: any(m.name == "robot_7" and "idle in world idle:1" in m.msg
                           for m in listener.got["/rosout"]), "robot 7's idle decision")
    # the decision is taken in the world callback: nothing was started, nothing published
    assert robot.status().phase == "idle" and listener.got[topics.STATE] == []


def test_oracle_answers_every_request_by_content_and_solves_each_world_once(
        executor, spin_until, ros_context, tmp_path):
    """Requests are answered under the requester's world id; a world solved before (same
    content, also under a later campaign's ids) is answered from memory, which holds
    ``answer_memory`` worlds. A second campaign reusing the world names used to get no
    answer at all (the oracle skipped names it had seen)."""
    oracle, = add(executor, OracleNode(context=ros_context, parameter_overrides=overrides(
        log_path=str(tmp_path / "o.jsonl"), nice=0, answer_memory=1)))
    listener = Listener(executor, ros_context, [(topics.OPTIMUM, String, qos.oracle())])
    pub = listener.publisher(topics.ORACLE_REQUEST, qos.oracle())
    spin_until(lambda: pub.get_subscription_count() >= 1, "the oracle to subscribe")
    world = random_world(2, 4, seed=1, name="oracle-world")
    other = random_world(2, 4, seed=2, name="oracle-world")  # same name, other content
    worlds = {"o:2": world, "o:3": world, "q:1": other, "p:2": world}

    def ask(world_id, asked, oracle_wanted=True):
        pub.publish(String(data=codec.encode_world(
            WorldMessage(world_id, asked, "cbba", oracle=oracle_wanted))))

    def answers():
        return [codec.decode_oracle(m.data, worlds=worlds) for m in listener.got[topics.OPTIMUM]]

    ask("o:1", world, oracle_wanted=False)  # not a request: never answered
    ask("o:2", world)
    ask("o:3", world)  # the same world for another algorithm
    ask("o:3", world)  # a re-delivery
    spin_until(lambda: len(listener.got[topics.OPTIMUM]) >= 2, "two answers")
    assert [(a.world_id, a.optimal) for a in answers()] == [("o:2", True), ("o:3", True)]
    assert oracle.solved == 1
    first = answers()[0]
    assert first.cost == pytest.approx(world.allocation_cost(first.routes))
    ask("q:1", other)  # evicts the first world from a memory of one
    spin_until(lambda: len(listener.got[topics.OPTIMUM]) >= 3, "the other world's answer")
    ask("p:2", world)  # a second campaign with the same world name
    spin_until(lambda: len(listener.got[topics.OPTIMUM]) >= 4, "the second campaign's answers")
    got = answers()
    assert [(a.world_id, a.world) for a in got[2:]] == [("q:1", "oracle-world"),
                                                        ("p:2", "oracle-world")]
    assert got[2].cost == pytest.approx(other.allocation_cost(got[2].routes))
    assert got[3].cost == pytest.approx(first.cost) and oracle.solved == 3
    assert len(got) == 4  # the re-delivered o:3 was not answered twice
    log = [json.loads(line) for line in (tmp_path / "o.jsonl").read_text().splitlines()]
    assert [entry["world_id"] for entry in log] == ["o:2", "o:3", "q:1", "p:2"]


def test_coordinator_records_missing_robots_as_a_failed_world(executor, spin_until, ros_context,
                                                             tmp_path):
    (tmp_path / "w.json").write_text(dump_worlds([random_world(2, 3, seed=0, name="nobody")]))
    coordinator, = add(executor, CoordinatorNode(
        context=ros_context, parameter_overrides=overrides(
            worlds_file=str(tmp_path / "w.json"), out=str(tmp_path / "r.jsonl"),
            algorithms="cbba", use_oracle=False, startup_timeout=0.1,
            world_timeout=0.5)))
    spin_until(coordinator.done.done)
    assert coordinator.exit_code == 1
    record, = read_records(tmp_path / "r.jsonl")
    assert not record.converged and "no result from robot(s) [0, 1]" in record.reason


def test_coordinator_names_a_robot_whose_node_is_listed_but_never_heard(
        executor, spin_until, ros_context, tmp_path):
    """Issue 24: a robot process that starts and is never heard (seen: its node listed,
    its state endpoints never) is named when the start timeout passes; the coordinator
    used to count it by its node name and warn that it started "without " nobody."""
    (tmp_path / "w.json").write_text(dump_worlds([random_world(2, 3, seed=0, name="half")]))
    listener = Listener(executor, ros_context, [("/rosout", Log, qos.result())])
    add(executor, RobotNode(0, context=ros_context), rclpy.create_node(
        topics.robot_node_name(1), context=ros_context))  # listed, no state endpoints
    add(executor, CoordinatorNode(context=ros_context, parameter_overrides=overrides(
        worlds_file=str(tmp_path / "w.json"), out=str(tmp_path / "r.jsonl"),
        algorithms="cbba", use_oracle=False, startup_timeout=1.0, world_timeout=0.5)))

    def warnings() -> list[str]:
        return [m.msg for m in listener.got["/rosout"]
                if m.name == topics.COORDINATOR_NODE and "starting without" in m.msg]

    spin_until(warnings, "the coordinator's start-timeout warning")
    assert "1 of 2 robot node(s) (not heard: robot_1)" in warnings()[0]


@pytest.mark.parametrize("node_class, table, configs", [
    (RobotNode, params.ROBOT, ["robot.yaml"]),
    (FaultRobotNode, params.FAULT_ROBOT, ["robot.yaml", "fault_robot.yaml"]),
    (CoordinatorNode, params.COORDINATOR, ["coordinator.yaml"]),
    (OracleNode, params.ORACLE_NODE, ["oracle.yaml"]),
])
def test_nodes_declare_exactly_the_config_files_with_descriptions_and_ranges(
        ros_context, tmp_path, monkeypatch, node_class, table, configs):
    """One parameter source: what a node declares is its ``config/*.yaml``, which is also
    what the launch file hands it; every parameter is described and read-only, every
    number has its range."""
    monkeypatch.chdir(tmp_path)  # the coordinator opens its default output file
    # the oracle would renice the whole test process: that one parameter is overridden
    changed = {"nice": 0} if node_class is OracleNode else {}
    node = node_class(context=ros_context, parameter_overrides=overrides(**changed))
    try:
        names = set(node.list_parameters([], 0).names) - BUILT_IN
        declared = {}
        for name in names:
            value = node.get_parameter_or(name, Parameter(name, value=[])).value
            declared[name] = value if isinstance(value, (bool, int, float, str)) \
                else list(value)
            descriptor = node.describe_parameter(name)
            assert descriptor.description and descriptor.read_only, name
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                assert descriptor.integer_range or descriptor.floating_point_range, name
    finally:
        node.destroy_node()
    in_files = {}
    for config in configs:
        (section,) = yaml.safe_load((CONFIG / config).read_text()).values()
        in_files.update(section["ros__parameters"])
    assert declared == {**in_files, **changed}
    assert params.defaults(table) == in_files


def test_read_only_and_out_of_range_parameters_are_refused(ros_context):
    """``ros2 param set`` says no instead of changing a value the node would ignore, and a
    value outside its range is refused at start-up as at run time."""
    robot = RobotNode(3, context=ros_context)
    try:
        result, = robot.set_parameters([Parameter("round_timeout", value=9.0)])
        assert not result.successful and "read-only" in result.reason
        assert robot.get_parameter("round_timeout").value == 3.0
    finally:
        robot.destroy_node()
    for name, value in (("round_timeout", -1.0), ("fleet_size", 0),
                        ("max_message_bytes", 0)):
        with pytest.raises(InvalidParameterValueException, match="out of range"):
            RobotNode(3, context=ros_context, parameter_overrides=overrides(**{name: value}))
    with pytest.raises(InvalidParameterValueException, match="out of range"):
        FaultRobotNode(3, context=ros_context, parameter_overrides=overrides(inject_loss=1.5))


def test_the_production_robot_carries_no_fault_injection():
    """No fault parameter, no way to kill a process: those live in the fault_robot."""
    assert not {p.name for p in params.ROBOT} & {p.name for p in params.FAULTS}
    assert not {"os", "signal", "kill"} & set(vars(robot_node))
    assert "SIGKILL" not in Path(robot_node.__file__).read_text()
    assert FaultRobotNode.SIMULATES_LOSS and not RobotNode.SIMULATES_LOSS


def test_robot_main_destroys_its_nodes_and_shuts_down_whatever_stops_the_spin(monkeypatch):
    """The Jazzy shutdown idiom: a failure while spinning still destroys every robot node
    and shuts rclpy down (the old ``main`` did so only on Ctrl-C or an external shutdown)."""
    destroyed: list[int] = []
    destroy = RobotNode.destroy_node

    def recording_destroy(node):
        destroyed.append(node.robot_id)
        destroy(node)

    class Failing:
        def add_node(self, node):
            pass

        def spin_once(self, timeout_sec=None):
            raise RuntimeError("the executor broke")

    monkeypatch.setattr(RobotNode, "destroy_node", recording_destroy)
    monkeypatch.setattr(runtime, "make_executor", Failing)
    with pytest.raises(RuntimeError, match="executor broke"):
        robot_node.main(["--ros-args", "-p", "robot_ids:=[4, 6]"])
    assert destroyed == [4, 6] and not rclpy.ok()


def test_a_kill_is_refused_in_a_process_hosting_several_robots(ros_context):
    """``kill_at_round`` SIGKILLs the whole process: with ``robot_ids`` it would take the
    other robots along, so the fault robot refuses it (the fleet gives a killed robot a
    process of its own)."""
    with pytest.raises(ValueError, match="process of its own"):
        make_robots(FaultRobotNode, context=ros_context, parameter_overrides=overrides(
            robot_ids=[1, 2], kill_at_round=3))
    alone, = make_robots(FaultRobotNode, context=ros_context, parameter_overrides=overrides(
        robot_ids=[1], kill_at_round=3))
    try:
        assert alone.faults.settings.kill_at_round == 3
    finally:
        alone.destroy_node()


def test_robots_of_one_process_share_one_world_and_its_memo():
    """Robots sharing a process decode a world message into one World, so GACA's per-world
    memo (candidate tables, commits) is computed once for all of them, as in-process."""
    from gaca_ros.core.algorithms import make_allocator
    from gaca_ros.core.topology import world_adjacency

    text = codec.encode_world(WorldMessage("share:0", random_world(3, 7, seed=5), "gaca"))
    max_bytes = params.defaults(params.ROBOT)["max_message_bytes"]
    first, second = (robot_node._decode_world(text, max_bytes) for _ in range(2))
    assert first.world is second.world
    world = first.world
    agents = [make_allocator("gaca", world, i, adjacency=world_adjacency(world, "full"))
              for i in range(world.n_agents)]
    for agent in agents:
        agent.local_step()
    assert world.__dict__.get("_gaca_memo")  # the tables the three robots share
