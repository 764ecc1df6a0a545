"""Point-robot motion of the simulated fleet (pure, no rclpy).

A :class:`Body` drives at constant speed through the waypoints of its robot's latest route
(the ``nav_msgs/Path`` without its first pose, which is where the robot was). Arrivals at
waypoints are reported with the exact time and point, because a fleet robot decides that
a task is done from a pose within tolerance, and a fixed-rate pose stream would step over
a point the body only passes through. At a waypoint where ``stops`` says there is work (a
task's duration, a window not yet open) the body holds until its robot's route moves on:
the robot, not the body, decides when the work is done.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

Point = tuple[float, float]


@dataclass
class Body:
    """One simulated robot: where it is, where it goes, how far it drove."""

    robot: int
    position: Point
    speed: float
    waypoints: list[Point] = field(default_factory=list)
    distance: float = 0.0
    reached: Point | None = None  # the last waypoint arrived at (see follow)
    #: Whether the body must hold at a waypoint it reaches (None: never).
    stops: Callable[[Point], bool] | None = field(default=None, repr=False, compare=False)
    holding: Point | None = None  # the waypoint it works at, until the route moves on

    def follow(self, route: Sequence[Point]) -> None:
        """Drive the route's waypoints from now on. A route that still starts at the last
        waypoint reached was sent before the robot saw that arrival: the body does not
        turn back for it. The first route that does not start there forgets it."""
        points = [(float(x), float(y)) for x, y in route]
        if points and points[0] == self.reached:
            points = points[1:]
        else:
            self.reached = None
            self.holding = None  # the robot moved on: the work there is done
        self.waypoints = points

    def advance(self, seconds: float) -> list[Point]:
        """Drive for ``seconds``; the waypoints reached on the way, in order."""
        arrived: list[Point] = []
        budget = seconds * self.speed
        while self.waypoints and budget > 0.0 and self.holding is None:
            goal = self.waypoints[0]
            gap = math.dist(self.position, goal)
            if gap > budget:
                share = budget / gap
                self.position = (self.position[0] + share * (goal[0] - self.position[0]),
                                 self.position[1] + share * (goal[1] - self.position[1]))
                self.distance += budget
                return arrived
            budget -= gap
            self.distance += gap
            self.position = goal
            self.reached = goal
            self.waypoints.pop(0)
            arrived.append(goal)
            if self.stops is not None and self.stops(goal):
                self.holding = goal
        return arrived
