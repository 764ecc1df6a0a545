"""Schedules and objectives of heterogeneous fleets: the one evaluator every allocator prices by.

A robot starts at t = 0 at its position and drives straight to each task of its route at its
speed (distances from the world's tables: straight lines or its ``costs``); at a task it
waits for the window to open, works ``duration`` and leaves at the finish. A route is
feasible when the robot has every capability its tasks require, holds at most ``capacity``
tasks, reaches every task and finishes each by its deadline. Objectives (docs/heterogeneous.md):
``distance`` the summed route lengths, exactly ``World.allocation_cost``; ``time`` the summed
priority x finish; ``makespan`` the latest finish. Allocations compare by tasks placed (more is
better), then the objective: :func:`allocation_key`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from gaca_ros.core.world import World

Routes = Sequence[Sequence[int]]


@dataclass(frozen=True)
class Visit:
    """One task of a route: when the robot arrives, starts work (the window open) and
    finishes (``inf`` when the task cannot be reached)."""

    task: int
    arrival: float
    start: float
    finish: float


def capable(world: World) -> np.ndarray:
    """``(N_a, N_t)``: robot ``i`` has every capability task ``j`` requires (memoised)."""
    cached = world.__dict__.get("_schedule_capable")
    if cached is None:
        cached = np.array([[req <= caps for req in world.requires]
                           for caps in world.capabilities], dtype=bool).reshape(
                               world.n_agents, world.n_tasks)
        world.__dict__["_schedule_capable"] = cached
    return cached


def visits(world: World, agent: int, route: Sequence[int]) -> list[Visit]:
    """The earliest schedule of ``route`` driven by ``agent`` (waiting only for windows)."""
    out: list[Visit] = []
    speed = float(world.speed[agent])
    clock, here = 0.0, None
    for task in route:
        leg = world.agent_dist[agent, task] if here is None else world.task_dist[here, task]
        arrival = clock + float(leg) / speed
        start = max(arrival, float(world.window[task, 0]))
        clock = start + float(world.duration[task])
        out.append(Visit(int(task), arrival, start, clock))
        here = task
    return out


def route_problem(world: World, agent: int, route: Sequence[int]) -> str | None:
    """Why ``agent`` cannot drive ``route`` (the first rule broken), or ``None``."""
    cap = world.capacity[agent]
    if cap is not None and len(route) > cap:
        return f"robot {agent} holds {len(route)} tasks > its capacity {cap}"
    can = capable(world)[agent]
    for visit in visits(world, agent, route):
        task = visit.task
        if not can[task]:
            missing = sorted(world.requires[task] - world.capabilities[agent])
            return f"robot {agent} lacks {_quoted(missing)} for task {task}"
        if math.isinf(visit.finish):
            return f"robot {agent} cannot reach task {task}"
        if visit.finish > world.window[task, 1]:
            return (f"robot {agent} finishes task {task} at {visit.finish:g} after its "
                    f"deadline {world.window[task, 1]:g}")
    return None


def route_value(world: World, agent: int, route: Sequence[int]) -> float:
    """The route's share of the objective: its length (distance), its summed priority x
    finish (time) or its last finish (makespan); 0 for an idle robot."""
    if world.objective == "distance":
        return world.route_cost(agent, route)
    finish = [v.finish for v in visits(world, agent, route)]
    if world.objective == "time":
        return sum(float(world.priority[v]) * f for v, f in zip(route, finish))
    return finish[-1] if finish else 0.0


#: Route scores kept per world (:func:`route_score`); the memo is emptied when full.
SCORE_MEMO = 1 << 18


def route_score(world: World, agent: int, route: Sequence[int]) -> float:
    """:func:`route_value` of a feasible route, ``inf`` for an infeasible one: what local
    searches minimise, so no move can make a route infeasible. Memoised on the world: the
    searches and auctions price the same routes many times over."""
    memo: dict[tuple[int, tuple[int, ...]], float] | None = world.__dict__.get("_route_scores")
    if memo is None or len(memo) >= SCORE_MEMO:
        memo = world.__dict__["_route_scores"] = {}
    key = (agent, tuple(route))
    score = memo.get(key)
    if score is None:
        score = memo[key] = (math.inf if route_problem(world, agent, route) is not None
                             else route_value(world, agent, route))
    return score


def combine(world: World, values: Sequence[float]) -> float:
    """The objective of routes whose :func:`route_value` are ``values`` (sum, or max for
    makespan), with ``World.allocation_cost``'s order of additions."""
    if world.objective == "makespan":
        return max(values, default=0.0)
    return sum(values)


def objective_value(world: World, routes: Routes) -> float:
    """The objective of ``routes`` (one per agent); distance is ``allocation_cost`` itself,
    so homogeneous worlds get exactly today's numbers."""
    if len(routes) != world.n_agents:
        raise ValueError(f"expected {world.n_agents} routes, got {len(routes)}")
    if world.objective == "distance":
        return world.allocation_cost(routes)
    return combine(world, [route_value(world, i, r) for i, r in enumerate(routes)])


def allocation_key(world: World, routes: Routes) -> tuple[int, float]:
    """Sort key of allocations, best first: more tasks placed, then a lower objective."""
    return (-sum(len(r) for r in routes), objective_value(world, routes))


