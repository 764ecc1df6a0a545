"""Refine and exchange in heterogeneous worlds: moves priced by the objective, rules kept."""

from __future__ import annotations

import math

from hetero_cases import CASES
from hypothesis import given, settings
from test_schedule import hetero_worlds

from gaca_ros.core.exchange import propose, resolve
from gaca_ros.core.objective_moves import improve, pair_gain
from gaca_ros.core.refine import refine_route
from gaca_ros.core.schedule import (allocation_key, allocation_problems, greedy_routes,
                                    objective_value, route_score)
from gaca_ros.core.world import world_from_dict


def test_refine_keeps_a_window_order_distance_would_break():
    world = CASES["window-forces-an-order"].world
    assert refine_route(world, 0, [1, 0]) == [1, 0]  # [0, 1] is shorter, misses a deadline
    assert refine_route(world, 0, [0, 1]) == [1, 0]  # an infeasible order is repaired


def test_refine_orders_by_priority_under_the_time_objective():
    world = world_from_dict({"objective": "time", "agents": [[0, 0]],
                             "tasks": [[1, 0], {"position": [-2, 0], "priority": 10}]})
    assert refine_route(world, 0, [0, 1]) == [1, 0]  # the urgent one first: 20 + 5 < 1 + 40


def test_exchange_moves_the_task_to_the_capable_robot_and_spreads_makespan():
    world = CASES["makespan-spreads-work"].world
    routes = ((0, 1, 2), ())
    moves = {0: propose(world, routes, 0, {0, 1}), 1: propose(world, routes, 1, {0, 1})}
    new, accepted = resolve(world, routes, moves, frozenset({0, 1}))
    assert accepted and all(new) and objective_value(world, new) < 18.0
    lift = CASES["only-one-robot-can"].world
    assert pair_gain(lift, 0, [1], 1, [0], [0, 1], []) == -math.inf  # robot 0 has no lift


@settings(max_examples=40, deadline=None)
@given(hetero_worlds())
def test_improve_and_refine_keep_every_rule_and_never_worsen(world):
    start = greedy_routes(world)
    better = improve(world, start)
    assert allocation_problems(world, better) == []
    assert {t for r in better for t in r} >= {t for r in start for t in r}
    assert allocation_key(world, better) <= allocation_key(world, start)
    for agent, route in enumerate(start):
        again = refine_route(world, agent, route)
        assert sorted(again) == sorted(route)
        assert route_score(world, agent, again) <= route_score(world, agent, route)
