"""Fleet mode over ROS: whole simulated fleets as processes in the private namespace.

Two runs are shared by the tests (module fixtures): a static scenario, which must give the
in-process online simulator's allocation, and a dynamic one with a kill, a join, a
cancellation, a signed task from a separate process and an RViz goal pose (refused: the
fleet is signed by default), recorded to a bag.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("rclpy")

from fleet_nodes import signed_fleet_robot  # noqa: E402

from gaca_ros.core.online.scenario import load_scenario  # noqa: E402
from gaca_ros.core.online.sim import run_online  # noqa: E402
from gaca_ros.ros.runner.fleet_report import observed_run, write_fleet_outputs  # noqa: E402
from gaca_ros.ros.runner.fleet_mode import FleetModeConfig, WallTiming, run_fleet  # noqa: E402

slow = pytest.mark.slow


def test_the_sim_start_names_the_robots_it_started_without():
    """Issue 24: a robot process the sim started but never heard is named in the start
    message, which the observer logs (the log ``gaca fleet`` shows) and writes out."""
    from gaca_ros.ros.nodes.fleet_sim import parse_start, parse_unheard, start_message

    text = start_message(12.5, {3, 1})
    assert (parse_start(text), parse_unheard(text)) == (12.5, [1, 3])
    assert parse_unheard(start_message(1.0)) == [] and parse_unheard("not json") == []


def test_the_sim_waits_until_every_robot_hears_every_other_one():
    """Before: the sim started once it had heard every robot (and a fixed margin), but a
    robot that had not yet heard robot 3 proposed an epoch without it, and the first
    epochs ran on a partial roster (seen in CI: two epochs, routes differing locally)."""
    from gaca_ros.ros.protocol.status import deaf_robots

    hears = {0: frozenset({0, 1, 2, 3}), 1: frozenset({0, 1, 2, 3}), 2: frozenset({0, 1, 2})}
    assert deaf_robots([0, 1, 2, 3], hears) == {2: [3], 3: [0, 1, 2, 3]}
    hears = {**hears, 2: frozenset({0, 1, 2, 3}), 3: frozenset({0, 1, 2, 3, 9})}
    assert deaf_robots([0, 1, 2, 3], hears) == {}


def test_fleet_robot_declares_its_table(ros_context):
    from rclpy.parameter import Parameter

    from gaca_ros.ros.protocol import params
    from gaca_ros.ros.protocol.fleet_params import FLEET_ROBOT
    from gaca_ros.ros.nodes.fleet_robot import FleetRobotNode

    with pytest.raises(ValueError, match="fleet_size"):  # at most once needs the quorum
        FleetRobotNode(7, context=ros_context)
    node = FleetRobotNode(7, context=ros_context,
                          parameter_overrides=[Parameter("fleet_size", value=8)])
    try:
        names = {n for n in node.list_parameters([], 0).names
                 if n not in ("use_sim_time", "start_type_description_service")}
        assert names == {p.name for p in FLEET_ROBOT}
        values = {n: node.get_parameter_or(n, Parameter(n, value=[])).value for n in names}
        expected = {**params.defaults(FLEET_ROBOT), "robot_id": 7, "fleet_size": 8}
        assert {n: list(v) if not isinstance(v, (bool, int, float, str)) else v
                for n, v in values.items()} == expected
        assert node.get_namespace() == "/robot_7" and node.robot is None  # no pose yet
        status = node.status()
        assert (status.name, status.robot_id, status.phase, status.world) == \
            ("robot_7", 7, "unlocalised", None)
        assert ("phase", "unlocalised") in status.values()
    finally:
        node.destroy_node()

def test_a_signed_fleet_robot_takes_only_sealed_states_and_signed_tasks(ros_context, tmp_path):
    """Before: fleet mode had no keystore at all, so anyone on the domain could publish
    tasks, cancels or a state under any robot's id. With one the robot drops (counted as
    unauthenticated) unsigned tasks and cancels, goal poses (they carry no seal), states
    without a seal and states sealed by another robot than the one they name, and seals
    its own states with a MAC for every robot on the roster."""
    from geometry_msgs.msg import PoseStamped
    from rclpy.parameter import Parameter
    from std_msgs.msg import String

    from gaca_ros.core.online.robot import OnlineRobot
    from gaca_ros.core.online.scenario import Task
    from gaca_ros.wire import fleet as wire
    from gaca_ros.ros.nodes.fleet_robot import FleetRobotNode, goal_task_id
    from gaca_ros.wire.trust import Trust

    pose = PoseStamped()
    pose.header.frame_id = "map"
    with signed_fleet_robot(ros_context, tmp_path, robots=3) as (keys, node, sent):
        task = wire.encode_tasks([Task("t0", (2.0, 2.0), 0.0)])
        feeder, robot_1 = Trust(keys, "task_source/0"), Trust(keys, "robot/1")
        state = wire.encode_state(OnlineRobot(2, (1.0, 1.0)).tick(0.0))
        for text in (task, robot_1.seal(task)):  # unsigned; signed, but not by a source
            node._on_tasks(String(data=text))
        node._on_cancel(String(data=wire.encode_cancel(["t0"])))
        node._on_goal(pose)
        node._on_state(String(data=state))  # robot 2's state, unsealed
        node._on_state(String(data=robot_1.seal_to_fleet(state)))  # sealed by robot 1
        assert node.dropped == {"unauthenticated": 6}
        node._on_tasks(String(data=feeder.seal(task)))
        node._on_state(String(data=Trust(keys, "robot/2").seal_to_fleet(state)))
        assert node.dropped == {"unauthenticated": 6}
        assert node.robot.task("t0") is not None  # the signed task was taken
        node._tick(node._now())
        assert sent and all(text.startswith("gaca/mac1 robot/0 1=") for text in sent)
        assert Trust(keys, "robot/2").open(sent[-1])[0] == "robot/0"
        node._echoes.clear()  # an echo older than the echo memory: still no drop
        node._on_state(String(data=sent[-1]))
        assert node.dropped == {"unauthenticated": 6}
    insecure = FleetRobotNode(1, context=ros_context,  # no keystore: goal poses are tasks
                              parameter_overrides=[Parameter("fleet_size", value=3)])
    try:
        insecure._on_pose(pose)
        insecure._on_goal(pose)
        assert insecure.robot.task(goal_task_id(pose)) is not None and not insecure.dropped
    finally:
        insecure.destroy_node()


def test_a_fleet_robot_without_keys_drops_a_flood_under_one_id_and_says_so(ros_context):
    """Before: without a keystore a fleet robot took every forged state a flood sent under
    robot 2's id, spent its time on them and said nothing (the drop counter and the flood
    warning were the experiment robot's only). Now it takes no more states per claimed
    sender than an honest robot sends, counts the rest as ``rate`` drops (its status) and
    says it is flooded."""
    from geometry_msgs.msg import PoseStamped
    from rclpy.parameter import Parameter
    from std_msgs.msg import String

    from gaca_ros.core.online.robot import OnlineRobot
    from gaca_ros.ros.nodes.fleet_robot import FleetRobotNode
    from gaca_ros.wire import fleet as wire

    class Spy:
        def __init__(self, inner: Any) -> None:
            self.inner, self.lines = inner, []

        def warning(self, text: str, **_: Any) -> None:
            self.lines.append(text)

        def __getattr__(self, name: str) -> Any:
            return getattr(self.inner, name)

    node = FleetRobotNode(0, context=ros_context,
                          parameter_overrides=[Parameter("fleet_size", value=3)])
    spy = Spy(node.get_logger())
    node.get_logger = lambda: spy
    try:
        pose = PoseStamped()
        pose.header.frame_id = "map"
        node._on_pose(pose)
        forged = wire.encode_state(OnlineRobot(2, (1.0, 1.0)).tick(0.0))
        for _ in range(1000):
            node._on_state(String(data=forged))
        status = node.status()
        assert status.dropped["rate"] >= 1000 - 3 * 160  # 160 a second are taken
        assert any("flooded" in line for line in spy.lines)
        rounds = node.robot.rounds
        node._tick(node._now())
        assert node.robot.rounds == rounds + 1  # it keeps running
    finally:
        node.destroy_node()


def test_a_sender_budget_takes_an_honest_robot_s_pace_and_refuses_a_flood():
    from gaca_ros.ros.protocol.rejects import SenderBudget

    budget = SenderBudget(per_second=160)
    honest = [budget.admit(1, k * 0.05) for k in range(200)]  # one state a round, 10 s
    assert all(honest)
    flood = [budget.admit(2, 3.0 + k * 1e-4) for k in range(1000)]  # 1000 in 0.1 s
    assert sum(flood) == 160 and budget.admit(2, 4.01)  # the next second takes again
    with pytest.raises(ValueError, match="per_second"):
        SenderBudget(0)


STATIC = {"name": "static", "speed": 1.0,
          "robots": [{"id": i, "start": s} for i, s in enumerate(
              [[0, 0], [12, 0], [6, 10], [0, 12]])],
          "tasks": [{"id": f"t{j}", "position": p, "release": 0.0} for j, p in enumerate(
              [[1, 2], [11, 3], [5, 5], [2, 8], [9, 9], [3, 11], [7, 1], [10, 6],
               [4, 4], [8, 12]])]}

#: Robot 3 starts far from every task, so it holds none when it is killed: a robot killed
#: at a task leaves it in doubt, never done again at most once (docs/delivery.md), and
#: whether robot 1 was still at one at t=5 depended on the machine's load (CI, twice).
DYNAMIC = {"name": "dynamic", "speed": 1.0,
           "robots": [{"id": i, "start": s}
                      for i, s in enumerate([[0, 0], [10, 0], [5, 9], [80, 80]])],
           "tasks": [{"id": "a", "position": [2, 1], "release": 0.0},
                     {"id": "b", "position": [9, 2], "release": 0.0},
                     {"id": "far", "position": [14, 14], "release": 0.0},
                     {"id": "c", "position": [5, 6], "release": 4.0},
                     {"id": "d", "position": [1, 9], "release": 14.0},
                     {"id": "e", "position": [8, 8], "release": 22.0},
                     # after the killed robot's dropout, even with patient margins: the
                     # run lasts until the fleet has dropped it
                     {"id": "f", "position": [6, 3], "release": 45.0}],
           "events": [{"time": 5.0, "kill": 3},
                      {"time": 8.0, "join": {"id": 5, "start": [9, 5]}}]}

#: Publishes one task (task.v1, signed as a task source with the run's keystore, as any
#: client of a signed fleet must) and one RViz goal pose (which a signed fleet refuses)
#: from a process of its own, once the scenario runs and the observer reads both topics
#: (a volatile publisher's first message reaches only readers already matched), each a
#: few times (robots ignore a known id).
INJECTOR = textwrap.dedent("""
    import json, os, sys, time
    import rclpy
    from gaca_ros.wire.trust import Keystore, Trust
    from geometry_msgs.msg import PoseStamped
    from rclpy.node import Node
    from std_msgs.msg import String
    rclpy.init()
    node = Node("operator")
    tasks = node.create_publisher(String, "/fleet/tasks", 10)
    goals = node.create_publisher(PoseStamped, "/goal_pose", 10)
    started = []
    node.create_subscription(String, "/fleet/sim/start", lambda m: started.append(m),
                             rclpy.qos.QoSProfile(depth=1, durability=
                             rclpy.qos.DurabilityPolicy.TRANSIENT_LOCAL))
    def heard_by_observer(publisher, topic):  # and by every subscriber discovered so far
        readers = node.get_subscriptions_info_by_topic(topic)
        return any(r.node_name == "fleet_observer" for r in readers) and \
            publisher.get_subscription_count() >= len(readers)
    deadline = time.monotonic() + 60
    while not (started and heard_by_observer(tasks, "/fleet/tasks")
               and heard_by_observer(goals, "/goal_pose")) and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    goal = PoseStamped()
    goal.header.frame_id = "map"
    goal.header.stamp.sec = 42
    goal.pose.position.x, goal.pose.position.y = 3.0, 3.0
    goal.pose.orientation.w = 1.0
    text = json.dumps({"kind": "task", "v": 1, "tasks": [
        {"id": "from-operator", "position": [6.0, 2.0], "metadata": {"who": "test"}}]})
    text = Trust(Keystore.load(os.environ["GACA_KEYSTORE"]), "task_source/0").seal(text)
    for _ in range(5):
        tasks.publish(String(data=text))
        goals.publish(goal)
        for _ in range(5):
            rclpy.spin_once(node, timeout_sec=0.1)
    node.destroy_node()
    rclpy.shutdown()