def allocation_problems(world: World, routes: Routes) -> list[str]:
    """Why ``routes`` is not a feasible allocation: a task twice or unknown, a route broken."""
    if len(routes) != world.n_agents:
        return [f"{len(routes)} routes for {world.n_agents} agents"]
    problems: list[str] = []
    seen: set[int] = set()
    for agent, route in enumerate(routes):
        for task in route:
            if not 0 <= task < world.n_tasks:
                problems.append(f"agent {agent} visits unknown task {task}")
            elif task in seen:
                problems.append(f"task {task} is assigned twice")
            seen.add(task)
        if not problems and (problem := route_problem(world, agent, route)) is not None:
            problems.append(problem)
    return problems


def unassigned(world: World, routes: Routes) -> dict[int, str]:
    """Every task no route holds, with why: the first of ``no robot has 'lift'``,
    ``unreachable``, ``deadline unreachable`` (no capable robot meets it even alone),
    ``capacity`` (every robot that could is full), ``deadline unreachable beside other
    tasks`` (no feasible place in any route) that holds, else ``not placed``."""
    placed = {t for r in routes for t in r}
    return {j: _reason(world, routes, j) for j in range(world.n_tasks) if j not in placed}


def _reason(world: World, routes: Routes, task: int) -> str:
    robots = np.flatnonzero(capable(world)[:, task]).tolist()
    if not robots:
        held = frozenset().union(*world.capabilities)
        missing = sorted(world.requires[task] - held)
        if missing:
            return f"no robot has {_quoted(missing)}"
        return f"no robot has all of {_quoted(sorted(world.requires[task]))}"
    robots = [i for i in robots if math.isfinite(world.agent_dist[i, task])]
    if not robots:
        return "unreachable"
    # in time alone, whatever the robot holds: a full robot (an online epoch's room 0) is
    # a matter of capacity, which a finished task lifts, never of the deadline
    robots = [i for i in robots
              if visits(world, i, [task])[0].finish <= world.window[task, 1]]
    if not robots:
        return "deadline unreachable"
    robots = [i for i in robots if len(routes[i]) < _room(world, i)]
    if not robots:
        return "capacity"
    if not any(route_problem(world, i, [*routes[i][:p], task, *routes[i][p:]]) is None
               for i in robots for p in range(len(routes[i]) + 1)):
        return "deadline unreachable beside other tasks"
    return "not placed"


def _room(world: World, agent: int) -> float:
    """How many tasks ``agent`` may hold (``inf``: unlimited)."""
    cap = world.capacity[agent]
    return math.inf if cap is None else cap


def _quoted(labels: Sequence[str]) -> str:
    return ", ".join(f"'{label}'" for label in labels)


def greedy_routes(world: World, routes: Routes | None = None,
                  tasks: Sequence[int] | None = None) -> list[list[int]]:
    """Cheapest feasible insertion: repeatedly put the task whose best feasible place
    raises the objective least (makespan: the new latest finish, then the route's) there,
    until no task fits; ``tasks`` (default all not in ``routes``) are the candidates.

    The centralized greedy reference and the oracle's first incumbent. Each robot's best
    place per task is kept and recomputed only for the robot whose route changed."""
    grown = [list(r) for r in routes] if routes is not None else [[] for _ in world.agents]
    held = {t for r in grown for t in r}
    todo = [t for t in (range(world.n_tasks) if tasks is None else tasks) if t not in held]
    value = [route_value(world, i, r) for i, r in enumerate(grown)]
    best = {(i, t): _best_place(world, i, grown[i], value[i], t)
            for i in range(world.n_agents) for t in todo}
    while todo:
        span = combine(world, value) if world.objective == "makespan" else 0.0
        choice = None
        for t in todo:
            for i in range(world.n_agents):
                delta, pos = best[i, t]
                if pos < 0:
                    continue
                key = ((max(span, value[i] + delta), delta) if world.objective == "makespan"
                       else (delta, 0.0))
                if choice is None or key < choice[0]:
                    choice = (key, i, t, pos)
        if choice is None:
            break
        _, i, t, pos = choice
        grown[i].insert(pos, t)
        value[i] = route_value(world, i, grown[i])
        todo.remove(t)
        for u in todo:
            best[i, u] = _best_place(world, i, grown[i], value[i], u)
    return grown


def best_insertion(world: World, agent: int, route: Sequence[int],
                   block: Sequence[int]) -> tuple[float, int]:
    """The least :func:`route_score` of ``block`` put into ``route`` whole (in its order)
    and the position (the first on ties; ``(inf, -1)``: nowhere feasible). GACA's and
    CBBA's price of a block or a task on a heterogeneous world."""
    best = (math.inf, -1)
    route, block = list(route), list(block)
    for pos in range(len(route) + 1):
        score = route_score(world, agent, route[:pos] + block + route[pos:])
        if score < best[0]:
            best = (score, pos)
    return best


def _best_place(world: World, agent: int, route: list[int], value: float,
                task: int) -> tuple[float, int]:
    """Least rise of :func:`route_value` over feasible insertions of ``task`` into
    ``route`` and its position (-1: none feasible)."""
    if not capable(world)[agent, task] or not math.isfinite(world.agent_dist[agent, task]):
        return math.inf, -1
    if len(route) >= _room(world, agent):
        return math.inf, -1
    best = (math.inf, -1)
    for pos in range(len(route) + 1):
        score = route_score(world, agent, [*route[:pos], task, *route[pos:]])
        if score - value < best[0]:
            best = (score - value, pos)
    return best
