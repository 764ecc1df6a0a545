"""Where a simulated robot drives next: the corners of its path to its goal (pure).

With straight lines the next point is the goal itself, so the online simulator's drive is
the paper's, number for number. On a map it is the next corner of the grid path
(``GridCosts.path``), planned once per goal from where the robot was when the goal was set,
so a robot never crosses a wall and its driven length is its path's. docs/maps.md
"""

from __future__ import annotations

import math

from gaca_ros.core.maps import CostModel

Point = tuple[float, float]


class Legs:
    """Per robot, the remaining corners of the path to its current goal."""

    def __init__(self, costs: CostModel) -> None:
        self.costs = costs
        self._plans: dict[int, tuple[Point, list[Point]]] = {}

    def next_point(self, robot: int, position: Point, goal: Point) -> Point | None:
        """The point to drive to in a straight line (``None``: the goal is unreachable)."""
        corners = self._corners(robot, position, goal)
        return corners[0] if corners else None

    def remaining(self, robot: int, position: Point, goal: Point) -> float:
        """Length still to drive to ``goal`` (``inf`` if unreachable)."""
        corners = self._corners(robot, position, goal)
        if not corners:
            return math.inf
        return math.dist(position, corners[0]) + sum(
            math.dist(a, b) for a, b in zip(corners, corners[1:]))

    def _corners(self, robot: int, position: Point, goal: Point) -> list[Point]:
        plan = self._plans.get(robot)
        if plan is None or plan[0] != goal:
            path = self.costs.path(position, goal)
            plan = self._plans[robot] = (goal, [] if path is None else path[1:])
        corners = plan[1]
        while len(corners) > 1 and corners[0] == position:
            corners.pop(0)  # reached: the next corner is the way on
        return corners
