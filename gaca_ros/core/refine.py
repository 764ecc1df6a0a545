"""Route refinement (beyond the paper): each robot reorders its own open path.

After allocation converges a robot may improve the order in which it visits its own
tasks without asking anyone: the task set stays the same, so the allocation stays
conflict-free. Two classic local searches run to a fixed point, start position fixed and
the path open (no return leg):

* 2-opt: reverse a segment of the route;
* or-opt: move a segment of 1-3 tasks elsewhere, possibly reversed.

Moves are accepted only on strict improvement (beyond a tiny tolerance), best move first,
so the result is deterministic and the loop terminates.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from gaca_ros.core.world import World

#: Improvements smaller than this are ignored, so float noise cannot cause cycling.
EPS = 1e-9


def _positions(world: World, agent: int, route: list[int]) -> np.ndarray:
    """Points of the path: the start, then the tasks in order."""
    return np.vstack([world.agents[agent][None, :], world.tasks[route]])


def _dist(points: np.ndarray) -> np.ndarray:
    diff = points[:, None, :] - points[None, :, :]
    return np.sqrt((diff**2).sum(-1))


def _best_two_opt(d: np.ndarray, n: int) -> tuple[float, int, int]:
    """Best reversal of path nodes i..j (1 <= i < j <= n); node 0 is the fixed start."""
    best = (-EPS, 0, 0)
    for i in range(1, n):
        j = np.arange(i + 1, n + 1)
        after = np.where(j < n, d[i, np.minimum(j + 1, n)], 0.0)
        before = np.where(j < n, d[j, np.minimum(j + 1, n)], 0.0)
        gain = d[i - 1, j] + after - d[i - 1, i] - before
        k = int(np.argmin(gain))
        if gain[k] < best[0]:
            best = (float(gain[k]), i, int(j[k]))
    return best


def _best_or_opt(d: np.ndarray, n: int) -> tuple[float, list[int] | None]:
    """Best relocation of a segment of 1-3 nodes (either orientation); a new node order.

    Gains are computed from the edges a move breaks and makes; a missing successor (the
    open end of the path) costs nothing.
    """
    best: tuple[float, list[int] | None] = (-EPS, None)
    order = list(range(n + 1))
    for length in (1, 2, 3):
        for i in range(1, n - length + 2):
            first, last = i, i + length - 1
            nxt = last + 1 if last < n else None
            removed = d[i - 1, first] + (d[last, nxt] - d[i - 1, nxt] if nxt else 0.0)
            rest = order[:i] + order[last + 1:]
            a = np.asarray(rest)
            b = np.asarray(rest[1:] + [-1])
            has_b = b >= 0
            bb = np.where(has_b, b, 0)
            for head, tail in ((first, last), (last, first)):
                added = d[a, head] + np.where(has_b, d[tail, bb] - d[a, bb], 0.0)
                gain = added - removed
                gain[i - 1] = np.inf  # putting it back where it was
                k = int(np.argmin(gain))
                if gain[k] < best[0]:
                    piece = order[first:last + 1]
                    piece = piece if head == first else piece[::-1]
                    best = (float(gain[k]), rest[:k + 1] + piece + rest[k + 1:])
    return best


def refine_route(world: World, agent: int, route: Sequence[int]) -> list[int]:
    """``route`` reordered by 2-opt and or-opt until neither improves it."""
    route = list(route)
    if len(route) < 2:
        return route
    while True:
        d = _dist(_positions(world, agent, route))
        n = len(route)
        gain, i, j = _best_two_opt(d, n)
        if gain < -EPS:
            route[i - 1:j] = route[i - 1:j][::-1]
            continue
        gain, order = _best_or_opt(d, n)
        if order is None:
            return route
        route = [route[k - 1] for k in order[1:]]


def refine_routes(world: World, routes: Sequence[Sequence[int]]) -> list[list[int]]:
    """Every robot refines its own route independently (no communication)."""
    return [refine_route(world, agent, route) for agent, route in enumerate(routes)]
