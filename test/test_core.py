"""Cross-cutting core properties: purity, topology helpers, refinement, the solve CLI."""

from __future__ import annotations

import ast
import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from gaca_ros.cli import main
from gaca_ros.core.generate import random_world
from gaca_ros.core.refine import refine_route, refine_routes, two_opt
from gaca_ros.core.simulator import simulate
from gaca_ros.core.topology import (adjacency_from_edges, diameter, is_connected,
                                    topology_edges, world_adjacency)
from gaca_ros.core.world import make_world

PACKAGE = Path(__file__).resolve().parents[1] / "gaca_ros"
CORE = PACKAGE / "core"
FORBIDDEN = {"rclpy", "std_msgs", "geometry_msgs", "nav_msgs", "visualization_msgs", "pulp"}
ROS = {"rclpy", "std_msgs", "geometry_msgs", "visualization_msgs", "rcl_interfaces"}


def imported_modules(path: Path) -> list[str]:
    """Every module ``path`` imports, anywhere in it (``from a import b`` gives ``a.b``)."""
    names = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names += [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
    return names


def test_core_never_imports_ros_or_solvers():
    offenders = [f"{path.name}: {n}" for path in CORE.rglob("*.py")
                 for n in imported_modules(path) if n.split(".")[0] in FORBIDDEN]
    assert offenders == []


def test_nothing_below_the_command_line_imports_it():
    """The CLI converts arguments to settings and calls down; nothing calls up into it."""
    offenders = [f"{path.relative_to(PACKAGE)}: {n}" for path in PACKAGE.rglob("*.py")
                 if "cli" not in path.relative_to(PACKAGE).parts
                 for n in imported_modules(path)
                 if n == "gaca_ros.cli" or n.startswith("gaca_ros.cli.")]
    assert offenders == []


def test_the_campaign_and_the_service_layer_need_no_ros():
    modules = ["lab/campaign.py", "service.py", "lab/experiment.py", "lab/records.py", "lab/report.py"]
    offenders = [f"{name}: {n}" for name in modules for n in imported_modules(PACKAGE / name)
                 if n.split(".")[0] in ROS]
    assert offenders == []


def test_named_topologies_and_graph_measures():
    world = random_world(6, 10, seed=1)
    assert diameter(adjacency_from_edges(6, topology_edges("line", world))) == 5
    assert diameter(adjacency_from_edges(6, topology_edges("ring", world))) == 3
    assert diameter(adjacency_from_edges(6, topology_edges("star", world))) == 2
    assert diameter(world_adjacency(world, "full")) == 1
    tiny = adjacency_from_edges(6, topology_edges("range:0.001", world))
    assert not is_connected(tiny)
    with pytest.raises(ValueError, match="disconnected"):
        diameter(tiny)
    with pytest.raises(ValueError, match="unknown topology"):
        topology_edges("mesh", world)
    with pytest.raises(ValueError, match="must be a number"):
        topology_edges("range:far", world)


def test_world_comm_edges_win_over_topology():
    world = make_world([(0, 0), (1, 0), (2, 0)], [(1, 1)], comm=[(0, 1), (1, 2)])
    assert world_adjacency(world, "full") == (frozenset({1}), frozenset({0, 2}),
                                              frozenset({1}))


def test_disconnected_graph_is_reported_not_hung_on():
    world = make_world([(0, 0), (1, 0), (2, 0)], [(1, 1)], comm=[(0, 1)])
    result = simulate(world, "gaca")
    assert not result.converged and "disconnected" in result.reason


def test_refinement_never_worsens_and_keeps_task_sets():
    rng = np.random.default_rng(3)
    for _ in range(100):
        n = int(rng.integers(1, 7))
        world = make_world(rng.uniform(0, 10, (1, 2)), rng.uniform(0, 10, (n, 2)))
        route = [int(t) for t in rng.permutation(n)]
        better = refine_route(world, 0, route)
        assert sorted(better) == sorted(route)
        assert world.route_cost(0, better) <= world.route_cost(0, route) + 1e-9


def test_refinement_fixes_an_obvious_detour():
    world = make_world([(0, 0)], [(3, 0), (1, 0), (2, 0)])
    assert refine_route(world, 0, [0, 1, 2]) == [1, 2, 0]
    best = min(itertools.permutations(range(3)), key=lambda p: world.route_cost(0, p))
    assert world.route_cost(0, refine_route(world, 0, [2, 0, 1])) == pytest.approx(
        world.route_cost(0, best))
    assert refine_routes(world, [[0, 1, 2]]) == [[1, 2, 0]]


def test_refined_simulation_reports_it():
    world = random_world(5, 20, seed=4)
    plain, refined = simulate(world, "gaca"), simulate(world, "gaca", refine=True)
    assert refined.refine and not plain.refine
    assert refined.cost <= plain.cost + 1e-9
    assert [sorted(r) for r in refined.routes] == [sorted(r) for r in plain.routes]


def write_worlds(tmp_path: Path, worlds: list[dict]) -> Path:
    path = tmp_path / "worlds.json"
    path.write_text(json.dumps(worlds))
    return path


def test_solve_prints_the_contract_line(tmp_path, capsys):
    path = write_worlds(tmp_path, [random_world(4, 9, seed=1).to_dict(),
                                   {"name": "empty", "agents": [[0, 0]], "tasks": []}])
    assert main(["solve", str(path), "--algorithm", "gaca", "--refine"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [line["name"] for line in lines] == ["a4-t9-s1-0", "empty"]
    for line in lines:
        assert {"name", "algorithm", "cost", "routes", "iterations", "converged",
                "seconds", "refine"} <= set(line)
        assert line["converged"] and line["refine"]
    world = random_world(4, 9, seed=1)
    assert lines[0]["cost"] == pytest.approx(world.allocation_cost(lines[0]["routes"]))
    assert lines[1]["cost"] == 0 and lines[1]["routes"] == [[]]


@pytest.mark.parametrize("content, message", [
    ("[{\"agents\": [[0, 0]], \"tasks\": [[1, NaN]]}]", "not finite"),
    ("[{\"agents\": [], \"tasks\": []}]", "'agents' must not be empty"),
    ("{oops", "not valid JSON"),
])
def test_solve_rejects_bad_input_with_exit_2_and_no_output(tmp_path, capsys, content,
                                                           message):
    path = tmp_path / "bad.json"
    path.write_text(content)
    assert main(["solve", str(path)]) == 2
    out = capsys.readouterr()
    assert out.out == "" and message in out.err


def test_solve_exit_1_when_a_world_does_not_converge(tmp_path, capsys):
    path = write_worlds(tmp_path, [random_world(8, 30, seed=2).to_dict()])
    assert main(["solve", str(path), "--max-rounds", "1"]) == 1
    line = json.loads(capsys.readouterr().out)
    assert line["converged"] is False and line["cost"] is None and line["reason"]


def test_worlds_cli_writes_generated_worlds(tmp_path):
    out = tmp_path / "w.json"
    assert main(["worlds", "--protocol", "paper", "-n", "2", "--sizes", "5", "-o",
                 str(out)]) == 0
    data = json.loads(out.read_text())
    assert len(data) == 2 and all(len(w["agents"]) == 5 for w in data)


def test_two_opt_uncrosses_an_open_path_and_keeps_its_tasks():
    world = make_world([(0, 0)], [(1, 0), (3, 1), (2, 1), (4, 0)])
    route = [0, 1, 2, 3]  # 1 and 2 are visited in the wrong order, crossing the path
    better = two_opt(world, 0, route)
    assert better == [0, 2, 1, 3] and sorted(better) == route
    assert world.route_cost(0, better) < world.route_cost(0, route)
    assert two_opt(world, 0, better) == better and two_opt(world, 0, [2]) == [2]