""")


def _write(tmp: Path, name: str, data: dict[str, Any]) -> Path:
    path = tmp / f"{name}.json"
    path.write_text(json.dumps(data))
    return path


def _processes_mentioning(text: str) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if text in cmd:
            out.append(int(entry.name))
    return out


class Watch:
    """The run's monitor: notes which modules ran, starts the injector once."""

    def __init__(self, inject: bool) -> None:
        self.inject = inject
        self.injector: subprocess.Popen | None = None
        self.modules: set[str] = set()
        self.robot_pids: dict[str, int] = {}

    def __call__(self, live: Any, directory: Path) -> None:
        for pid in _processes_mentioning(str(directory)):
            try:
                cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if b"-m" in cmd:
                self.modules.add(cmd[cmd.index(b"-m") + 1].decode())
        robots = directory / "robots.json"
        if robots.exists() and not self.robot_pids:
            self.robot_pids = json.loads(robots.read_text())
        info = directory / "fleet.json"
        if self.inject and self.injector is None and info.exists():
            env = {**os.environ, "ROS_DOMAIN_ID": str(json.loads(info.read_text())["domain_id"]),
                   "GACA_KEYSTORE": str(directory / "keys")}
            self.injector = subprocess.Popen([sys.executable, "-c", INJECTOR], env=env)


