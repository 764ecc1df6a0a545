"""Allocation checks and quality figures shared by the simulator, CLI and experiments."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from gaca_ros.core import schedule
from gaca_ros.core.world import World

#: Why a run whose robots all stopped is still not converged: they hold different owners.
DISAGREEMENT = "agents disagree on task owners"


def allocation_problems(world: World, routes: Sequence[Sequence[int]]) -> list[str]:
    """Why ``routes`` is not a valid MT-SR allocation of ``world`` (empty list if it is).

    Valid means one route per agent and every task in exactly one route, exactly once.
    """
    problems: list[str] = []
    if len(routes) != world.n_agents:
        return [f"{len(routes)} routes for {world.n_agents} agents"]
    seen = np.zeros(world.n_tasks, dtype=int)
    for agent, route in enumerate(routes):
        for task in route:
            if not 0 <= task < world.n_tasks:
                problems.append(f"agent {agent} visits unknown task {task}")
            else:
                seen[task] += 1
    missing = np.flatnonzero(seen == 0)
    doubled = np.flatnonzero(seen > 1)
    if missing.size:
        problems.append(f"{missing.size} task(s) unassigned, e.g. {missing[:5].tolist()}")
    if doubled.size:
        problems.append(f"{doubled.size} task(s) assigned twice, e.g. {doubled[:5].tolist()}")
    return problems


@dataclass(frozen=True)
class Verdict:
    """The judgement of a finished run: converged, why not, and its cost when it did."""

    converged: bool
    reason: str | None
    cost: float | None


def judge_run(world: World, routes: Sequence[Sequence[int]],
              owners: Sequence[Sequence[int]], *, lost: Sequence[int] = (),
              stopped: bool = True, reason: str | None = None) -> Verdict:
    """Whether a finished run converged, and its cost, the same in-process and over ROS.

    ``routes`` has one route per agent as the robots left them (empty for a lost robot);
    ``owners`` are the task owners each surviving robot believes in; ``stopped`` says every
    surviving robot stopped on convergence, ``reason`` why not when it is False. A run
    converged when every survivor stopped, all agree on every owner, no task is held by a
    ``lost`` robot and the routes are a valid allocation; only then is the cost the routes'
    total length, or a heterogeneous world's objective (never a robot's own claim), else
    ``None``.
    """
    if not stopped or not owners:
        return Verdict(False, reason or "no convergence", None)
    if any(list(o) != list(owners[0]) for o in owners[1:]):
        return Verdict(False, DISAGREEMENT, None)
    if set(owners[0]) & set(lost):
        return Verdict(False, f"tasks still held by lost robots {sorted(lost)}", None)
    if world.homogeneous:
        if problems := allocation_problems(world, routes):
            return Verdict(False, "; ".join(problems), None)
        return Verdict(True, None, world.allocation_cost(routes))
    # a heterogeneous world may leave tasks out (listed by ``schedule.unassigned``), never
    # break a route's rules; its cost is the world's objective
    if problems := schedule.allocation_problems(world, routes):
        return Verdict(False, "; ".join(problems), None)
    return Verdict(True, None, schedule.objective_value(world, routes))


def percent_optimality(cost: float, optimum: float) -> float:
    """The paper's metric: 100 * optimum / cost (100 when both are zero)."""
    if cost <= 0.0:
        return 100.0 if optimum <= 0.0 else float("nan")
    return 100.0 * optimum / cost


def quartiles(values: Sequence[float]) -> tuple[float, float, float]:
    """(Q1, median, Q3) of finite values; NaNs when there are none."""
    arr = np.asarray([v for v in values if v is not None and np.isfinite(v)], dtype=float)
    if arr.size == 0:
        return (float("nan"),) * 3
    q1, med, q3 = np.percentile(arr, [25, 50, 75])
    return float(q1), float(med), float(q3)
