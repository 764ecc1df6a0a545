"""``gaca solve`` and ``gaca worlds`` on heterogeneous fleets; PyVRP where it maps."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hetero_cases import CASES

from gaca_ros.cli import main
from gaca_ros.core.generate import hetero_world, protocol_worlds, regenerate_world
from gaca_ros.core.metrics import judge_run
from gaca_ros.core.schedule import allocation_problems, objective_value
from gaca_ros.core.world import dump_worlds, load_worlds
from gaca_ros.oracle.pyvrp_solver import solve_pyvrp


@pytest.fixture
def case_file(tmp_path):
    path = tmp_path / "cases.json"
    path.write_text(dump_worlds([case.world for case in CASES.values()]))
    return path


def _lines(capsys) -> dict[str, dict]:
    return {d["name"]: d for d in map(json.loads, capsys.readouterr().out.splitlines())}


@pytest.mark.parametrize("algorithm", ["milp", "greedy"])
def test_solve_reports_objective_cost_and_unassigned(case_file, capsys, algorithm):
    assert main(["solve", str(case_file), "--algorithm", algorithm]) == 0
    lines = _lines(capsys)
    assert set(lines) == set(CASES)
    for name, case in CASES.items():
        line = lines[name]
        assert line["objective"] == case.world.objective
        assert line["cost"] == pytest.approx(objective_value(case.world, line["routes"]))
        assert line["unassigned"] == sorted(case.unassigned)
        assert line["reasons"] == {str(k): v for k, v in case.unassigned.items()}
        if algorithm == "milp":
            assert line["optimal"] and line["cost"] == pytest.approx(case.value)
    assert lines["deadline-nobody-meets"]["reasons"] == {"0": "deadline unreachable"}


def test_solve_keeps_the_paper_line_and_adds_the_new_fields(tmp_path, capsys):
    world = protocol_worlds("paper", per_size=1, sizes=(5,))[0]
    path = tmp_path / "paper.json"
    path.write_text(dump_worlds([world]))
    assert main(["solve", str(path), "--algorithm", "gaca"]) == 0
    line = json.loads(capsys.readouterr().out)
    assert line["objective"] == "distance" and line["unassigned"] == [] and \
        line["reasons"] == {}
    assert line["cost"] == pytest.approx(world.allocation_cost(line["routes"]), abs=1e-8)


def test_a_decentralized_run_whose_routes_break_a_rule_is_not_converged():
    world = CASES["only-one-robot-can"].world  # robot 0 has no lift for task 0
    verdict = judge_run(world, [[0], [1]], [[0, 1], [0, 1]])
    assert not verdict.converged and verdict.cost is None
    assert "robot 0 lacks 'lift' for task 0" in verdict.reason


@pytest.mark.parametrize("algorithm", ["gaca", "cbba"])
def test_decentralized_allocators_solve_every_case(case_file, capsys, algorithm):
    assert main(["solve", str(case_file), "--algorithm", algorithm, "--exchange",
                 "--refine"]) == 0
    for name, line in _lines(capsys).items():
        world = CASES[name].world
        assert line["converged"] and allocation_problems(world, line["routes"]) == []
        assert line["cost"] == pytest.approx(objective_value(world, line["routes"]))


def test_pyvrp_maps_distance_worlds_and_refuses_the_others(case_file, capsys):
    for name in ("only-one-robot-can", "capacity-forces-a-split", "window-forces-an-order",
                 "deadline-nobody-meets", "no-robot-has-it", "distance-piles-work"):
        case = CASES[name]
        run = solve_pyvrp(case.world, time_limit=0.2)
        assert allocation_problems(case.world, run.routes) == []
        assert run.cost == pytest.approx(case.value)
    assert main(["solve", str(case_file), "--algorithm", "pyvrp"]) == 2
    err = capsys.readouterr()
    assert err.out == "" and "'time' objective does not map onto it" in err.err


def test_hetero_worlds_are_seeded_and_documented(tmp_path, capsys):
    out = tmp_path / "h.json"
    assert main(["worlds", "--protocol", "hetero", "-n", "2", "-o", str(out)]) == 0
    worlds = load_worlds(out)
    assert [w.name for w in worlds][:3] == ["hetero-distance-a3-0000",
                                            "hetero-distance-a3-0001", "hetero-time-a3-0000"]
    assert len(worlds) == 3 * 3 * 2 and {w.n_agents for w in worlds} == {3, 5, 8}
    again = dump_worlds(protocol_worlds("hetero", per_size=2))
    assert out.read_text() == again
    for world in worlds:
        assert 2 * world.n_agents <= world.n_tasks <= 4 * world.n_agents
        assert np.all((0.5 <= world.speed) & (world.speed <= 1.5))
        held = set().union(*world.capabilities)
        assert held == {"lift", "cold"} and not world.homogeneous
        assert np.all((0 <= world.duration) & (world.duration <= 5))
        assert regenerate_world(world.name).to_dict() == world.to_dict()
    # one fleet and task set for all three objectives of an index
    same = [hetero_world(5, objective, index=1).to_dict() for objective in
            ("distance", "time", "makespan")]
    assert same[0]["tasks"] == same[1]["tasks"] == same[2]["tasks"]