def _run(tmp: Path, data: dict[str, Any], config: FleetModeConfig, inject: bool = False):
    path = _write(tmp, data["name"], data)
    watch = Watch(inject)
    fleet = run_fleet(path, tmp / "out", config.__class__(**{**config.__dict__,
                                                             "run_dir": tmp / "run"}),
                      monitor=watch)
    if watch.injector is not None:
        watch.injector.wait(timeout=60)
    return load_scenario(path), fleet, watch


#: Generous wall margins for the equality test: on a machine loaded enough to stall a
#: process for a second a round proceeds without it (by design), and then the allocation
#: may rightly differ; this test is about the rules, not about the machine.
PATIENT = WallTiming(dropout=6.0, heartbeat=0.5, round_timeout=4.0)
STATIC_CONFIG = FleetModeConfig(time_scale=10.0, timeout=240, wall=PATIENT)


@pytest.fixture(scope="module")
def static_run(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("static"), STATIC, STATIC_CONFIG)


@pytest.fixture(scope="module")
def dynamic_run(tmp_path_factory):
    config = FleetModeConfig(time_scale=5.0, timeout=300, record=True, robots_per_process=2,
                             cancels=(("far", 1.0),), wall=PATIENT)
    return _run(tmp_path_factory.mktemp("dynamic"), DYNAMIC, config, inject=True)


