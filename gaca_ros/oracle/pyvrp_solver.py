"""PyVRP (hybrid genetic search) as the centralized reference where the MILP cannot prove.

A *centralized* heuristic: one process sees the whole world and searches for ``time_limit``
seconds; it proves nothing (``optimal`` is always False). Open paths are modelled exactly:
every robot start is its own depot with one vehicle, and every arc into a depot costs
nothing. PyVRP works on integers: the world's own distances (straight lines or its
``costs``) scaled by :data:`SCALE` and rounded; the reported cost is recomputed exactly.

A heterogeneous world maps onto it when its objective is ``distance``: a routing profile per
robot (its speed; arcs into tasks it cannot do or reach priced prohibitively), durations as
service times, windows, capacity as a load of one per task; tasks some robot can do alone
are required, or optional with a prize when no allocation places them all. Times round up
and deadlines down, so PyVRP's feasible is feasible. ``time`` and ``makespan`` are refused.
docs/heterogeneous.md.
"""

from __future__ import annotations

import math
import time
import warnings
from typing import Any

import numpy as np
import pyvrp
from pyvrp.PenaltyManager import PenaltyBoundWarning
from pyvrp.stop import MaxIterations, MaxRuntime, MultipleCriteria, StoppingCriterion

from gaca_ros.core.schedule import allocation_problems, capable, objective_value, route_problem
from gaca_ros.core.simulator import RunResult
from gaca_ros.core.world import World

ALGORITHM = "pyvrp"
#: Distance units per world unit in PyVRP's integer matrix: rounding moves a route by at
#: most half a unit per edge, 5e-7 of a world unit here.
SCALE = 1_000_000
#: PyVRP's cap on its penalty per unit of excess load or time warp in heterogeneous worlds:
#: above any saving one unit can buy at :data:`SCALE` (its default, 1e5, is a tenth of a
#: world unit of distance).
MAX_PENALTY = 1e12
#: PyVRP's "no deadline" (its own default for ``tw_late``).
_NO_DEADLINE = int(np.iinfo(np.int64).max)


def problem_data(world: World) -> pyvrp.ProblemData:
    """The world as a multi-depot VRP: depot ``i`` at robot ``i``'s start, client ``j`` at
    task ``j``, one vehicle per depot, zero-cost arcs into every depot."""
    if not world.homogeneous:
        return _hetero_data(world)
    n_a = world.n_agents
    distance = _scaled(travel_matrix(world))
    return pyvrp.ProblemData(
        locations=_locations(world),
        clients=[pyvrp.Client(location=n_a + j) for j in range(world.n_tasks)],
        depots=[pyvrp.Depot(location=i) for i in range(n_a)],
        vehicle_types=[pyvrp.VehicleType(1, start_depot=i, end_depot=i)
                       for i in range(n_a)],
        distance_matrices=[distance],
        duration_matrices=[np.zeros_like(distance)],
    )


def _locations(world: World) -> list[pyvrp.Location]:
    """Where PyVRP draws the robots and tasks (its searches use the matrices only)."""
    points = np.vstack([world.agents, world.tasks])
    return [pyvrp.Location(float(p[0]), float(p[1])) for p in points]


def refusal(world: World) -> str | None:
    """Why ``world`` does not map onto PyVRP (module docstring), or ``None``."""
    if world.objective != "distance":
        return (f"world '{world.name}': PyVRP minimises distance; the '{world.objective}' "
                f"objective does not map onto it (use milp or greedy)")
    return None


