"""Allocation checks and quality figures shared by the simulator, CLI and experiments."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from gaca_ros.core.world import World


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
