"""Refine and exchange in heterogeneous worlds: moves priced by the objective, rules kept."""

from __future__ import annotations

import math

import pytest
from hetero_cases import CASES
from hypothesis import given, settings
from test_schedule import hetero_worlds

from gaca_ros.core import objective_moves
from gaca_ros.core.exchange import Move, propose, resolve, saving
from gaca_ros.core.generate import hetero_world
from gaca_ros.core.objective_moves import improve, pair_gain
from gaca_ros.core.refine import refine_route
from gaca_ros.core.schedule import (allocation_key, allocation_problems, greedy_routes,
                                    objective_value, route_score)
from gaca_ros.core.world import world_from_dict
from gaca_ros.service import RunSettings, solve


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


def test_exchange_trades_a_held_task_for_a_better_one_nobody_holds():
    # only robot 0 can lift and it holds one task: it holds the far one, the near one is
    # free; placing it needs room nobody has, the pair's own moves keep the task set, so
    # only a trade (far out, near in) gains, and it keeps the count placed
    world = world_from_dict({"agents": [{"position": [0, 0], "capabilities": ["lift"],
                                         "capacity": 1}, [0, 5]],
                             "tasks": [{"position": [20, 0], "requires": ["lift"]},
                                       {"position": [2, 0], "requires": ["lift"]}, [0, 6]]})
    routes = ((0,), (2,))
    moves = {0: propose(world, routes, 0, {0, 1}), 1: propose(world, routes, 1, {0, 1})}
    new, accepted = resolve(world, routes, moves, frozenset({0, 1}))
    assert accepted and new == ((1,), (2,))
    assert allocation_key(world, new) < allocation_key(world, routes)
    # a trade that brings in a task some route already holds is refused
    bogus = Move(0, 1, (2,), (2,))
    assert saving(world, routes, bogus) is None


def test_a_move_that_only_gains_once_both_routes_are_reordered_is_found(monkeypatch):
    # generated world (seed 0, index 9): where the exchange used to stop, no pair move
    # gains as it stands (refining only the best of them, as it did, stays stuck at 81 %
    # of the optimum); refining the REFINED best finds the MILP's proven optimum 69.1298
    world = hetero_world(3, "distance", seed=0, index=9, name="stuck")
    stuck = [[4, 3, 8, 7, 6, 1, 0], [5], [2]]
    assert objective_value(world, stuck) == pytest.approx(84.98933706653989)
    run = solve(world, "gaca", RunSettings(exchange=True, refine=True))
    assert allocation_problems(world, run.routes) == []
    assert objective_value(world, run.routes) == pytest.approx(69.12981070900489)
    assert objective_value(world, improve(world, stuck)) < 84.98
    monkeypatch.setattr(objective_moves, "REFINED", 1)
    assert improve(world, stuck) == stuck


def _progress(world, routes) -> tuple:
    """What an accepted exchange step lowers: the allocation's key; for makespan, whose key
    is the latest finish alone, the routes' finishes from the latest down (a pair move lowers
    the pair's later finish, or keeps it and lowers the other: ``objective_moves``)."""
    key = allocation_key(world, routes)
    if world.objective != "makespan":
        return key
    return key[0], sorted((route_score(world, a, r) for a, r in enumerate(routes)),
                          reverse=True)


@settings(max_examples=30, deadline=None)
@given(hetero_worlds())
def test_exchange_iterations_keep_every_rule_and_never_worsen(world):
    routes = tuple(tuple(r) for r in greedy_routes(world))
    everyone = frozenset(range(world.n_agents))
    for _ in range(4):
        moves = {a: propose(world, routes, a, everyone) for a in everyone}
        new, accepted = resolve(world, routes, moves, everyone)
        assert allocation_problems(world, new) == []
        assert allocation_key(world, new) <= allocation_key(world, routes)
        if not accepted:
            break
        # a makespan move may shorten only routes that do not end last (hypothesis found
        # two: the latest finish unchanged, once with the summed finishes even longer)
        assert _progress(world, new) < _progress(world, routes)
        routes = new
