"""Exact MILP oracle for heterogeneous fleets: capabilities, capacity, windows, durations,
speeds and the three objectives. docs/heterogeneous.md states the formulation and its
measured limits.

Robot-indexed arcs ``x[k, i, j]`` exist only where robot ``k`` may do ``j`` alone in time;
one start time per task orders every route (big-M rows bounded by a horizon, which also
rule out task-only cycles of positive length; zero-length arcs get an MTZ row). Tasks
placed first, then the objective, lexicographically (no weight has to dominate the
objective): stage 1 asks for one task more than the incumbent (greedy insertion polished by
``core.objective_moves.improve``) only when it leaves out a task some robot could do alone;
stage 2 minimises with that many placed, the incumbent passed as HiGHS's
``objective_bound``, so "infeasible" proves it optimal. HiGHS whatever solver is asked for:
PuLP's CBC 2.10.3 returned a wrong "optimal" on this model (docs/heterogeneous.md).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import pulp

from gaca_ros.core.objective_moves import improve
from gaca_ros.core.schedule import greedy_routes, objective_value, route_problem, visits
from gaca_ros.core.world import World
from gaca_ros.oracle.result import OracleResult, swallow_highs_banner

FORMULATION = "hetero-time"
#: Arcs whose bound on the start-time slack is below this need no ordering row.
_TOL = 1e-9
#: The solver must beat the incumbent by this relative margin (far above its rounding): an
#: "infeasible" answer then proves the incumbent optimal to within it.
_CUTOFF_RTOL = 1e-9


@dataclass
class _Model:
    prob: pulp.LpProblem
    arcs: list[tuple[int, int, int]]  # (robot, from (-1: start), task)
    x: list[pulp.LpVariable]


def solve_hetero(world: World, *, time_limit: float = 60.0, threads: int = 1) -> OracleResult:
    """The best allocation of ``world`` by (tasks placed, objective), proved when it can."""
    started = time.perf_counter()
    deadline = started + time_limit
    try:
        swallow_highs_banner()
    except ImportError:
        raise ValueError("solver 'highs' is not available (pip install highspy)") from None
    best = improve(world, greedy_routes(world))
    doable = [j for j in range(world.n_tasks)
              if any(route_problem(world, k, [j]) is None for k in range(world.n_agents))]
    proved, arcs = True, 0
    if doable and _count(best) < len(doable):  # stage 1: can more tasks be placed?
        model = _build(world, doable, "placed", at_least=_count(best) + 1)
        found, ok = _run(world, model, threads, deadline, None)
        best = found or best
        proved &= ok
    if doable:  # stage 2: the objective, with that many tasks placed
        model = _build(world, doable, world.objective, at_least=_count(best))
        arcs = len(model.arcs)
        found, ok = _run(world, model, threads, deadline, objective_value(world, best))
        best = found or best
        proved &= ok
    cost = objective_value(world, best)
    lower = cost if proved else 0.0  # every objective is >= 0; no tighter bound is kept
    return OracleResult(world.name, cost, best, proved, (cost - lower) / cost if cost else 0.0,
                        time.perf_counter() - started, "highs", FORMULATION, 0, lower, arcs)


def _count(routes: list[list[int]]) -> int:
    return sum(len(r) for r in routes)


def _travel(world: World, k: int, i: int, j: int) -> float:
    dist = world.agent_dist[k, j] if i < 0 else world.task_dist[i, j]
    return float(dist) / float(world.speed[k])


def _build(world: World, tasks: list[int], goal: str, *, at_least: int) -> _Model:
    """The model over ``tasks`` (each doable by some robot alone) for ``goal``: "placed"
    (stage 1) or an objective, with at least ``at_least`` tasks placed."""
    sense = pulp.LpMaximize if goal == "placed" else pulp.LpMinimize
    prob = pulp.LpProblem("hetero", sense)
    dur, ws, ls = world.duration, world.window[:, 0], world.window[:, 1] - world.duration
    alone = {k: [j for j in tasks if route_problem(world, k, [j]) is None]
             for k in range(world.n_agents)}
    # earliest finish of i driven by k alone: bounds every arc out of it
    early = {(k, i): visits(world, k, [i])[0].finish for k in alone for i in alone[k]}
    arcs: list[tuple[int, int, int]] = []
    reach: list[float] = []  # the earliest start of the arc's head over that arc
    for k, mine in alone.items():
        for j in mine:
            arcs.append((k, -1, j))
            reach.append(max(float(ws[j]), _travel(world, k, -1, j)))
            for i in mine:
                if i == j or not math.isfinite(world.task_dist[i, j]):
                    continue
                first = max(early[k, i] + _travel(world, k, i, j), float(ws[j]))
                if first <= ls[j] + _TOL:
                    arcs.append((k, i, j))
                    reach.append(first)
    x = [prob.add_variable(f"x{n}", 0, 1, cat=pulp.LpBinary) for n in range(len(arcs))]
    into: dict[int, list[int]] = {j: [] for j in tasks}
    by_robot: dict[tuple[int, int], list[int]] = {}  # (k, task) -> arcs of k into it
    out_of: dict[tuple[int, int], list[int]] = {}  # (k, from) -> arcs of k out of it
    for n, (k, i, j) in enumerate(arcs):
        into[j].append(n)
        by_robot.setdefault((k, j), []).append(n)
        out_of.setdefault((k, i), []).append(n)
    horizon = float(max(ws[tasks]) + dur[tasks].sum() + sum(
        max(_travel(world, k, i, jj) for k, i, jj in arcs if jj == j) for j in tasks))
    upper = {j: min(horizon, float(ls[j])) for j in tasks}
    start = {j: prob.add_variable(f"s{j}", float(ws[j]), upper[j]) for j in tasks}
    used = {j: pulp.lpSum(x[n] for n in into[j]) for j in tasks}
    every = at_least >= len(tasks) and goal != "placed"
    for j in tasks:
        prob += (used[j] == 1) if every else (used[j] <= 1)
        # entered over arc n, j starts no earlier than that arc allows
        prob += start[j] >= pulp.lpSum(reach[n] * x[n] for n in into[j])
    placed = pulp.lpSum(used.values())
    if not every:
        prob += placed >= at_least
    for k in range(world.n_agents):
        prob += pulp.lpSum(x[n] for n in out_of.get((k, -1), [])) <= 1
        if world.capacity[k] is not None:
            prob += pulp.lpSum(x[n] for n, arc in enumerate(arcs) if arc[0] == k) \
                <= world.capacity[k]
        for j in alone[k]:  # k leaves j only if k entered it
            prob += pulp.lpSum(x[n] for n in out_of.get((k, j), [])) <= \
                pulp.lpSum(x[n] for n in by_robot.get((k, j), []))
    order: dict[int, pulp.LpVariable] = {}
    for n, (k, i, j) in enumerate(arcs):
        if i < 0:
            continue
        step = _travel(world, k, i, j) + float(dur[i])
        big = upper[i] + step - float(ws[j])
        if big > _TOL:
            prob += start[j] >= start[i] + step - big * (1 - x[n])
        if step <= _TOL:  # a zero-length arc: times cannot order it, MTZ does
            for t in (i, j):
                if t not in order:
                    order[t] = prob.add_variable(f"u{t}", 1, len(tasks))
            prob += order[i] - order[j] + len(tasks) * x[n] <= len(tasks) - 1
    prob += _objective(world, prob, goal, tasks, arcs, x, start, used, upper, every, placed)
    return _Model(prob, arcs, x)


def _objective(world: World, prob: pulp.LpProblem, goal: str, tasks: list[int],
               arcs: list[tuple[int, int, int]], x: list[pulp.LpVariable],
               start: dict[int, pulp.LpVariable], used: dict[int, pulp.LpAffineExpression],
               upper: dict[int, float], every: bool,
               placed: pulp.LpAffineExpression) -> pulp.LpAffineExpression:
    """The goal's objective (adding the rows it needs): a task's finish counts only when
    it is placed, through a big-M row unless every task is."""
    dur = world.duration
    if goal == "placed":
        return placed
    if goal == "distance":
        return pulp.lpSum(float(world.agent_dist[k, j] if i < 0 else world.task_dist[i, j])
                          * x[n] for n, (k, i, j) in enumerate(arcs))
    finish: dict[int, pulp.LpAffineExpression] = {}
    for j in tasks:
        if every:
            finish[j] = start[j] + float(dur[j])
            continue
        var = prob.add_variable(f"f{j}", 0)
        prob += var >= start[j] + float(dur[j]) - (upper[j] + float(dur[j])) * (1 - used[j])
        finish[j] = var
    if goal == "time":
        return pulp.lpSum(float(world.priority[j]) * finish[j] for j in tasks)
    span = prob.add_variable("makespan", 0)
    for j in tasks:
        prob += span >= finish[j]
    for k in range(world.n_agents):  # a robot's last finish >= its driving and working
        prob += span >= pulp.lpSum(
            (_travel(world, kk, i, j) + float(dur[j])) * x[n]
            for n, (kk, i, j) in enumerate(arcs) if kk == k)
    return span


def _run(world: World, model: _Model, threads: int, deadline: float,
         cutoff: float | None) -> tuple[list[list[int]] | None, bool]:
    """Solve ``model`` for an allocation better than the incumbent: with objective below
    ``cutoff`` (HiGHS's ``objective_bound``, pruning as an incumbent would) or, in stage 1,
    with more tasks placed (the model's own row). Returns the better routes found, if any,
    and whether the outcome is proved: optimal, or no better allocation exists."""
    left = deadline - time.perf_counter()
    if left <= 0:
        return None, False
    options = {}
    if cutoff is not None:
        options["objective_bound"] = cutoff - _CUTOFF_RTOL * max(1.0, abs(cutoff))
    model.prob.solve(pulp.HiGHS(mip=True, msg=False, gapRel=0.0, threads=threads,
                                timeLimit=left, **options))
    status = model.prob.sol_status
    if status == pulp.LpSolutionInfeasible:
        return None, True  # nothing beats the incumbent
    if status not in (pulp.LpSolutionOptimal, pulp.LpSolutionIntegerFeasible):
        return None, False
    chosen = [model.arcs[n] for n, var in enumerate(model.x) if (var.varValue or 0) > 0.5]
    succ = {(k, i): j for k, i, j in chosen}
    routes: list[list[int]] = []
    for k in range(world.n_agents):
        route, here = [], succ.get((k, -1))
        while here is not None and here not in route:
            route.append(here)
            here = succ.get((k, here))
        routes.append(route)
    if any(route_problem(world, k, r) for k, r in enumerate(routes)) or \
            len({t for r in routes for t in r}) != len(chosen):
        raise RuntimeError(f"MILP returned an infeasible allocation of {world.name}")
    if cutoff is not None and objective_value(world, routes) >= cutoff:
        # HiGHS 1.16 answers "optimal" with a solution above objective_bound when the bound
        # pruned every better one: then nothing beats the incumbent
        return None, status == pulp.LpSolutionOptimal
    return routes, status == pulp.LpSolutionOptimal
