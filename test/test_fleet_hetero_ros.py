"""Fleet mode over ROS with a mixed fleet: capabilities, a faster robot, capacity, durations.

One run (through the project's runner: private network namespace, leased domain id) of a
scenario where the rules decide who does what: only robot 2 can lift, nobody present can
do the cold task until a robot with ``cold`` joins, and tasks take time at the spot.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("rclpy")

from gaca_ros.core.online.scenario import Profile, load_scenario  # noqa: E402
from gaca_ros.ros.nodes.fleet_sim import robot_groups  # noqa: E402
from gaca_ros.ros.runner.fleet_mode import FleetModeConfig, WallTiming, run_fleet  # noqa: E402
from gaca_ros.ros.runner.fleet_report import write_fleet_outputs  # noqa: E402

HETERO = {"name": "mixed", "objective": "time",
          "robots": [{"id": 0, "start": [0, 0]}, {"id": 1, "start": [1, 0]},
                     {"id": 2, "start": [10, 0], "speed": 2.0, "capabilities": ["lift"],
                      "capacity": 2}],
          "tasks": [{"id": "a", "position": [2, 2]},
                    {"id": "b", "position": [0, 1], "duration": 6.0},
                    {"id": "lift", "position": [9, 3], "requires": ["lift"], "duration": 1.5},
                    {"id": "lift2", "position": [12, 4], "requires": ["lift"],
                     "release": 3.0},
                    {"id": "cold", "position": [4, 8], "requires": ["cold"],
                     "release": 1.0}],
          # the join comes after 'b' is done: a joiner that has not heard everyone yet
          # proposes a roster without them, which drops what they hold (docs/online.md)
          "events": [{"time": 12.0, "join": {"id": 5, "start": [5, 9],
                                            "capabilities": ["cold"]}}]}

PATIENT = WallTiming(dropout=6.0, heartbeat=0.5, round_timeout=4.0)
CONFIG = FleetModeConfig(time_scale=5.0, timeout=300, record=True, robots_per_process=2,
                         wall=PATIENT)


def test_robots_share_a_process_only_with_their_own_profile(tmp_path):
    path = tmp_path / "mixed.json"
    path.write_text(json.dumps(HETERO))
    scenario = load_scenario(path)
    assert robot_groups(scenario, 2) == [[0, 1], [2], [5]]
    assert scenario.profile(2) == Profile(2.0, frozenset({"lift"}), 2)


def test_a_fleet_robot_takes_its_profile_and_objective_from_parameters(ros_context):
    from rclpy.parameter import Parameter

    from gaca_ros.ros.nodes.fleet_robot import FleetRobotNode

    node = FleetRobotNode(4, context=ros_context, parameter_overrides=[
        Parameter("capabilities", value=["lift"]), Parameter("speed", value=1.5),
        Parameter("capacity", value=3), Parameter("objective", value="time")])
    try:
        assert node.profile == Profile(1.5, frozenset({"lift"}), 3)
        assert node.settings.objective == "time"
    finally:
        node.destroy_node()
    with pytest.raises(ValueError, match="capabilities"):
        FleetRobotNode(5, context=ros_context,
                       parameter_overrides=[Parameter("capabilities", value=[""])])


@pytest.fixture(scope="module")
def mixed_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("mixed")
    path = tmp / "mixed.json"
    path.write_text(json.dumps(HETERO))
    fleet = run_fleet(path, tmp / "out", FleetModeConfig(**{**CONFIG.__dict__,
                                                            "run_dir": tmp / "run"}))
    return load_scenario(path), fleet


@pytest.mark.slow
def test_a_mixed_fleet_over_ros_keeps_every_rule(mixed_run, tmp_path):
    from gaca_ros.ros.runner.bag import read_messages
    from gaca_ros.wire.fleet import decode_status

    scenario, fleet = mixed_run
    assert fleet.exit_code == 0
    events: list[dict[str, Any]] = fleet.observed["events"]
    done: dict[str, list[int]] = {}
    for e in events:
        if e["event"] == "done":
            done.setdefault(e["task"], []).append(e["robot"])
    assert set(done) == {"a", "b", "lift", "lift2", "cold"}
    assert all(len(robots) == 1 for robots in done.values())
    assert done["lift"] == [2] and done["lift2"] == [2] and done["cold"] == [5]
    cold = [e for e in events if e["event"] == "unassignable" and e["task"] == "cold"]
    assert cold and cold[0]["reason"] == "no robot has 'cold'"
    joined = [e["time"] for e in events if e["event"] == "robot_joined"]
    assert joined and cold[0]["time"] < joined[0]
    statuses = [decode_status(m.data) for _, _, _, m in
                read_messages(Path(fleet.out) / "bag", ["/fleet/task_status"])]
    for task, robot, duration in (("lift", 2, 1.5), ("b", done["b"][0], 6.0)):
        (finished,) = [s for s in statuses if s.id == task and s.status == "done"]
        assert finished.robot == robot and finished.finish is not None
        active = [s for s in statuses if s.id == task and s.status == "active"][-1]
        assert active.robot == robot and active.expected_finish >= active.time + duration
        # 'b' is about a metre away: done on arrival would be a second after setting off;
        # the robot worked (and its body held) there for the whole duration
        assert finished.finish >= active.time + duration
    _, summary = write_fleet_outputs(tmp_path, scenario, fleet.observed, algorithm="gaca",
                                     settings=CONFIG.rules, ros={})
    assert summary["capability_violations"] == [] and summary["lost"] == []
    assert summary["duplicated"] == 0 and summary["objective"] == "time"
    assert summary["online"]["capability_violations"] == []