def _done(events: list[dict[str, Any]]) -> dict[str, list[int]]:
    out: dict[str, list[int]] = {}
    for e in events:
        if e["event"] == "done":
            out.setdefault(e["task"], []).append(e["robot"])
    return out


def _routes(events: list[dict[str, Any]]) -> dict[int, list[str]]:
    out: dict[int, list[str]] = {}
    for e in events:
        if e["event"] == "done":
            out.setdefault(e["robot"], []).append(e["task"])
    return out


@slow
def test_static_scenario_gives_the_online_simulators_allocation(static_run):
    scenario, fleet, _ = static_run
    assert fleet.exit_code == 0
    online = run_online(scenario, "gaca", settings=STATIC_CONFIG.rules)
    ros = observed_run(scenario, fleet.observed, "gaca")
    epochs = [e for e in ros.events if e["event"] in ("epoch", "robot_lost")]
    assert _routes(ros.events) == _routes(online.events), epochs
    ros_distance = sum(b.distance for b in ros.bodies.values())
    online_distance = sum(b.distance for b in online.bodies.values())
    assert ros_distance == pytest.approx(online_distance, rel=1e-6)
    epochs = [e for e in ros.events if e["event"] == "epoch"]
    assert len(epochs) == 1 and epochs[0]["robots"] == [0, 1, 2, 3]


@slow
def test_no_coordinator_or_oracle_runs(static_run):
    _, _, watch = static_run
    assert "gaca_ros.ros.nodes.fleet_robot" in watch.modules  # its own executable
    assert "gaca_ros.ros.nodes.fleet_sim" in watch.modules
    assert not {m for m in watch.modules if "coordinator" in m or "oracle" in m}


@slow
def test_teardown_leaves_no_process(static_run, dynamic_run):
    for _, fleet, watch in (static_run, dynamic_run):
        assert watch.robot_pids and fleet.run_dir is not None
        for pid in watch.robot_pids.values():
            assert not Path(f"/proc/{pid}").exists() or \
                "zombie" in Path(f"/proc/{pid}/status").read_text()
        # every process of the run had its parameter file in the run directory
        assert _processes_mentioning(str(fleet.run_dir)) == []


