"""Every allocator on heterogeneous worlds (issue 19): the rule that decides each hand-built
case, GACA's groups and priced actions, and properties on random worlds (feasible routes,
reported cost = the recomputed objective, each task at most once, every left-out task
explained and none left out that would fit)."""

from __future__ import annotations

import numpy as np
import pytest
from hetero_cases import CASES
from hypothesis import given, settings
from test_schedule import hetero_worlds

from gaca_ros.core.gaca.actions import Kind
from gaca_ros.core.gaca.agent import GacaAgent
from gaca_ros.core.gaca.allocation import Groups
from gaca_ros.core.gaca.hetero import grouping_distances
from gaca_ros.core.schedule import allocation_problems, objective_value, unassigned
from gaca_ros.core.world import world_from_dict
from gaca_ros.service import RunSettings, solve_world

LABELS = ["gaca", "gaca+exchange+refine", "cbba", "cbba+exchange+refine", "greedy"]


def _solve(world, label):
    result = solve_world(world, label, RunSettings())
    assert result.converged, result.reason
    return result


def _keeps_every_rule(world, result) -> dict[int, str]:
    """The run's routes are a feasible allocation priced right; its left-out tasks."""
    routes = result.routes
    assert allocation_problems(world, routes) == []
    placed = [t for r in routes for t in r]
    assert len(placed) == len(set(placed))
    assert result.cost == objective_value(world, routes)
    reasons = unassigned(world, routes)
    assert sorted(placed + list(reasons)) == list(range(world.n_tasks))
    assert "not placed" not in reasons.values()  # nothing left out that would fit
    return reasons


@pytest.mark.parametrize("label", LABELS)
@pytest.mark.parametrize("name", sorted(CASES))
def test_every_case_keeps_every_rule_and_lists_what_is_left_out(name, label):
    case = CASES[name]
    result = _solve(case.world, label)
    assert _keeps_every_rule(case.world, result) == case.unassigned


@pytest.mark.parametrize("algorithm", ["gaca", "cbba"])
@pytest.mark.parametrize("name", sorted(CASES))
def test_with_exchange_and_refine_every_case_reaches_its_optimum(name, algorithm):
    case = CASES[name]
    result = _solve(case.world, f"{algorithm}+exchange+refine")
    assert result.cost == pytest.approx(case.value)


@pytest.mark.parametrize("algorithm", ["gaca", "cbba"])
def test_the_rule_decides_the_auction(algorithm):
    def routes(name):
        return _solve(CASES[name].world, algorithm).routes

    assert routes("only-one-robot-can") == [[], [1, 0]]  # only robot 1 lifts
    assert routes("capacity-forces-a-split") == [[0, 1], [2]]  # robot 0 holds 2
    assert routes("window-forces-an-order") == [[1, 0]]  # task 1's deadline first
    assert routes("deadline-nobody-meets") == [[1], []]
    assert routes("distance-piles-work") == [[0, 1, 2], []]
    assert all(routes("makespan-spreads-work"))  # the same tasks, both robots work


def test_the_faster_robot_takes_the_far_task():
    result = _solve(CASES["faster-robot-takes-far"].world, "gaca+exchange+refine")
    assert result.routes == [[0], [1]]


def test_groups_never_link_tasks_no_robot_can_do_together():
    # tasks 0 and 1 are neighbours, but only robot 0 lifts and only robot 1 cools
    world = world_from_dict({"agents": [{"position": [0, 0], "capabilities": ["lift"]},
                                        {"position": [9, 0], "capabilities": ["cold"]}],
                             "tasks": [{"position": [4, 0], "requires": ["lift"]},
                                       {"position": [5, 0], "requires": ["cold"]},
                                       [4, 1], {"position": [5, 1], "window": [0, 0.5]}]})
    dist = grouping_distances(world)
    assert np.isinf(dist[0, 1]) and np.isfinite(dist[0, 2]) and np.isfinite(dist[1, 2])
    assert np.isinf(dist[:, 3]).all()  # nobody reaches task 3 by 0.5: it stays alone
    groups = Groups.of(world)
    assert all({a, b} != {0, 1} for path in groups.paths for a, b in zip(path, path[1:]))
    assert (3,) in groups.paths
    assert _solve(world, "gaca").routes == [[0, 2], [1]]


def test_a_single_task_of_a_group_can_be_claimed():
    # the group (0, 1): robot 0 has no 'x' for task 1, so only task 0 is for it
    world = world_from_dict({"agents": [[0, 0], {"position": [3, 0], "capabilities": ["x"]}],
                             "tasks": [[1, 0], {"position": [2, 0], "requires": ["x"]}]})
    agent = GacaAgent(world, 0)
    claims = {a.block for a in (agent.table.match(0, (t,), -1) for t in (0, 1)) if a}
    assert claims == {(0,)}
    assert agent.table.best_action(0).kind == Kind.SPLIT_CLAIM
    assert _solve(world, "gaca").routes == [[0], [1]]


def test_unreachable_pairs_of_an_explicit_matrix_are_never_grouped():
    costs = [[1, 2, None], [None, 2, 1], [0, 1, None], [1, 0, 1], [None, 1, 0]]
    world = world_from_dict({"agents": [[0, 0], [3, 0]], "tasks": [[1, 0], [2, 0], [3, 1]],
                             "costs": costs})
    result = _solve(world, "gaca+exchange+refine")
    _keeps_every_rule(world, result)
    assert sorted(t for r in result.routes for t in r) == [0, 1, 2]


@pytest.mark.parametrize("label", LABELS)
@settings(max_examples=30, deadline=None)
@given(world=hetero_worlds(max_agents=3, max_tasks=7))
def test_random_worlds_keep_every_rule(label, world):
    _keeps_every_rule(world, _solve(world, label))
