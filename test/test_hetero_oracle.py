"""The MILP oracle on heterogeneous worlds: the hand-built optima and brute force agree."""

from __future__ import annotations

import pytest
from hetero_cases import CASES
from hypothesis import given, settings
from test_schedule import hetero_worlds

from gaca_ros.core.schedule import allocation_problems, objective_value, unassigned
from gaca_ros.oracle import solve_brute_force, solve_optimal


@pytest.mark.parametrize("name", sorted(CASES))
def test_oracle_finds_the_hand_built_optimum(name):
    case = CASES[name]
    result = solve_optimal(case.world, time_limit=30)
    assert result.optimal and result.formulation == "hetero-time"
    assert result.cost == pytest.approx(case.value)
    if case.routes is not None:
        assert result.routes == case.routes
    assert unassigned(case.world, result.routes) == case.unassigned
    brute = solve_brute_force(case.world)
    assert brute.cost == pytest.approx(case.value)


def test_makespan_spreads_what_distance_piles():
    spread = solve_optimal(CASES["makespan-spreads-work"].world, time_limit=30).routes
    piled = solve_optimal(CASES["distance-piles-work"].world, time_limit=30).routes
    assert all(spread) and sorted(map(len, piled)) == [0, 3]


@settings(max_examples=40, deadline=None)
@given(hetero_worlds(max_agents=2, max_tasks=4))
def test_oracle_equals_brute_force(world):
    exact = solve_optimal(world, time_limit=30)
    brute = solve_brute_force(world)
    assert exact.optimal
    assert allocation_problems(world, exact.routes) == []
    assert sum(map(len, exact.routes)) == sum(map(len, brute.routes))
    assert exact.cost == pytest.approx(brute.cost, rel=1e-6, abs=1e-6)
    assert exact.cost == objective_value(world, exact.routes)


def test_co_located_instant_tasks_form_no_cycle():
    # zero-length arcs between these tasks: start times cannot order them, MTZ rows must
    from gaca_ros.core.world import world_from_dict

    world = world_from_dict({"objective": "time", "agents": [[0, 0], [9, 9]],
                             "tasks": [[5, 5], [5, 5], [5, 5], [1, 0]]})
    result = solve_optimal(world, time_limit=30)
    assert result.optimal and sorted(t for r in result.routes for t in r) == [0, 1, 2, 3]
    assert result.cost == pytest.approx(solve_brute_force(world).cost)
