"""Maps in use (issue 20): world and scenario files naming a map, ``gaca maps`` and ``gaca
worlds --map``, the online simulator driving grid paths, the fleet's motion and /map.

The hand-made maps are drawn as text (``test_maps.draw``: '.' free, '#' wall) and written as
map_server files, so the loaders are exercised exactly as a user's files would be.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from test_maps import at, grid_of, write_map

from gaca_ros.cli import main
from gaca_ros.core.maps import (EuclideanCosts, GridCosts, MapError, grid_from_occupancy,
                                map_cost_model, map_png, map_rgb)
from gaca_ros.core.maps.render import COLOURS
from gaca_ros.core.online.legs import Legs
from gaca_ros.core.online.scenario import ScenarioError, load_scenario, scenario_from_dict
from gaca_ros.core.online.sim import hindsight_world, run_online, summarize
from gaca_ros.core.world import (WorldError, costed_world, dump_worlds, load_worlds,
                                 make_world)
from gaca_ros.ros.protocol.motion import Body

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "config" / "maps" / "warehouse.yaml"

#: 1 m cells. A wall (column 3) with a door at the top row; a closed room bottom right.
HALLS = """
.......###
...#......
...#...###
...#...#.#
...#...###
"""


def draw(folder: Path, art: str, resolution: float = 1.0) -> Path:
    """``art`` written as a map_server PGM + YAML in ``folder`` (free 254, wall 0)."""
    rows = [[254 if ch == "." else 0 for ch in line] for line in art.strip().split()]
    return write_map(folder, rows, resolution=resolution)


def world_file(folder: Path, **world) -> Path:
    path = folder / "worlds" / "w.json"
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps([{"name": "w", **world}]))
    return path


def _written(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


# -- world files ------------------------------------------------------------------------

def test_a_world_file_names_its_map_relative_to_itself(tmp_path):
    draw(tmp_path, HALLS)
    path = world_file(tmp_path, map="../m.yaml", agents=[at(0, 2)], tasks=[at(0, 4), at(4, 0)])
    world = load_worlds(path)[0]
    # the task beyond the wall is 2 m away in a straight line, 10 m through the door
    assert world.agent_dist[0].tolist() == pytest.approx([10.0, 2 * math.sqrt(2) + 2])
    assert world.map is not None and Path(world.map.file) == (tmp_path / "m.yaml").resolve()
    assert world.homogeneous  # every task reachable: the paper's code paths, map costs


def test_to_dict_writes_the_matrix_or_the_map_and_both_load_back(tmp_path):
    draw(tmp_path, HALLS)
    world = load_worlds(world_file(tmp_path, map="../m.yaml", inflation_radius=0,
                                   agents=[at(0, 0)], tasks=[at(1, 5), at(2, 1)]))[0]
    plain = world.to_dict()
    assert "map" not in plain and plain["costs"] == [[None if math.isinf(v) else v
                                                      for v in row]
                                                     for row in world.costs.tolist()]
    out = tmp_path / "elsewhere"
    out.mkdir()
    (out / "w.json").write_text(dump_worlds([world], map_base=out))
    by_reference = json.loads((out / "w.json").read_text())[0]
    assert by_reference["map"] == "../m.yaml" and "costs" not in by_reference
    again = load_worlds(out / "w.json")[0]
    assert again.costs.tolist() == world.costs.tolist() and again.map == world.map
    copy = load_worlds(_written(tmp_path / "copy.json", dump_worlds([world])))[0]
    assert copy.costs.tolist() == world.costs.tolist() and copy.map is None


@pytest.mark.parametrize("algorithm", [
    "cbba", "milp", "greedy",
    # main's GACA prices unreachable tasks as any other (it bids inf and never converges);
    # the heterogeneous-allocation branch makes it keep feasibility
    pytest.param("gaca", marks=pytest.mark.xfail(strict=True, reason="GACA on main does not "
                                                 "leave infeasible tasks out yet"))])
def test_an_unreachable_room_leaves_its_task_unassigned_with_the_reason(tmp_path, capsys,
                                                                        algorithm):
    draw(tmp_path, HALLS)
    path = world_file(tmp_path, map="../m.yaml",
                      agents=[at(0, 0), at(3, 5)], tasks=[at(1, 8), at(0, 5), at(3, 1)])
    world = load_worlds(path)[0]
    assert np.isinf(world.agent_dist[:, 0]).all() and not world.homogeneous
    assert main(["solve", str(path), "--algorithm", algorithm]) == 0
    line = json.loads(capsys.readouterr().out)
    assert line["unassigned"] == [0] and line["reasons"] == {"0": "unreachable"}
    assert sorted(t for r in line["routes"] for t in r) == [1, 2]


@pytest.mark.parametrize("fields, refusal", [
    ({"agents": [[3.5, 2.5]]}, r"world 'w': map .*robot 0 \(agents\[0\]\) at \(3.5, 2.5\) "
                               r"lies in a blocked cell \(row 2, column 3: occupied\)"),
    ({"costs": [[1.0], [0.0]]}, "give field 'map' or field 'costs', not both"),
    ({"map": "../none.yaml"}, "none.yaml': cannot read"),
    ({"agents": [[0.5, 0.5, 0.0]], "tasks": [[1.5, 0.5, 0.0]]}, "maps are 2-D"),
])
def test_a_bad_map_world_is_refused_as_a_world_error(tmp_path, fields, refusal, capsys):
    draw(tmp_path, HALLS)
    path = world_file(tmp_path, **{"map": "../m.yaml", "agents": [[0.5, 0.5]],
                                   "tasks": [[1.5, 0.5]], **fields})
    with pytest.raises(WorldError, match=refusal):
        load_worlds(path)
    assert main(["solve", str(path)]) == 2
    assert "error" in capsys.readouterr().err


def test_costed_world_is_make_world_on_straight_lines_and_the_map_on_a_map():
    starts, tasks = [[0.5, 0.5]], [[4.5, 0.5], [1.5, 3.5]]
    plain = costed_world(EuclideanCosts(), starts, tasks, name="e")
    assert plain.costs is None and plain.to_dict() == make_world(starts, tasks,
                                                                 name="e").to_dict()
    walled = costed_world(GridCosts(grid_of(HALLS)), starts, tasks, name="m")
    assert walled.agent_dist[0, 0] == pytest.approx(2 * math.sqrt(2) + 8)
    assert walled.agent_dist[0, 0] > plain.agent_dist[0, 0]


# -- the command line -------------------------------------------------------------------

def test_gaca_worlds_map_places_seeded_reachable_worlds_that_solve(tmp_path, capsys):
    out = tmp_path / "gen" / "w.json"
    out.parent.mkdir()
    args = ["worlds", "--map", str(EXAMPLE), "--inflation-radius", "0.3", "--sizes", "2", "3",
            "-n", "2", "--seed", "4", "-o", str(out)]
    assert main(args) == 0
    text = out.read_text()
    assert main(args[:-1] + [str(tmp_path / "gen" / "again.json")]) == 0
    assert (tmp_path / "gen" / "again.json").read_text() == text  # seeded
    raw = json.loads(text)
    assert [len(w["agents"]) for w in raw] == [2, 2, 3, 3]
    assert all(not Path(w["map"]).is_absolute() and "costs" not in w for w in raw)
    assert all(Path(out.parent, w["map"]).resolve() == EXAMPLE for w in raw)
    worlds = load_worlds(out)
    model = map_cost_model(EXAMPLE, 0.3)
    for world in worlds:
        assert 2 * world.n_agents <= world.n_tasks <= 4 * world.n_agents
        assert np.isfinite(world.costs).all()  # one connected region: all reachable
        cells = {model.grid.cell_of(*p) for p in [*world.agents, *world.tasks]}
        assert len(cells) == world.n_agents + world.n_tasks  # distinct cells
    assert main(["solve", str(out), "--exchange", "--refine"]) == 0
    assert all(json.loads(line)["unassigned"] == []
               for line in capsys.readouterr().out.splitlines())
    assert main(["worlds", "--inflation-radius", "0.3"]) == 2


def test_gaca_maps_prints_the_map_draws_it_and_places_points(tmp_path, capsys):
    path = draw(tmp_path, HALLS)
    png = tmp_path / "halls.png"
    assert main(["maps", str(path), "--png", str(png), "--points", "3", "--seed", "1"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert (info["width"], info["height"], info["resolution"]) == (10, 5, 1.0)
    assert info["cells"] == {"free": 35, "occupied": 15, "unknown": 0}
    # the closed room's single cell is a region of its own
    assert info["regions"] == {"count": 2, "largest": [34, 1]}
    model = GridCosts(grid_of(HALLS))
    assert all(model.regions()[model.nodes(np.array([p]), None, "p")[0]] ==
               model.regions()[model.nodes(np.array([at(0, 0)]), None, "p")[0]]
               for p in info["points"])
    with Image.open(png) as img:
        pixels = np.asarray(img.convert("RGB"))
    assert pixels.shape == (5, 10, 3)
    assert tuple(pixels[0, 7]) == COLOURS["occupied"] and tuple(pixels[0, 0]) == \
        COLOURS["free"]  # top image row = the map's top row
    assert main(["maps", str(path), "--png", str(png)]) == 2  # never overwrites


def test_map_rgb_shades_inflation_and_the_png_is_one_pixel_per_cell():
    model = GridCosts(grid_of("?....\n.....\n..#.."), inflation_radius=1.0)
    rgb = map_rgb(model)
    assert tuple(rgb[0, 0]) == COLOURS["unknown"] and tuple(rgb[2, 2]) == COLOURS["occupied"]
    assert tuple(rgb[1, 2]) == COLOURS["inflated"] and tuple(rgb[0, 4]) == COLOURS["free"]
    assert tuple(map_rgb(model.grid)[1, 2]) == COLOURS["free"]  # the grid alone: no inflation
    assert map_png(model).startswith(b"\x89PNG")


# -- a map received as a nav_msgs/OccupancyGrid ------------------------------------------

def test_a_grid_from_an_occupancy_message_is_the_files_grid():
    model = map_cost_model(EXAMPLE, 0.3)
    grid = model.grid
    received = grid_from_occupancy(grid.width, grid.height, float(np.float32(0.05)),
                                   grid.origin, (0.0, 0.0, 0.0, 1.0), grid.occupancy_values())
    # the float32 resolution would have moved every inflation edge of 0.3 m (6 cells)
    assert received.resolution == 0.05
    assert (GridCosts(received, 0.3).free == model.free).all()
    with pytest.raises(MapError, match="origin is rotated"):
        grid_from_occupancy(2, 1, 1.0, (0, 0), (0, 0, 0.38, 0.92), [0, 0])
    with pytest.raises(MapError, match="3 cells do not fill 2 x 1"):
        grid_from_occupancy(2, 1, 1.0, (0, 0), (0, 0, 0, 1), [0, 0, 0])


# -- driving on the grid ----------------------------------------------------------------

def test_through_keeps_clear_legs_and_replaces_legs_through_a_wall():
    model = GridCosts(grid_of(HALLS))
    clear = [(0.5, 0.5), (2.5, 3.5), (0.5, 4.5)]
    assert model.through(clear) == clear and model.searches == 0  # nothing searched
    route = model.through([(0.5, 0.5), (4.5, 0.5)])
    assert route[0] == (0.5, 0.5) and route[-1] == (4.5, 0.5) and len(route) > 2
    assert all(model.clear(a, b) for a, b in zip(route, route[1:]))
    assert not model.clear((0.5, 0.5), (4.5, 0.5))
    assert model.through([(0.5, 0.5), (8.5, 1.5), (0.5, 1.5)]) == [(0.5, 0.5)]  # the room
    assert EuclideanCosts().through(clear) == clear


def test_legs_on_straight_lines_lead_to_the_goal_itself():
    legs = Legs(EuclideanCosts())
    assert legs.next_point(0, (0.0, 0.0), (3.0, 4.0)) == (3.0, 4.0)
    assert legs.remaining(0, (0.0, 0.0), (3.0, 4.0)) == 5.0


def test_paths_to_one_goal_from_along_an_earlier_path_keep_its_corners():
    model = GridCosts(grid_of(HALLS))
    goal = (4.5, 0.5)
    path = model.path((0.5, 0.5), goal)
    for corner in path[1:-1]:
        assert model.path(corner, goal) == [corner, *path[path.index(corner) + 1:]]


SCENARIO = {"name": "halls", "map": "m.yaml",
            "robots": [{"id": 0, "start": [0.5, 0.5]}, {"id": 1, "start": [9.5, 3.5]}],
            "tasks": [{"id": "a", "position": [4.5, 0.5]},
                      {"id": "b", "position": [1.5, 2.5], "release": 2.0},
                      {"id": "c", "position": [6.5, 3.5], "release": 4.0}]}


def test_online_robots_drive_round_the_wall_and_never_through_it(tmp_path):
    draw(tmp_path, HALLS)
    (tmp_path / "s.json").write_text(json.dumps(SCENARIO))
    scenario = load_scenario(tmp_path / "s.json")
    model = scenario.cost_model()
    for algorithm in ("gaca", "greedy"):
        run = run_online(scenario, algorithm)
        summary = summarize(run)
        assert summary["done"] == 3 and not summary["lost"] and not summary["duplicated"]
        for body in run.bodies.values():
            points = [(x, y) for _, x, y in body.path]
            assert all(model.clear(a, b) for a, b in zip(points, points[1:]))
            assert body.distance == pytest.approx(sum(math.dist(a, b) for a, b in
                                                      zip(points, points[1:])))
        # the driven length is the map's, never the straight line's
        assert summary["distance"]["total"] >= hindsight_world(scenario).allocation_cost(
            [[], []]) + 8.0
    assert hindsight_world(scenario).agent_dist[0, 0] == pytest.approx(8 + 2 * math.sqrt(2))


def test_a_scenario_point_in_a_wall_or_a_costs_matrix_is_refused(tmp_path):
    draw(tmp_path, HALLS)
    bad = {**SCENARIO, "tasks": [{"id": "w", "position": [3.5, 1.5]}]}
    with pytest.raises(ScenarioError, match=r"scenario 'halls': .*task w at \(3.5, 1.5\) lies "
                                            r"in a blocked cell"):
        scenario_from_dict(bad, base_dir=tmp_path)
    joins = {**SCENARIO, "events": [{"time": 1, "join": {"id": 4, "start": [9.5, 1.5]}}]}
    with pytest.raises(ScenarioError, match=r"robot 4 at \(9.5, 1.5\) lies in a blocked"):
        scenario_from_dict(joins, base_dir=tmp_path)
    with pytest.raises(ScenarioError, match="'costs' fits fixed points only"):
        scenario_from_dict({**SCENARIO, "map": None, "costs": [[1]]})
    scenario = scenario_from_dict(SCENARIO, base_dir=tmp_path)
    again = scenario_from_dict(scenario.to_dict(), base_dir="/")
    assert again.map == scenario.map and again.tasks == scenario.tasks


def test_a_body_does_not_turn_back_for_corners_it_passed():
    body = Body(0, (0.0, 0.0), speed=1.0)
    body.follow([(1.0, 0.0), (1.0, 1.0), (3.0, 1.0)])
    body.advance(2.5)  # past both corners
    # a route the robot sent from a pose before the corners (its pose lags the body)
    body.follow([(1.0, 0.0), (1.0, 1.0), (3.0, 1.0)])
    assert body.waypoints == [(3.0, 1.0)]
    body.advance(5.0)
    body.follow([(1.0, 1.0), (0.0, 0.0)])  # back the way it came: a new route
    assert body.waypoints == [(1.0, 1.0), (0.0, 0.0)]


def test_gaca_scenarios_map_places_starts_tasks_and_joins_in_free_space(tmp_path):
    out = tmp_path / "scen"
    hospital = ROOT / "config" / "maps" / "hospital.yaml"
    assert main(["scenarios", "--robots", "3", "-n", "2", "--faulty", "1", "--map",
                 str(hospital), "--inflation-radius", "0.3", "--out", str(out)]) == 0
    files = sorted(out.iterdir())
    assert [f.name for f in files] == ["online-hospital-a3-s0-0000.json",
                                       "online-hospital-a3-s0-0001.json"]
    raw = json.loads(files[0].read_text())
    assert not Path(raw["map"]).is_absolute() and raw["inflation_radius"] == 0.3
    scenario = load_scenario(files[0])  # every point checked in free space on load
    model = map_cost_model(hospital, 0.3)
    assert scenario.joins and scenario.kills
    points = [p for _, p in scenario.robots] + [t.position for t in scenario.tasks] + [
        j.start for j in scenario.joins]
    distances = model.matrices(np.array(points[:1]), np.array(points[1:]))[0]
    assert np.isfinite(distances).all()  # one region: every point reachable
    summary = summarize(run_online(scenario, "gaca"))
    assert summary["done"] == summary["tasks"] and not summary["duplicated"]
    assert main(["scenarios", "--inflation-radius", "0.3", "--robots", "2"]) == 2
