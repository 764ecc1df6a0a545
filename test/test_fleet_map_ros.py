"""Fleet mode on a map over ROS (issue 20): the example warehouse, robots on both sides of
its dividing wall.

The slow run is a whole fleet in the private namespace (as test_fleet_mode_ros.py runs
them): the sim publishes the scenario's map on /map, the robots take it from there, cost
their epochs on it and publish grid routes, and the sim drives them. The fast tests drive
one fleet robot node in-process with the map messages it would receive.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("rclpy")

from gaca_ros.core.maps import GridCosts, map_cost_model  # noqa: E402
from gaca_ros.core.online.scenario import load_scenario  # noqa: E402
from gaca_ros.core.online.sim import run_online  # noqa: E402
from gaca_ros.ros.runner.fleet_mode import FleetModeConfig, WallTiming, run_fleet  # noqa: E402
from gaca_ros.ros.runner.fleet_report import observed_run  # noqa: E402
from test_fleet_mode_ros import _routes  # noqa: E402  (each robot's done tasks in order)

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "config" / "maps" / "warehouse.yaml"
RADIUS = 0.3
#: Generous wall margins (as test_fleet_mode_ros.py's): this test is about the rules.
CONFIG = FleetModeConfig(time_scale=10.0, timeout=240, record=True,
                         wall=WallTiming(dropout=6.0, heartbeat=0.5, round_timeout=4.0))


def map_scenario() -> dict[str, Any]:
    """Three robots and eight tasks, all known at 0, in free space of the example map
    (seed 1: robot 0 and five tasks west of the wall, the rest east, so routes go round
    racks and through doors)."""
    points = map_cost_model(EXAMPLE, RADIUS).free_points(11, seed=1).round(3).tolist()
    return {"name": "warehouse-static", "map": str(EXAMPLE), "inflation_radius": RADIUS,
            "robots": [{"id": i, "start": points[i]} for i in range(3)],
            "tasks": [{"id": f"t{j}", "position": p, "release": 0.0}
                      for j, p in enumerate(points[3:])]}


@pytest.fixture(scope="module")
def map_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("map")
    path = tmp / "warehouse.json"
    path.write_text(json.dumps(map_scenario()))
    fleet = run_fleet(path, tmp / "out", FleetModeConfig(**{**CONFIG.__dict__,
                                                            "run_dir": tmp / "run"}))
    return load_scenario(path), fleet


@pytest.mark.slow
def test_a_map_fleet_does_every_task_once_as_the_online_simulator_does(map_run):
    scenario, fleet = map_run
    assert fleet.exit_code == 0
    done = [e["task"] for e in fleet.observed["events"] if e["event"] == "done"]
    assert sorted(done) == sorted(t.id for t in scenario.tasks)  # each once
    online = run_online(scenario, "gaca", settings=CONFIG.rules)
    ros = observed_run(scenario, fleet.observed, "gaca")
    assert _routes(ros.events) == _routes(online.events)
    ros_distance = sum(b.distance for b in ros.bodies.values())
    online_distance = sum(b.distance for b in online.bodies.values())
    assert ros_distance == pytest.approx(online_distance, rel=0.05)  # the target


@pytest.mark.slow
def test_no_pose_ever_lies_in_a_blocked_cell_or_jumps_a_wall(map_run):
    _, fleet = map_run
    model = map_cost_model(EXAMPLE, RADIUS)
    paths = fleet.observed["paths"]
    assert set(paths) == {"0", "1", "2"}
    assert sum(len(poses) for poses in paths.values()) > 100
    for poses in paths.values():
        points = [(x, y) for _, x, y in poses]
        for a, b in zip(points, points[1:]):
            assert model.clear(a, b), (a, b)  # both ends and the leg between in free cells


@pytest.mark.slow
def test_the_map_and_grid_routes_go_out_on_ros(map_run):
    from gaca_ros.ros.nodes.maps import grid_of
    from gaca_ros.ros.runner.bag import read_messages

    _, fleet = map_run
    model = map_cost_model(EXAMPLE, RADIUS)
    bag = fleet.out / "bag"
    maps = [m for _, _, _, m in read_messages(bag, ["/map"])]
    assert maps and (grid_of(maps[0]).cells == model.grid.cells).all()
    turned = 0
    for robot in range(3):
        routes = [m for _, _, _, m in read_messages(bag, [f"/robot_{robot}/gaca/route"])]
        assert routes
        for msg in routes:
            points = [(p.pose.position.x, p.pose.position.y) for p in msg.poses]
            assert all(model.clear(a, b) for a, b in zip(points, points[1:]))
            turned += len(points) > 2
    assert turned  # routes with corners: round racks and through doors


# -- one robot node in-process ----------------------------------------------------------

def test_a_robot_on_the_map_topic_waits_for_a_map_and_routes_round_walls(ros_context):
    from geometry_msgs.msg import PoseStamped
    from rclpy.parameter import Parameter

    from gaca_ros.core.maps import make_grid
    from gaca_ros.core.online.epoch import StartReport
    from gaca_ros.core.online.scenario import Task
    from gaca_ros.ros.nodes.fleet_robot import FleetRobotNode
    from gaca_ros.ros.nodes.maps import occupancy_msg

    node = FleetRobotNode(0, context=ros_context, parameter_overrides=[
        Parameter("map", value="topic"), Parameter("inflation_radius", value=0.0),
        Parameter("fleet_size", value=1)])  # at most once (the default) needs the fleet's
    try:
        pose = PoseStamped()
        pose.pose.position.x, pose.pose.position.y = 0.5, 0.5
        node._on_pose(pose)
        assert node.robot is None and node.status().phase == "unlocalised"  # no map yet
        wall = np.zeros((4, 5), dtype=int)
        wall[:3, 2] = 100  # a wall up column 2, open in the top row
        rotated = occupancy_msg(make_grid(wall, 1.0), node.get_clock().now().to_msg())
        rotated.info.origin.orientation.z, rotated.info.origin.orientation.w = 0.38, 0.92
        node._on_map(rotated)
        assert node.dropped == {"map": 1} and node.costs is None
        node._on_map(occupancy_msg(make_grid(wall, 1.0), node.get_clock().now().to_msg()))
        assert isinstance(node.costs, GridCosts)
        node._on_pose(pose)
        assert node.robot is not None
        node._input("tasks", [Task("in-wall", (2.5, 0.5)), Task("beyond", (4.5, 0.5))])
        assert node.dropped == {"map": 1, "blocked": 1}  # no robot could ever get there
        assert set(node.robot.announce(node._now()).knowledge.tasks) == {"beyond"}
        here, beyond = [StartReport(0, (0.5, 0.5), (), ())], [Task("beyond", (4.5, 0.5))]
        world = node._epoch_world((1, 0), here, beyond, "distance")
        assert world.agent_dist[0, 0] == pytest.approx(6 + 2 * 2 ** 0.5)  # via the top row
        route = node._drivable([(0.5, 0.5), (4.5, 0.5)])
        assert len(route) > 2 and all(node.costs.clear(a, b) for a, b in zip(route,
                                                                              route[1:]))
        # a new map (the wall taken down) costs the next epoch
        node._on_map(occupancy_msg(make_grid(np.zeros((4, 5), dtype=int), 1.0),
                                   node.get_clock().now().to_msg()))
        assert node._epoch_world((2, 0), here, beyond, "distance").agent_dist[0, 0] == 4.0
        assert node._drivable([(0.5, 0.5), (4.5, 0.5)]) == [(0.5, 0.5), (4.5, 0.5)]
    finally:
        node.destroy_node()


def test_an_occupancy_message_carries_the_files_grid():
    from gaca_ros.ros.nodes.maps import grid_of, occupancy_msg

    from builtin_interfaces.msg import Time

    grid = map_cost_model(EXAMPLE, RADIUS).grid
    msg = occupancy_msg(grid, Time(sec=3))
    assert (msg.info.width, msg.info.height, msg.header.frame_id) == (420, 320, "map")
    assert list(msg.data[:3]) == grid.occupancy_values()[:3]
    back = grid_of(msg)
    assert (back.cells == grid.cells).all() and back.resolution == grid.resolution
    assert back.origin == grid.origin
