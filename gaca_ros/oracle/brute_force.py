"""Exhaustive exact solver for tiny worlds: an independent check on the MILP oracle.

It shares nothing with the MILP code path (no solver, no cuts, no heuristic), so agreement
between the two is evidence for both. The total cost is the sum of independent per-agent
open-path costs, so the search is: every assignment of tasks to agents, and for each agent
the cheapest order of its task set (every permutation, memoised per set). A heterogeneous
world is searched the same way by ``core.schedule``'s rules: a task may also be left out,
infeasible routes are skipped, and allocations compare by :func:`allocation_key` (each of
the three objectives is monotone in every route's own value, so the best order per set
stays the best).
"""

from __future__ import annotations

import itertools
import time
from functools import lru_cache

from gaca_ros.core.schedule import allocation_key, objective_value, route_score
from gaca_ros.core.world import World
from gaca_ros.oracle.result import OracleResult

#: Enumeration is ``N_a ** N_t`` assignments and ``N_t!`` orders; beyond these it is slow.
MAX_TASKS = 8
MAX_ASSIGNMENTS = 100_000


def solve_brute_force(world: World) -> OracleResult:
    """The optimum by enumeration; ties go to the first allocation in enumeration order."""
    n_agents, n_tasks = world.n_agents, world.n_tasks
    choices = n_agents + (not world.homogeneous)  # a heterogeneous task may stay out
    if n_tasks > MAX_TASKS or choices**n_tasks > MAX_ASSIGNMENTS:
        raise ValueError(f"world '{world.name}' is too big for brute force "
                         f"({n_agents} agents, {n_tasks} tasks; at most {MAX_TASKS} tasks "
                         f"and {MAX_ASSIGNMENTS} assignments)")
    started = time.perf_counter()
    if not world.homogeneous:
        return _hetero(world, started)

    @lru_cache(maxsize=None)
    def best_order(agent: int, tasks: tuple[int, ...]) -> tuple[float, tuple[int, ...]]:
        return min(((world.route_cost(agent, p), p) for p in itertools.permutations(tasks)),
                   key=lambda item: item[0])

    best_cost = float("inf")
    best_routes: list[list[int]] = [[] for _ in range(n_agents)]
    for owners in itertools.product(range(n_agents), repeat=n_tasks):
        groups = [tuple(t for t in range(n_tasks) if owners[t] == a) for a in range(n_agents)]
        orders = [best_order(a, g) for a, g in enumerate(groups)]
        total = sum(c for c, _ in orders)
        if total < best_cost:
            best_cost, best_routes = total, [list(p) for _, p in orders]
    cost = world.allocation_cost(best_routes)
    return OracleResult(world.name, cost, best_routes, optimal=True, gap=0.0,
                        seconds=time.perf_counter() - started, solver="enumeration",
                        formulation="enumeration", cut_rounds=0, lower_bound=cost, arcs=0)


def _hetero(world: World, started: float) -> OracleResult:
    n_agents, n_tasks = world.n_agents, world.n_tasks

    @lru_cache(maxsize=None)
    def best_order(agent: int, tasks: tuple[int, ...]) -> tuple[float, tuple[int, ...]]:
        return min(((route_score(world, agent, p), p) for p in itertools.permutations(tasks)),
                   key=lambda item: item[0])

    best_key: tuple[int, float] = (1, float("inf"))
    best_routes: list[list[int]] = [[] for _ in range(n_agents)]
    for owners in itertools.product(range(-1, n_agents), repeat=n_tasks):
        orders = [best_order(a, tuple(t for t in range(n_tasks) if owners[t] == a))
                  for a in range(n_agents)]
        if any(c == float("inf") for c, _ in orders):
            continue
        routes = [list(p) for _, p in orders]
        key = allocation_key(world, routes)
        if key < best_key:
            best_key, best_routes = key, routes
    cost = objective_value(world, best_routes)
    return OracleResult(world.name, cost, best_routes, optimal=True, gap=0.0,
                        seconds=time.perf_counter() - started, solver="enumeration",
                        formulation="enumeration", cut_rounds=0, lower_bound=cost, arcs=0)
