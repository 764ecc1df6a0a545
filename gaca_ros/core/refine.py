"""Route refinement (beyond the paper): each robot reorders its own open path.

After allocation converges a robot may improve the order in which it visits its own
tasks without asking anyone: the task set stays the same, so the allocation stays
conflict-free. Two classic local searches run to a fixed point, start position fixed and
the path open (no return leg):

* 2-opt: reverse a segment of the route;
* or-opt: move a segment of 1-3 tasks elsewhere, possibly reversed.

Moves are accepted only on strict improvement (beyond a tiny tolerance), best move first,
so the result is deterministic and the loop terminates. :func:`two_opt` alone is also the
oracle's route polish (``oracle.milp``), so both improve open paths the same way.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from gaca_ros.core.objective_moves import refine_scored
from gaca_ros.core.world import World

#: Improvements smaller than this are ignored, so float noise cannot cause cycling.
EPS = 1e-9


def _path_distances(world: World, agent: int, route: Sequence[int]) -> np.ndarray:
    """Distances between the path's points: node 0 is the start, node ``k`` the task
    ``route[k - 1]`` (the world's own distance tables, so every caller sees one number)."""
    idx = np.asarray(route, dtype=np.intp)
    d = np.zeros((len(idx) + 1, len(idx) + 1))
    d[1:, 1:] = world.task_dist[np.ix_(idx, idx)]
    d[0, 1:] = d[1:, 0] = world.agent_dist[agent, idx]
    return d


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


def two_opt(world: World, agent: int, route: Sequence[int]) -> list[int]:
    """``route`` with the best segment reversal applied until none shortens the open path."""
    route = list(route)
    while len(route) >= 2:
        gain, i, j = _best_two_opt(_path_distances(world, agent, route), len(route))
        if gain >= -EPS:
            break
        route[i - 1:j] = route[i - 1:j][::-1]
    return route


def refine_route(world: World, agent: int, route: Sequence[int]) -> list[int]:
    """``route`` reordered by 2-opt and or-opt until neither improves it; in a
    heterogeneous world the moves are priced by its objective, feasibility kept
    (``core.objective_moves``)."""
    if not world.homogeneous:
        return refine_scored(world, agent, route)
    route = list(route)
    while len(route) >= 2:
        route = two_opt(world, agent, route)
        _, order = _best_or_opt(_path_distances(world, agent, route), len(route))
        if order is None:
            break
        route = [route[k - 1] for k in order[1:]]
    return route


def refine_routes(world: World, routes: Sequence[Sequence[int]]) -> list[list[int]]:
    """Every robot refines its own route independently (no communication)."""
    return [refine_route(world, agent, route) for agent, route in enumerate(routes)]
