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
from typing import Callable, Iterable, Sequence

from gaca_ros.core.online.scenario import Task

Point = tuple[float, float]
#: Waypoints reached that a stale route may still start with (corners of one leg, at most).
REACHED_KEPT = 64


@dataclass
class Body:
    """One simulated robot: where it is, where it goes, how far it drove."""

    robot: int
    position: Point
    speed: float
    waypoints: list[Point] = field(default_factory=list)
    distance: float = 0.0
    reached: list[Point] = field(default_factory=list)  # waypoints arrived at (see follow)
    #: Whether the body must hold at a waypoint it reaches (None: never).
    stops: Callable[[Point], bool] | None = field(default=None, repr=False, compare=False)
    holding: Point | None = None  # the waypoint it works at, until the route moves on

    def follow(self, route: Sequence[Point]) -> None:
        """Drive the route's waypoints from now on. A route that starts with the last
        waypoints reached, in the order they were reached (a task, or the corners of a map
        path up to it), was sent before the robot saw those arrivals: the body does not
        turn back for them. The first route that does not start so forgets them."""
        points = [(float(x), float(y)) for x, y in route]
        skip = next((k for k in range(min(len(points), len(self.reached)), 0, -1)
                     if points[:k] == self.reached[-k:]), 0)
        if not skip:
            self.reached.clear()
            self.holding = None  # the robot moved on: the work there is done
        self.waypoints = points[skip:]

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
            self.reached = [*self.reached[-REACHED_KEPT + 1:], goal]
            self.waypoints.pop(0)
            arrived.append(goal)
            if self.stops is not None and self.stops(goal):
                self.holding = goal
        return arrived


def holds(tasks: Iterable[Task], now: float, *, waits: bool = False) -> bool:
    """Whether a body reaching the point of ``tasks`` (those there) holds until its robot's
    route moves on: one of them takes time or has not opened, or (``waits``) its robot
    waits at every task for a quorum to vouch for it (delivery at most once). Driving on
    meanwhile, a body passes tasks its robot must come back to, and :meth:`Body.follow`
    takes the robot's next route for one sent before those arrivals: over ROS the bodies
    drove their routes to the end and stopped there, 110 tasks of a 200-task burst undone."""
    return any(waits or t.duration > 0 or t.window[0] > now for t in tasks)
