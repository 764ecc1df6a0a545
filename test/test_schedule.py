"""The schedule/objective evaluator and the greedy insertion that uses it."""

from __future__ import annotations

import dataclasses
import math

import pytest
from hetero_cases import CASES
from hypothesis import given, settings
from hypothesis import strategies as st

from gaca_ros.core.generate import random_world
from gaca_ros.core.schedule import (allocation_key, allocation_problems, greedy_routes,
                                    objective_value, route_problem, unassigned, visits)
from gaca_ros.core.world import world_from_dict


def test_schedule_waits_works_and_finishes():
    world = world_from_dict({"objective": "time", "agents": [{"position": [0, 0],
                                                             "speed": 2.0}],
                             "tasks": [{"position": [4, 0], "window": [5, 20],
                                        "duration": 3, "priority": 2},
                                       {"position": [4, 6], "duration": 1}]})
    first, second = visits(world, 0, [0, 1])
    assert (first.arrival, first.start, first.finish) == (2.0, 5.0, 8.0)
    assert (second.arrival, second.start, second.finish) == (11.0, 11.0, 12.0)
    assert objective_value(world, [[0, 1]]) == 2 * 8.0 + 12.0
    assert world_from_dict({**world.to_dict(), "objective": "makespan"}).objective == \
        "makespan"
    assert objective_value(world_from_dict({**world.to_dict(), "objective": "makespan"}),
                           [[0, 1]]) == 12.0


def test_route_problems_name_the_rule():
    world = world_from_dict({"agents": [{"position": [0, 0], "capacity": 1}, [0, 0]],
                             "tasks": [{"position": [1, 0], "requires": ["lift"]},
                                       {"position": [5, 0], "window": [0, 4]}, [1, 1]],
                             "costs": [[1, 5, 1], [1, 5, None], [0, 4, 1], [4, 0, 4],
                                       [1, 4, 0]]})
    assert "lacks 'lift' for task 0" in route_problem(world, 1, [0])
    assert "capacity 1" in route_problem(world, 0, [1, 2])
    assert "after its deadline 4" in route_problem(world, 1, [1])
    assert "cannot reach task 2" in route_problem(world, 1, [2])
    assert route_problem(world, 0, [2]) is None
    assert allocation_problems(world, [[2], [2]]) == ["task 2 is assigned twice"]


def test_unassigned_reasons():
    world = world_from_dict({"agents": [{"position": [0, 0], "capacity": 1,
                                         "capabilities": ["cold"]}, [50, 0]],
                             "tasks": [{"position": [1, 0], "requires": ["lift"]},
                                       {"position": [1, 0], "requires": ["cold", "lift"]},
                                       {"position": [30, 0], "window": [0, 5]},
                                       {"position": [2, 0], "requires": ["cold"]},
                                       {"position": [3, 0], "requires": ["cold"]},
                                       [4, 0], [49, 0]],
                             "costs": None})
    reasons = unassigned(world, [[3], [6]])
    assert reasons == {0: "no robot has 'lift'", 1: "no robot has 'lift'",
                       2: "deadline unreachable", 4: "capacity", 5: "not placed"}
    split = world_from_dict({"agents": [{"position": [0, 0], "capabilities": ["a"]},
                                        {"position": [0, 0], "capabilities": ["b"]}],
                             "tasks": [{"position": [1, 0], "requires": ["a", "b"]}]})
    assert unassigned(split, [[], []]) == {0: "no robot has all of 'a', 'b'"}
    far = world_from_dict({"agents": [[0, 0]], "tasks": [[1, 0]], "costs": [[None], [0]]})
    assert unassigned(far, [[]]) == {0: "unreachable"}
    tight = world_from_dict({"agents": [[0, 0]], "tasks": [{"position": [1, 0],
                                                            "window": [0, 1]},
                                                           {"position": [-1, 0],
                                                            "window": [0, 1.5]}]})
    assert unassigned(tight, [[1]]) == {0: "deadline unreachable beside other tasks"}
    # an online epoch's full robot (room 0): a matter of capacity, not of the deadline
    full = dataclasses.replace(world_from_dict({"agents": [[0, 0]], "tasks": [[1, 0]]}),
                               capacity=(0,))
    assert unassigned(full, [[]]) == {0: "capacity"}


@pytest.mark.parametrize("name", sorted(CASES))
def test_hand_built_cases_value_their_optimum(name):
    case = CASES[name]
    if case.routes is not None:
        assert allocation_problems(case.world, case.routes) == []
        assert objective_value(case.world, case.routes) == pytest.approx(case.value)
        assert unassigned(case.world, case.routes) == case.unassigned


@pytest.mark.parametrize("name", ["only-one-robot-can", "capacity-forces-a-split",
                                  "window-forces-an-order", "deadline-nobody-meets",
                                  "no-robot-has-it"])
def test_greedy_follows_the_rule_that_decides(name):
    case = CASES[name]
    routes = greedy_routes(case.world)
    assert routes == case.routes
    assert unassigned(case.world, routes) == case.unassigned


def test_distance_objective_is_exactly_allocation_cost():
    for k in range(20):
        world = random_world(4, seed=7, index=k)
        routes = [list(range(i, world.n_tasks, 4)) for i in range(4)]
        assert objective_value(world, routes) == world.allocation_cost(routes)  # same floats
        assert allocation_key(world, routes) == (-world.n_tasks, world.allocation_cost(routes))


@st.composite
def hetero_worlds(draw, max_agents: int = 3, max_tasks: int = 6):
    n_a = draw(st.integers(1, max_agents))
    n_t = draw(st.integers(0, max_tasks))
    coord = st.integers(0, 10)
    caps = st.lists(st.sampled_from(["lift", "cold"]), max_size=2)
    agents = [{"position": [draw(coord), draw(coord)],
               "speed": draw(st.sampled_from([0.5, 1.0, 2.0])),
               "capabilities": draw(caps),
               "capacity": draw(st.one_of(st.none(), st.integers(1, 3)))}
              for _ in range(n_a)]
    tasks = []
    for _ in range(n_t):
        start = draw(st.integers(0, 15))
        end = draw(st.one_of(st.none(), st.integers(start, 40)))
        tasks.append({"position": [draw(coord), draw(coord)], "requires": draw(caps),
                      "duration": draw(st.integers(0, 4)), "window": [start, end],
                      "priority": draw(st.integers(1, 3))})
    objective = draw(st.sampled_from(["distance", "time", "makespan"]))
    return world_from_dict({"name": "h", "objective": objective, "agents": agents,
                            "tasks": tasks})


@settings(max_examples=60, deadline=None)
@given(hetero_worlds())
def test_greedy_routes_are_feasible_and_explained(world):
    routes = greedy_routes(world)
    assert allocation_problems(world, routes) == []
    placed = [t for r in routes for t in r]
    assert len(placed) == len(set(placed))
    reasons = unassigned(world, routes)
    assert sorted(placed + list(reasons)) == list(range(world.n_tasks))
    assert "not placed" not in reasons.values()  # greedy stops only when nothing fits
    value = objective_value(world, routes)
    assert math.isfinite(value)
    assert value == objective_value(world_from_dict(world.to_dict()), routes)
