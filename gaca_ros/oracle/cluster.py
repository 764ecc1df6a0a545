"""Cluster first, route second: the centralized clustering pipeline the paper's future work
names as a baseline.

One process sees the whole world: k-means splits the tasks into as many clusters as there
are robots (seeded k-means++ and Lloyd iterations, so a seed gives one answer), the
Hungarian method (``scipy.optimize.linear_sum_assignment``) gives each cluster its own
robot at the least total route cost, and each route is the refine heuristic's
(``core.refine``: 2-opt and or-opt on the open path). A cluster's cost from a robot is the
leg to its first task plus the refined open path from that task on, for the best first
task; the chosen robot's route is then refined once more from its own start.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.optimize import linear_sum_assignment

from gaca_ros.core.refine import refine_route
from gaca_ros.core.simulator import RunResult
from gaca_ros.core.world import World, make_world

ALGORITHM = "cluster"
#: Lloyd iterations at most; they stop as soon as no task changes cluster.
MAX_ITERATIONS = 100


def kmeans(points: np.ndarray, k: int, seed: int) -> np.ndarray:
    """Cluster label of every point: k-means++ seeding, then Lloyd's iterations until no
    label changes. A cluster left empty keeps its centre, so labels stay in ``0..k-1``."""
    rng = np.random.default_rng(seed)
    centres = [points[int(rng.integers(len(points)))]]
    for _ in range(1, k):
        gap = ((points[:, None, :] - np.array(centres)[None]) ** 2).sum(-1).min(axis=1)
        total = gap.sum()
        pick = int(rng.choice(len(points), p=gap / total)) if total > 0 else \
            int(rng.integers(len(points)))
        centres.append(points[pick])
    centre = np.array(centres, dtype=float)
    labels = np.full(len(points), -1)
    for _ in range(MAX_ITERATIONS):
        new = ((points[:, None, :] - centre[None]) ** 2).sum(-1).argmin(axis=1)
        if np.array_equal(new, labels):
            break
        labels = new
        for c in range(k):
            if np.any(labels == c):
                centre[c] = points[labels == c].mean(axis=0)
    return labels


def _nearest_neighbour(dist_from_start: np.ndarray, task_dist: np.ndarray,
                       tasks: np.ndarray) -> list[int]:
    """A first order for the refine heuristic: always the nearest task not yet visited."""
    left = [int(t) for t in tasks]
    order: list[int] = []
    here = dist_from_start
    while left:
        nxt = min(left, key=lambda t: (here[t], t))
        order.append(nxt)
        left.remove(nxt)
        here = task_dist[nxt]
    return order


def _paths_from_each_task(world: World,
                          tasks: np.ndarray) -> tuple[np.ndarray, list[list[int]]]:
    """For every task of a cluster as the first one: the refined open path through the
    others (as world task indices, the first task included) and its length."""
    between = world.task_dist[np.ix_(tasks, tasks)]  # the world's own distances (a map's)
    local = make_world(world.tasks[tasks], world.tasks[tasks], name="cluster",
                       costs=None if world.costs is None else np.vstack([between, between]))
    costs, paths = np.empty(len(tasks)), []
    for first in range(len(tasks)):
        rest = np.array([t for t in range(len(tasks)) if t != first], dtype=np.intp)
        order = refine_route(local, first, _nearest_neighbour(local.agent_dist[first],
                                                              local.task_dist, rest))
        costs[first] = local.route_cost(first, order)
        paths.append([int(tasks[first])] + [int(tasks[t]) for t in order])
    return costs, paths


def solve_cluster(world: World, *, seed: int = 0) -> RunResult:
    """Cluster, match and route ``world`` (see the module docstring); a converged
    centralized :class:`RunResult`, never a proof (``optimal`` is False)."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError("seed must be a non-negative integer")
    started = time.perf_counter()
    routes: list[list[int]] = [[] for _ in range(world.n_agents)]
    k = min(world.n_agents, world.n_tasks)
    if k:
        labels = kmeans(world.tasks, k, seed)
        clusters = [np.flatnonzero(labels == c) for c in range(k)]
        clusters = [c for c in clusters if c.size]
        cost = np.empty((world.n_agents, len(clusters)))
        best_paths = []
        for c, tasks in enumerate(clusters):
            inside, paths = _paths_from_each_task(world, tasks)
            entry = world.agent_dist[:, tasks] + inside[None, :]  # robot x first task
            first = entry.argmin(axis=1)
            cost[:, c] = entry[np.arange(world.n_agents), first]
            best_paths.append([paths[f] for f in first])
        robots, matched = linear_sum_assignment(cost)
        for robot, c in zip(robots.tolist(), matched.tolist()):
            routes[robot] = refine_route(world, robot, best_paths[c][robot])
    return RunResult(world.name, ALGORITHM, world.allocation_cost(routes), routes,
                     iterations=None, converged=True, seconds=time.perf_counter() - started,
                     extra={"centralized": True, "optimal": False, "seed": seed,
                            "clusters": k})