@slow
def test_kill_join_cancel_and_tasks_from_anyone(dynamic_run, tmp_path):
    scenario, fleet, _ = dynamic_run
    assert fleet.exit_code == 0
    events = fleet.observed["events"]
    done = _done(events)
    expected = {"a", "b", "c", "d", "e", "f", "from-operator"}
    assert set(done) == expected  # 'far' was cancelled; the goal pose was unsigned
    assert all(len(robots) == 1 for robots in done.values())  # nobody did a task twice
    kinds = [e["event"] for e in events]
    assert "cancelled" in kinds and "robot_lost" in kinds and "robot_joined" in kinds
    lost = [e for e in events if e["event"] == "robot_lost"]
    assert {e["robot"] for e in lost} == {3}
    late = [e for e in events if e["event"] == "epoch" and 5 in e["robots"]]
    assert late, "the joining robot never took part in an epoch"
    run, summary = write_fleet_outputs(tmp_path, scenario, fleet.observed, algorithm="gaca",
                                       settings=FleetModeConfig(time_scale=5.0,
                                                                wall=PATIENT).rules,
                                       ros={})
    assert summary["duplicated"] == 0
    assert summary["lost"] == [] and summary["cancelled"] == ["far"]
    assert summary["tasks"] == len(expected) + 1  # the operator's too, 'far', no goal pose
    assert {p.name for p in tmp_path.iterdir()} >= {"events.jsonl", "summary.json",
                                                    "trajectories.png", "timeline.png"}


@slow
def test_bag_reads_back_with_every_fleet_topic(dynamic_run):
    from gaca_ros.ros.runner.bag import read_counts, read_messages
    from gaca_ros.wire.trust import body_of

    scenario, fleet, _ = dynamic_run
    bag = fleet.out / "bag"
    counts = read_counts(bag)
    for robot in (0, 1, 2, 5):
        for name in ("pose", "gaca/route", "gaca/markers"):
            assert counts[f"/robot_{robot}/{name}"] > 0, name
    # the feeder sends what is due again when a subscriber matches: distinct texts count
    control = {m.data for _, _, _, m in read_messages(bag, ["/fleet/sim/control"])}
    assert [json.loads(text) for text in sorted(control)] == [
        {"join": {"id": 5, "start": [9.0, 5.0]}}, {"kill": 3}]
    cancels = {m.data for _, _, _, m in read_messages(bag, ["/fleet/cancel"])}
    assert {body_of(text) for text in cancels} == {'{"kind":"cancel","v":1,"ids":["far"]}'}
    assert all(text.startswith("gaca/sig1 task_source/0 ") for text in cancels)  # signed
    assert counts["/fleet/tasks"] >= 5 + 5  # 5 release batches, 5 operator announcements
    assert counts["/goal_pose"] == 5
    assert counts["/fleet/state"] == fleet.observed["messages"]
    assert counts["/fleet/task_status"] == fleet.observed["statuses"]
    assert counts["/clock"] > 100
    read = list(read_messages(bag, ["/fleet/events"]))
    assert {kind for _, kind, _, _ in read} == {"std_msgs/msg/String"}
    events = [json.loads(m.data) for _, _, _, m in read]
    assert {e["record"]["event"] for e in events} >= {"done", "assigned", "epoch"}
    done = [e["record"]["task"] for e in events if e["record"]["event"] == "done"]
    assert sorted(done) == sorted(_done(fleet.observed["events"]))


@slow
def test_ctrl_c_stops_every_process_of_gaca_fleet(tmp_path):
    import signal
    import time

    scenario = _write(tmp_path, "long", {**DYNAMIC, "name": "long", "events": [],
                                         "tasks": [*DYNAMIC["tasks"],
                                                   {"id": "late", "position": [3, 3],
                                                    "release": 500.0}]})
    logs = tmp_path / "logs"
    gaca = str(Path(sys.executable).with_name("gaca"))
    cli = subprocess.Popen([gaca, "fleet", str(scenario),
                            "--out", str(tmp_path / "out"), "--keep-logs", str(logs),
                            "--time-scale", "5"], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and cli.poll() is None and not (
            (logs / "fleet_sim.log").exists()
            and "starts at ROS time" in (logs / "fleet_sim.log").read_text()):
        time.sleep(0.2)
    assert cli.poll() is None, cli.communicate()
    robots = json.loads((logs / "robots.json").read_text())
    cli.send_signal(signal.SIGINT)
    _, err = cli.communicate(timeout=60)
    assert cli.returncode == 130, err
    assert "interrupted" in err
    assert _processes_mentioning(str(logs)) == []
    assert all(not Path(f"/proc/{pid}").exists() for pid in robots.values())
    assert not (tmp_path / "out" / "summary.json").exists()  # nothing half-written