def _hetero_data(world: World, optional: bool = False) -> pyvrp.ProblemData:
    """A heterogeneous distance world (module docstring): a profile per robot; the tasks
    some robot can do alone required, or all ``optional``."""
    if (why := refusal(world)) is not None:
        raise ValueError(why)
    n_a, n_t = world.n_agents, world.n_tasks
    full = np.zeros((n_a + n_t, n_a + n_t))
    full[:n_a, n_a:] = world.agent_dist
    full[n_a:, n_a:] = world.task_dist
    finite = np.isfinite(full)
    prize = int(np.ceil(2 * full[finite].max(initial=0.0) * SCALE)) + 1  # above a detour
    forbidden = int(np.ceil(full[finite].sum() * SCALE)) * 100 + prize  # never worth it
    can = capable(world)
    distances: list[Any] = []  # PyVRP's stubs type matrices oddly; they are int64 arrays
    durations: list[Any] = []
    for k in range(n_a):
        off = np.zeros_like(full, dtype=bool)
        off[:, n_a:] = ~can[k][None, :] | ~finite[:, n_a:]
        distance = np.where(off, forbidden, _scaled(np.where(finite, full, 0.0)))
        duration = np.where(off, forbidden, np.ceil(np.where(finite, full, 0.0)
                                                    / world.speed[k] * SCALE))
        distance[:, :n_a] = duration[:, :n_a] = 0
        np.fill_diagonal(distance, 0)
        np.fill_diagonal(duration, 0)
        distances.append(distance.astype(np.int64))
        durations.append(duration.astype(np.int64))
    loads = any(c is not None for c in world.capacity)
    clients = []
    for j in range(n_t):
        start, end = world.window[j]
        late = _NO_DEADLINE if math.isinf(end) else max(
            0, int(math.floor((end - world.duration[j]) * SCALE)))
        clients.append(pyvrp.Client(
            location=n_a + j, delivery=[1] if loads else [],
            service_duration=int(math.ceil(world.duration[j] * SCALE)),
            tw_early=int(math.ceil(start * SCALE)), tw_late=late,
            prize=prize if optional else 0,
            required=not optional and any(route_problem(world, k, [j]) is None
                                          for k in range(n_a))))
    vehicles = [pyvrp.VehicleType(1, start_depot=k, end_depot=k, profile=k,
                                  capacity=[n_t if c is None else c] if loads else [])
                for k, c in enumerate(world.capacity)]
    return pyvrp.ProblemData(locations=_locations(world), clients=clients,
                             depots=[pyvrp.Depot(location=i) for i in range(n_a)],
                             vehicle_types=vehicles, distance_matrices=distances,
                             duration_matrices=durations)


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


def _scaled(matrix: np.ndarray) -> Any:
    return np.rint(matrix * SCALE).astype(np.int64)


def _search(data: pyvrp.ProblemData, stop: StoppingCriterion, seed: int,
            hetero: bool) -> pyvrp.Result:
    if not hetero:  # the paper's call, as it always was
        return pyvrp.solve(data, stop, seed=seed, collect_stats=False, display=False)
    params = pyvrp.SolveParams(penalty=pyvrp.PenaltyParams(max_penalty=MAX_PENALTY))
    with warnings.catch_warnings():  # an infeasible search is answered below, not warned
        warnings.simplefilter("ignore", PenaltyBoundWarning)
        return pyvrp.solve(data, stop, seed=seed, collect_stats=False, display=False,
                           params=params)


def solve_pyvrp(world: World, *, time_limit: float = 1.0, seed: int = 0,
                iterations: int | None = None) -> RunResult:
    """PyVRP's best allocation of ``world`` after ``time_limit`` seconds (the oracle's
    shape: world, time limit, seed in; a converged :class:`RunResult` out), or after
    ``iterations`` search iterations if that comes first: a count, unlike the clock, gives
    the same answer on a busy machine."""
    if isinstance(time_limit, bool) or not isinstance(time_limit, (int, float)) \
            or not math.isfinite(time_limit) or time_limit <= 0:
        raise ValueError("time_limit must be a positive number of seconds")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError("seed must be a non-negative integer")
    if iterations is not None and (isinstance(iterations, bool)
                                   or not isinstance(iterations, int) or iterations < 1):
        raise ValueError("iterations must be a positive integer or None")
    started = time.perf_counter()
    routes: list[list[int]] = [[] for _ in range(world.n_agents)]
    searched = 0

    def stop() -> StoppingCriterion:  # a fresh one per search: criteria keep their count
        runtime = MaxRuntime(float(time_limit))
        if iterations is None:
            return runtime
        return MultipleCriteria([runtime, MaxIterations(iterations)])

    if world.n_tasks:
        hetero = not world.homogeneous
        result = _search(problem_data(world), stop(), seed, hetero)
        if not result.is_feasible() and hetero:  # leave some tasks out
            result = _search(_hetero_data(world, optional=True), stop(), seed, hetero)
        if not result.is_feasible():
            raise RuntimeError(f"PyVRP found no feasible allocation of {world.name}")
        for route in result.best.routes():
            routes[route.vehicle_type()] = [int(a.idx) for a in route.schedule()
                                            if a.is_client()]
        searched = int(result.num_iterations)
        if problems := allocation_problems(world, routes):  # a prohibitive arc was taken
            raise RuntimeError(f"PyVRP's allocation of {world.name} breaks the world's "
                               f"rules: {'; '.join(problems)}")
    return RunResult(world.name, ALGORITHM, objective_value(world, routes), routes,
                     iterations=None, converged=True, seconds=time.perf_counter() - started,
                     extra={"centralized": True, "optimal": False,
                            "time_limit": float(time_limit), "seed": seed,
                            "search_iterations": searched})
