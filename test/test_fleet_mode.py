"""Fleet mode without a ROS graph: wire format, round gate, motion, feeder timeline, event
log, parameters, bag files."""

from __future__ import annotations

import json
import math

import pytest
import yaml

from gaca_ros.wire.codec import CodecError
from gaca_ros.core.online.robot import EVENT_KINDS, OnlineRobot, OnlineSettings
from gaca_ros.core.online.scenario import Task, scenario_from_dict
from gaca_ros.ros.protocol import params, topics
from gaca_ros.wire import fleet as wire
from gaca_ros.ros.protocol.fleet_params import FLEET_ROBOT, fleet_options
from gaca_ros.ros.nodes.task_feeder import timeline
from gaca_ros.ros.protocol.fleet_params import parse_cancels
from gaca_ros.ros.protocol.gate import RoundGate
from gaca_ros.ros.protocol.motion import Body

SCENARIO = {"name": "s", "speed": 1.0,
            "robots": [{"id": 0, "start": [0, 0]}, {"id": 1, "start": [10, 0]}],
            "tasks": [{"id": "a", "position": [1, 1], "release": 0.0},
                      {"id": "b", "position": [9, 1], "release": 0.0},
                      {"id": "c", "position": [5, 5], "release": 3.0}],
            "events": [{"time": 2.0, "kill": 1},
                       {"time": 4.0, "join": {"id": 7, "start": [5, 0]}}]}


def fleet_of(n: int, tasks: list[Task]) -> list[OnlineRobot]:
    robots = [OnlineRobot(i, (float(3 * i), 0.0), settings=OnlineSettings())
              for i in range(n)]
    for robot in robots:
        for task in tasks:
            robot.task_released(task, 0.0)
    return robots


def run_rounds(robots: list[OnlineRobot], rounds: int, *, through_wire: bool) -> list:
    """Synchronous rounds as the in-process fleet runs them, optionally through the wire."""
    for k in range(rounds):
        now = 0.05 * (k + 1)
        states = [robot.tick(now) for robot in robots]
        if through_wire:
            states = [wire.decode_state(wire.encode_state(s)) for s in states]
        for robot in robots:
            robot.receive(states, now)
    return [robot.route() for robot in robots]


