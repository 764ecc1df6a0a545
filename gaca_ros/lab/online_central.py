"""Central re-planning in the online simulator: what a dispatcher that sees everything and
re-solves at every epoch reaches, the reference for the decentralized fleet.

The fleet keeps the decentralized run's epoch rules (``core.online.robot``: who proposes,
the committed task kept, starts at the committed task or the pose, tasks released during an
epoch left for the next); only the epoch's allocator differs. Instead of an auction, the
epoch's world (the open tasks from the robots' starts) is solved once, centrally, by PyVRP
or the MILP oracle, and every robot reads its own route of that solution; an epoch takes the
fewest rounds the protocol allows, since nothing is negotiated. The solve itself takes no
simulated time: this measures what re-planning with full information buys, not how fast a
server answers.
Outside ``gaca_ros.core`` because both solvers are (PuLP, PyVRP).
"""

from __future__ import annotations

import weakref
from typing import Any, Callable

from gaca_ros.core.interface import AllocatorFactory
from gaca_ros.core.online.epoch import SolvedAllocator
from gaca_ros.core.world import World

#: Search iterations of PyVRP per epoch: a count, so a run is the same on a busy machine
#: (the time limit is only a backstop).
PYVRP_ITERATIONS = 2000
#: A centralized solve of one epoch's world: its routes, one per robot of the epoch.
Solve = Callable[[World], list[list[int]]]


def _pyvrp(time_limit: float, solver: str) -> Solve:
    def solve(world: World) -> list[list[int]]:
        from gaca_ros.oracle.pyvrp_solver import solve_pyvrp

        return solve_pyvrp(world, time_limit=time_limit, seed=0,
                           iterations=PYVRP_ITERATIONS).routes
    return solve


def _milp(time_limit: float, solver: str) -> Solve:
    def solve(world: World) -> list[list[int]]:
        from gaca_ros.oracle import solve_optimal

        return solve_optimal(world, solver=solver, time_limit=time_limit).routes
    return solve


#: name -> solve, given the per-epoch time limit in seconds and the MILP solver.
CENTRAL: dict[str, Callable[[float, str], Solve]] = {"pyvrp": _pyvrp, "milp": _milp}

#: Solutions by epoch world and solver: the robots of one in-process fleet share the epoch's
#: world (``sim.SharedWorlds``), so the world is solved once and every robot reads it.
_SOLVED: weakref.WeakKeyDictionary[World, dict[str, list[list[int]]]] = \
    weakref.WeakKeyDictionary()


class CentralAllocator(SolvedAllocator):
    """One robot's view of a central solution (solved once per world and solver)."""

    def __init__(self, world: World, agent_id: int, name: str, solve: Solve) -> None:
        solved = _SOLVED.setdefault(world, {})
        if name not in solved:
            solved[name] = solve(world)
        super().__init__(world, agent_id, solved[name], "central")


def central_factory(name: str, time_limit: float, solver: str = "cbc") -> AllocatorFactory:
    """The allocator factory of central re-planning by ``name`` (:data:`CENTRAL`);
    ``time_limit`` bounds each epoch's solve, ``solver`` is the MILP's."""
    if name not in CENTRAL:
        raise ValueError(f"unknown central solver '{name}'; choose from {', '.join(CENTRAL)}")
    if not time_limit > 0:
        raise ValueError(f"time_limit must be positive, got {time_limit!r}")
    solve = CENTRAL[name](time_limit, solver)

    def build(world: World, agent_id: int, **options: Any) -> CentralAllocator:
        if options:
            raise ValueError(f"central re-planning takes no allocator options "
                             f"({', '.join(sorted(options))})")
        return CentralAllocator(world, agent_id, name, solve)
    return build
