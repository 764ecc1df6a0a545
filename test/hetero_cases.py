"""Hand-built heterogeneous worlds where one rule decides the answer (issue 19's Tests).

Each case is a world and its optimum worked out by hand: ``routes`` (or ``value`` when
several route sets tie) and ``unassigned`` with the reason, shared by the evaluator, greedy,
MILP and PyVRP tests.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from gaca_ros.core.world import World, world_from_dict


@dataclass(frozen=True)
class Case:
    world: World
    value: float
    routes: list[list[int]] | None = None
    unassigned: dict[int, str] = field(default_factory=dict)


def _world(name: str, agents: list, tasks: list, objective: str = "distance") -> World:
    return world_from_dict({"name": name, "objective": objective, "agents": agents,
                            "tasks": tasks})


CASES = {
    # task 0 needs a lift only robot 1 has: it does both (9) rather than split (18)
    "only-one-robot-can": Case(_world(
        "only-one-robot-can", [[0, 0], {"position": [10, 0], "capabilities": ["lift"]}],
        [{"position": [1, 0], "requires": ["lift"]}, [9, 0]]), 9.0, [[], [1, 0]]),
    # robot 0 would drive all three (3); capacities 2 and 1 split them as 2 + 1
    "capacity-forces-a-split": Case(_world(
        "capacity-forces-a-split", [{"position": [0, 0], "capacity": 2},
                                    {"position": [20, 0], "capacity": 1}],
        [[1, 0], [2, 0], [3, 0]]), 19.0, [[0, 1], [2]]),
    # task 1's deadline 3 is missed after task 0 (opens at 5): the order flips, length 3
    "window-forces-an-order": Case(_world(
        "window-forces-an-order", [[0, 0]],
        [{"position": [1, 0], "window": [5, None]}, {"position": [2, 0], "window": [0, 3]}]),
        3.0, [[1, 0]]),
    # nobody reaches task 0 (10 away) by its deadline 5
    "deadline-nobody-meets": Case(_world(
        "deadline-nobody-meets", [[0, 0], [0, 1]],
        [{"position": [10, 0], "window": [0, 5]}, [1, 0]]), 1.0, [[1], []],
        {0: "deadline unreachable"}),
    # a lift nobody has
    "no-robot-has-it": Case(_world(
        "no-robot-has-it", [[0, 0]], [{"position": [1, 0], "requires": ["lift"]}, [2, 0]]),
        2.0, [[1]], {0: "no robot has 'lift'"}),
    # time: the fast robot (speed 2) takes the far task (10), the slow one the near (1)
    "faster-robot-takes-far": Case(_world(
        "faster-robot-takes-far", [[0, 0], {"position": [0, 0], "speed": 2.0}],
        [[-1, 0], [20, 0]], "time"), 11.0, [[0], [1]]),
    # makespan: 5-minute tasks spread over both robots (12); distance piles them (3)
    "makespan-spreads-work": Case(_world(
        "makespan-spreads-work", [[0, 0], [0, 0]],
        [{"position": [x, 0], "duration": 5.0} for x in (1, 2, 3)], "makespan"), 12.0),
    "distance-piles-work": Case(_world(
        "distance-piles-work", [[0, 0], [0, 0]],
        [{"position": [x, 0], "duration": 5.0} for x in (1, 2, 3)]), 3.0),
}