TASKS = [Task(f"t{j}", (float(j % 4) * 2.5, float(j // 4) * 3.0)) for j in range(9)]


# ------------------------------------------------------------------ wire format

def test_states_survive_the_wire_and_allocate_as_in_process():
    direct = run_rounds(fleet_of(3, TASKS), 30, through_wire=False)
    wired = run_rounds(fleet_of(3, TASKS), 30, through_wire=True)
    assert wired == direct
    assert sorted(t for route in wired for t in route) == sorted(t.id for t in TASKS)


def test_state_round_trip_keeps_every_field():
    robots = fleet_of(2, TASKS[:3])
    for k in range(4):  # into an epoch, so reports and allocator states are present
        states = [r.tick(0.05 * (k + 1)) for r in robots]
        for r in robots:
            r.receive(states, 0.05 * (k + 1))
    state = robots[0].tick(1.0)
    back = wire.decode_state(wire.encode_state(state))
    assert (back.sender, back.time, back.position, back.route) == \
        (state.sender, state.time, state.position, state.route)
    assert back.epoch == state.epoch and back.effective == state.effective
    assert dict(back.knowledge.tasks) == dict(state.knowledge.tasks)
    assert dict(back.reports) == dict(state.reports)


@pytest.mark.parametrize("mutate, reason", [
    (lambda d: d.update(sender=-1), "schema"),
    (lambda d: d.update(position=[1.0]), "length"),
    (lambda d: d["knowledge"].update(tasks=[{"id": "x", "position": [0, 0]}]), "schema"),
    (lambda d: d.update(extra=1), "schema"),
    (lambda d: d.update(v=2), "version"),
    (lambda d: d.update(kind="state"), "kind"),
])
def test_bad_states_are_refused_with_a_reason(mutate, reason):
    data = json.loads(wire.encode_state(fleet_of(1, TASKS[:2])[0].tick(0.05)))
    mutate(data)
    with pytest.raises(CodecError) as err:
        wire.decode_state(json.dumps(data))
    assert err.value.reason == reason


def test_allocator_lists_must_fit_the_epoch():
    robots = fleet_of(2, TASKS[:3])
    state = None
    for k in range(8):
        states = [r.tick(0.05 * (k + 1)) for r in robots]
        alloc = [s for s in states if s.alloc is not None]
        if alloc:
            state = alloc[0]
            break
        for r in robots:
            r.receive(states, 0.05 * (k + 1))
    assert state is not None
    data = json.loads(wire.encode_state(state))
    data["alloc"]["s"] = data["alloc"]["s"] + [0.0]  # one agent more than the roster
    with pytest.raises(CodecError) as err:
        wire.decode_state(json.dumps(data))
    assert err.value.reason == "length"


def test_tasks_cancels_statuses_and_events_round_trip():
    text = wire.encode_tasks([Task("a", (1.0, 2.0), priority=2.0), Task("b", (3.5, -1.0))])
    assert [(t.id, t.position, t.release, t.priority)
            for t in wire.decode_tasks(text, now=4.0)] == \
        [("a", (1.0, 2.0), 4.0, 2.0), ("b", (3.5, -1.0), 4.0, 1.0)]
    assert wire.decode_cancel(wire.encode_cancel(["a"])) == ["a"]
    status = wire.TaskStatus("a", "assigned", 3, 2, 1.5, 3)
    assert wire.decode_status(wire.encode_status(status)) == status
    for reason in ("quorum", "in_doubt"):  # at most once: a task a partition holds back
        status = wire.TaskStatus("a", "waiting", 3, 2, 1.5, 4, reason=reason)
        assert wire.decode_status(wire.encode_status(status)) == status
    with pytest.raises(CodecError):
        wire.decode_status(wire.encode_status(wire.TaskStatus("a", "waiting", 3, 2, 1.5, 4,
                                                              reason="bored")))
    record = {"time": 1.0, "event": "done", "task": "a", "robot": 3, "position": [1, 2]}
    assert wire.decode_event(wire.encode_event(3, record)) == (3, record)


@pytest.mark.parametrize("kind", EVENT_KINDS)
def test_every_online_event_kind_goes_on_the_wire(kind):
    # an event the schema does not know would stop the robot node that emitted it
    record = {"time": 2.0, "event": kind, "robot": 1}
    assert wire.decode_event(wire.encode_event(1, record)) == (1, record)


@pytest.mark.parametrize("text, reason", [
    ('{"kind": "task", "v": 1, "tasks": []}', "length"),
    ('{"kind": "task", "v": 1, "tasks": [{"id": "a", "position": [1, NaN]}]}', "nan"),
    ('{"kind": "task", "v": 1, "tasks": [{"id": "a"}]}', "schema"),
    ('{"kind": "task", "v": 1, "tasks": [{"id": "a", "position": [0, 0]}, '
     '{"id": "a", "position": [1, 1]}]}', "schema"),
    ('{"kind": "task", "v": 1, "tasks": [{"id": "", "position": [0, 0]}]}', "schema"),
    ('[1, 2]', "json"),
])
def test_bad_tasks_are_refused(text, reason):
    with pytest.raises(CodecError) as err:
        wire.decode_tasks(text, now=0.0)
    assert err.value.reason == reason


def test_metadata_is_accepted_and_ignored_priority_is_the_time_weight():
    text = json.dumps({"kind": "task", "v": 1, "tasks": [
        {"id": "a", "position": [1, 2], "priority": 9, "metadata": {"dock": "A3"}}]})
    assert wire.decode_tasks(text, now=0.0) == [Task("a", (1.0, 2.0), 0.0, priority=9.0)]


# -------------------------------------------------------------------- round gate

def test_gate_delivers_a_round_only_when_every_roster_member_sent_its_step():
    robots = fleet_of(3, TASKS[:4])
    gates = {r.robot_id: RoundGate(round_timeout=10.0) for r in robots}
    now = 0.0
    # run until robot 0 is allocating with a step sent
    for k in range(12):
        now = 0.05 * (k + 1)
        states = [r.tick(now) for r in robots]
        for r in robots:
            gates[r.robot_id].sent(states[r.robot_id], now)
            for s in states:
                if s.sender != r.robot_id:
                    gates[r.robot_id].offer(s, now)
        if all(g.allocating(r) for g, r in zip(gates.values(), robots)):
            break
        for r in robots:
            r.receive(gates[r.robot_id].take(r), now)
    robot, gate = robots[0], gates[0]
    assert gate.allocating(robot) and gate.complete(robot, now)
    # next step: robot 0 has sent, only robot 1 answered, robot 2's state is a step ahead
    robot.receive(gate.take(robot), now)
    mine = robot.tick(now + 0.05)
    gate.sent(mine, now + 0.05)
    assert not gate.complete(robot, now + 0.06)
    assert gate.complete(robot, now + 0.05 + 10.0)  # silent for the round timeout
    # a peer that is heard (it waits for someone itself, and says so) is waited for
    gate.offer(robots[1].announce(now + 9.0), now + 9.0)
    gate.offer(robots[2].announce(now + 9.0), now + 9.0)
    assert not gate.complete(robot, now + 0.05 + 10.0)


def test_gate_holds_a_later_step_back():
    robots = fleet_of(2, TASKS[:4])
    gate = RoundGate(round_timeout=1.0)
    for k in range(12):
        now = 0.05 * (k + 1)
        states = [r.tick(now) for r in robots]
        gate.sent(states[0], now)
        if gate.allocating(robots[0]) and states[1].alloc is not None:
            later = states[1]
            object.__setattr__(later.alloc, "step", gate.step + 1)
            gate.offer(later, now)
            assert gate.take(robots[0]) == []  # held for the next step
            assert gate.inbox == [later]
            return
        for r in robots:
            r.receive(states, now)
    pytest.fail("the fleet never allocated")


# ------------------------------------------------------------------------ motion

def test_body_drives_through_waypoints_reporting_exact_arrivals():
    body = Body(0, (0.0, 0.0), speed=2.0)
    body.follow([(3.0, 4.0), (3.0, 0.0)])
    assert body.advance(2.0) == []
    assert body.position == pytest.approx((2.4, 3.2))
    assert body.advance(1.0) == [(3.0, 4.0)]
    assert body.position == pytest.approx((3.0, 3.0))
    assert body.advance(10.0) == [(3.0, 0.0)]
    assert body.distance == pytest.approx(9.0)
    assert body.advance(1.0) == [] and body.position == (3.0, 0.0)


def test_body_does_not_turn_back_for_a_route_sent_before_its_arrival():
    body = Body(0, (0.0, 0.0), speed=1.0)
    body.follow([(1.0, 0.0), (5.0, 0.0)])
    body.advance(2.0)  # past (1, 0), on its way to (5, 0)
    body.follow([(1.0, 0.0), (5.0, 0.0)])  # the robot had not seen the arrival yet
    assert body.waypoints == [(5.0, 0.0)]
    body.follow([(5.0, 0.0)])
    body.follow([(1.0, 0.0)])  # a new task where it was before: it does go back
    assert body.waypoints == [(1.0, 0.0)]


# ------------------------------------------------------------------------ feeder

def test_feeder_timeline_batches_releases_and_plays_kills_and_joins():
    scenario = scenario_from_dict(SCENARIO)
    entries = timeline(scenario, parse_cancels("b@2.5"))
    assert [(e.time, e.topic) for e in entries] == [
        (0.0, topics.FLEET_TASKS), (2.0, topics.SIM_CONTROL), (2.5, topics.FLEET_CANCEL),
        (3.0, topics.FLEET_TASKS), (4.0, topics.SIM_CONTROL)]
    first = wire.decode_tasks(entries[0].text, now=0.0)
    assert [t.id for t in first] == ["a", "b"]
    assert json.loads(entries[1].text) == {"kill": 1}
    assert json.loads(entries[4].text) == {"join": {"id": 7, "start": [5.0, 0.0]}}


@pytest.mark.parametrize("text", ["a", "a@", "@3", "a@-1", "a@x"])
def test_bad_cancels_are_refused(text):
    with pytest.raises(ValueError, match="TASK@TIME"):
        parse_cancels(text)


# ------------------------------------------------------------------ observation

def test_event_log_keeps_shared_facts_once():
    from gaca_ros.ros.nodes.fleet_observer import EventLog

    log = EventLog()
    log.released("a", (1.0, 1.0), 0.0)
    log.released("a", (1.0, 1.0), 0.5)  # a feeder re-announcement
    epoch = {"time": 1.0, "event": "epoch", "id": 1, "proposer": 1, "cpu": 0.25}
    log.robot(0, {**epoch, "robot": 0})
    log.robot(1, {**epoch, "robot": 1})
    log.robot(3, {**epoch, "time": 1.5, "robot": 3})
    log.robot(0, {"time": 3.0, "event": "robot_lost", "robot": 2, "by": 0})
    log.robot(1, {"time": 3.1, "event": "robot_lost", "robot": 2, "by": 1})
    log.robot(2, {"time": 5.0, "event": "started", "task": "a", "robot": 2})
    log.robot(0, {"time": 9.0, "event": "robot_lost", "robot": 2, "by": 0})  # lost again
    assert not log.settled()
    log.robot(2, {"time": 6.0, "event": "done", "task": "a", "robot": 2})
    kinds = [e["event"] for e in log.ordered()]
    assert kinds == ["released", "epoch", "robot_lost", "started", "done", "robot_lost"]
    assert log.ordered()[1]["cpu"] == 0.75 and "robot" not in log.ordered()[1]
    assert log.ordered()[1]["agreed"] == 1.5
    assert log.settled()


def test_robot_groups_isolate_killed_and_joining_robots():
    from gaca_ros.ros.nodes.fleet_sim import robot_groups

    scenario = scenario_from_dict({**SCENARIO, "robots": [
        {"id": i, "start": [i, 0]} for i in range(5)]})
    assert robot_groups(scenario, 2) == [[0, 2], [1], [3, 4], [7]]
    assert robot_groups(scenario, 1) == [[0], [1], [2], [3], [4], [7]]


# ---------------------------------------------------------------------- parameters

def test_robot_defaults_are_the_online_defaults():
    online = OnlineSettings()
    values = params.defaults(FLEET_ROBOT)
    assert (values["round_time"], values["dropout_timeout"], values["heartbeat"],
            values["discovery_rounds"]) == (online.round_time, online.dropout,
                                            online.heartbeat, online.discovery_rounds)


def test_gaca_fleet_is_signed_unless_told_otherwise(tmp_path):
    """Before: no fleet-mode node had a keystore. Now run_fleet creates one per run for
    every robot the scenario starts or joins (and the feeder's task source) and hands it
    to the robots, the feeder and the observer, unless given one or ``insecure``."""
    import json as json_

    from gaca_ros.ros.runner.fleet_mode import FleetModeConfig, fleet_specs, run_keystore
    from gaca_ros.wire.trust import Keystore

    scenario = scenario_from_dict(SCENARIO)
    keys = Keystore.load(run_keystore(tmp_path, scenario))
    assert keys.directory == (tmp_path / "keys").resolve()
    assert {i for i in keys.keys if i.startswith("robot/")} == {f"robot/{i}" for i in range(8)}
    assert "task_source/0" in keys.keys
    for keystore, expected in ((keys.directory, str(keys.directory)), (None, "")):
        sim, feeder, observer = fleet_specs(tmp_path / "s.json", tmp_path,
                                            FleetModeConfig(keystore=keystore), scenario)
        robot = json_.loads(sim.parameters["robot_parameters"])
        assert robot["keystore"] == feeder.parameters["keystore"] == \
            observer.parameters["keystore"] == expected
    with pytest.raises(ValueError, match="exclude"):
        FleetModeConfig(keystore=keys.directory, insecure=True)


def test_a_node_without_a_keystore_warns_once_at_start():
    from gaca_ros.ros.protocol.rejects import warn_if_insecure
    from gaca_ros.wire.trust import Trust

    lines: list[str] = []
    logger = type("Logger", (), {"warning": lambda self, text: lines.append(text)})()
    node = type("Node", (), {"get_logger": lambda self: logger})()
    warn_if_insecure(Trust(), "task feeder", node=node)
    assert len(lines) == 1 and lines[0].startswith("task feeder: no keystore")
    assert "gaca keystore create" in lines[0]


def test_a_restarted_robot_that_hears_an_epoch_before_it_sends_is_not_silent():
    """Seen in the signed dynamic fleet run (issue 23): a robot process that heard a
    neighbour's epoch before it had sent its first state took that for a silence of
    infinite length, emitted ``silent`` with ``seconds: inf``, and the event's encoding
    raised in the state callback, which killed the process (its peers then lost it)."""
    a, b = OnlineRobot(0, (0.0, 0.0)), OnlineRobot(1, (5.0, 0.0))
    now = 0.0
    for robot in (a, b):
        robot.task_released(Task("t", (2.0, 2.0), 0.0), now)
    while a.spec is None or set(a.spec.roster) != {0, 1}:
        states = a.tick(now), b.tick(now)
        a.receive(states, now)
        b.receive(states, now)
        now += 0.05
        assert now < 20
    fresh = OnlineRobot(1, (5.0, 0.0))  # robot 1's process restarted: it never sent
    fresh.receive([a.tick(now)], now)
    fresh.receive([a.tick(now + 0.05)], now + 0.05)
    assert fresh.spec is not None
    events = fresh.drain_events()
    assert "silent" not in [e["event"] for e in events]
    for event in events:
        wire.encode_event(1, event)


def test_the_exchange_parameter_reaches_every_robot_process(tmp_path):
    from gaca_ros.ros.runner.fleet_mode import FleetModeConfig, fleet_specs

    assert params.defaults(FLEET_ROBOT)["exchange"] is False
    assert fleet_options(False) == {} and fleet_options(True) == {"exchange": True}
    scenario = scenario_from_dict(SCENARIO)
    path = tmp_path / "s.json"
    path.write_text(json.dumps(SCENARIO))
    for exchange in (False, True):
        specs = fleet_specs(path, tmp_path, FleetModeConfig(exchange=exchange), scenario)
        (sim,) = [s for s in specs if "robot_parameters" in s.parameters]
        assert json.loads(sim.parameters["robot_parameters"])["exchange"] is exchange


def test_timeouts_scale_with_the_time_scale():
    from gaca_ros.ros.runner.fleet_mode import FleetModeConfig

    slow, fast = FleetModeConfig(time_scale=1.0).rules, FleetModeConfig(time_scale=20.0).rules
    assert slow.dropout == OnlineSettings().dropout
    assert fast.dropout == pytest.approx(20 * 2.0) and fast.heartbeat < fast.dropout
    with pytest.raises(ValueError):
        FleetModeConfig(time_scale=0.0)


@pytest.mark.parametrize("isolation", ["localhost", "none"])
def test_a_udp_run_is_refused_without_a_namespace_of_its_own(isolation):
    """Cuts and losses act on the namespace's loopback: a partition run elsewhere would
    cut nothing and report a partition that never was."""
    from gaca_ros.ros.runner.fleet_mode import FleetModeConfig

    with pytest.raises(ValueError, match="udp"):
        FleetModeConfig(udp=True, isolation=isolation)
    assert FleetModeConfig(udp=True, isolation="netns").udp


# ---------------------------------------------------------------------------- bags

def test_message_definitions_include_every_dependency():
    pytest.importorskip("rclpy")
    from gaca_ros.ros.runner.bag import message_definition

    text = message_definition("nav_msgs/msg/Path")
    blocks = [line[5:] for line in text.splitlines() if line.startswith("MSG: ")]
    assert blocks == ["std_msgs/msg/Header", "geometry_msgs/msg/PoseStamped",
                      "builtin_interfaces/msg/Time", "geometry_msgs/msg/Pose",
                      "geometry_msgs/msg/Point", "geometry_msgs/msg/Quaternion"]
    assert text.count("=" * 80) == len(blocks)


def test_bag_written_from_serialized_messages_reads_back(tmp_path):
    pytest.importorskip("rclpy")
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from gaca_ros.ros.runner.bag import BagWriter, read_counts, read_messages

    bag = BagWriter(tmp_path / "b")
    bag.add_topic("/robot_0/pose", PoseStamped)
    bag.add_topic("/fleet/tasks", String)
    for k in range(5):
        pose = PoseStamped()
        pose.pose.position.x = float(k)
        bag.write("/robot_0/pose", serialize_message(pose), k * 1_000_000)
    bag.write("/fleet/tasks", serialize_message(String(data="hello")), 10)
    bag.close()
    assert read_counts(tmp_path / "b") == {"/robot_0/pose": 5, "/fleet/tasks": 1}
    xs = [msg.pose.position.x for topic, kind, _, msg in read_messages(tmp_path / "b")
          if topic == "/robot_0/pose"]
    assert xs == [0.0, 1.0, 2.0, 3.0, 4.0]
    meta = yaml.safe_load((tmp_path / "b" / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    assert info["storage_identifier"] == "mcap" and info["message_count"] == 6
    with pytest.raises(FileExistsError):
        BagWriter(tmp_path / "b")  # never over what is there


def test_path_length_of_a_sampled_path():
    from gaca_ros.ros.nodes.fleet_observer import path_length

    assert path_length([(0, 0, 0), (1, 3, 4), (2, 3, 4), (3, 3, 0)]) == pytest.approx(9.0)
    assert math.isclose(path_length([(0, 1, 1)]), 0.0)
