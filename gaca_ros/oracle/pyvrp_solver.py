"""PyVRP (hybrid genetic search) as the centralized reference where the MILP cannot prove.

A *centralized* heuristic: one process sees the whole world and searches for ``time_limit``
seconds. It gives the best known cost at sizes the exact oracle cannot solve (100 robots
and more), so large benchmarks have something honest to compare against; it proves
nothing (``optimal`` is always False).

The open paths are modelled exactly: every robot start is its own depot with one vehicle
that starts and ends there, and every arc into a depot costs nothing, so the "return" leg
is free and a route costs what its open path costs. An unused vehicle is an idle robot.
PyVRP works on integer distances; they are the world's own (straight lines or its
``costs``) scaled by :data:`SCALE` and rounded, and the reported cost is recomputed
exactly from the routes.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pyvrp
from pyvrp.stop import MaxRuntime

from gaca_ros.core.simulator import RunResult
from gaca_ros.core.world import World

ALGORITHM = "pyvrp"
#: Distance units per world unit in PyVRP's integer matrix: rounding moves a route by at
#: most half a unit per edge, 5e-7 of a world unit here.
SCALE = 1_000_000


def problem_data(world: World) -> pyvrp.ProblemData:
    """The world as a multi-depot VRP: depot ``i`` at robot ``i``'s start, client ``j`` at
    task ``j``, one vehicle per depot, zero-cost arcs into every depot."""
    n_a = world.n_agents
    points = np.vstack([world.agents, world.tasks])
    locations = [pyvrp.Location(float(p[0]), float(p[1])) for p in points]  # for plots only
    distance = _scaled(travel_matrix(world))
    return pyvrp.ProblemData(
        locations=locations,
        clients=[pyvrp.Client(location=n_a + j) for j in range(world.n_tasks)],
        depots=[pyvrp.Depot(location=i) for i in range(n_a)],
        vehicle_types=[pyvrp.VehicleType(1, start_depot=i, end_depot=i)
                       for i in range(n_a)],
        distance_matrices=[distance],
        duration_matrices=[np.zeros_like(distance)],
    )


def travel_matrix(world: World) -> np.ndarray:
    """``(N_a + N_t)^2`` distances between PyVRP's locations, from the world's own tables
    (straight lines or its ``costs``): arriving back at a start is free, so paths are open."""
    n_a = world.n_agents
    full = np.zeros((n_a + world.n_tasks, n_a + world.n_tasks))
    full[:n_a, n_a:] = world.agent_dist
    full[n_a:, n_a:] = world.task_dist
    if not np.isfinite(full).all():
        raise ValueError(f"world '{world.name}': PyVRP needs every task reachable from "
                         f"every robot and task ('costs' holds null)")
    return full


def _scaled(matrix: np.ndarray) -> np.ndarray:
    return np.rint(matrix * SCALE).astype(np.int64)


def solve_pyvrp(world: World, *, time_limit: float = 1.0, seed: int = 0) -> RunResult:
    """PyVRP's best allocation of ``world`` after ``time_limit`` seconds (the oracle's
    shape: world, time limit, seed in; a converged :class:`RunResult` out)."""
    if isinstance(time_limit, bool) or not isinstance(time_limit, (int, float)) \
            or not math.isfinite(time_limit) or time_limit <= 0:
        raise ValueError("time_limit must be a positive number of seconds")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError("seed must be a non-negative integer")
    started = time.perf_counter()
    routes: list[list[int]] = [[] for _ in range(world.n_agents)]
    searched = 0
    if world.n_tasks:
        result = pyvrp.solve(problem_data(world), MaxRuntime(float(time_limit)), seed=seed,
                             collect_stats=False, display=False)
        if not result.is_feasible():  # cannot happen without capacities or time windows
            raise RuntimeError(f"PyVRP found no feasible allocation of {world.name}")
        for route in result.best.routes():
            routes[route.vehicle_type()] = [int(a.idx) for a in route.schedule()
                                            if a.is_client()]
        searched = int(result.num_iterations)
    return RunResult(world.name, ALGORITHM, world.allocation_cost(routes), routes,
                     iterations=None, converged=True, seconds=time.perf_counter() - started,
                     extra={"centralized": True, "optimal": False,
                            "time_limit": float(time_limit), "seed": seed,
                            "search_iterations": searched})
