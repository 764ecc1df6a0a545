"""Synchronous in-process simulator: one round = one communication cycle.

Each round every agent runs its local step, then every agent receives the states its
neighbours broadcast in that round (each message independently dropped with probability
``loss``). The run ends when every agent reports local convergence; a cap on rounds ends a
run that does not, with ``converged=False`` and a reason, never a silent partial result.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from gaca_ros.core.algorithms import make_allocator
from gaca_ros.core.interface import AgentState, Allocator
from gaca_ros.core.metrics import allocation_problems
from gaca_ros.core.topology import Adjacency, components, diameter, world_adjacency
from gaca_ros.core.world import World


@dataclass
class RunResult:
    """The outcome of one world under one algorithm (the ``gaca solve`` JSON line)."""

    name: str
    algorithm: str
    cost: float | None
    routes: list[list[int]]
    iterations: int | None
    converged: bool
    seconds: float
    refine: bool = False
    reason: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "name": self.name, "algorithm": self.algorithm,
            "cost": None if self.cost is None else round(self.cost, 9),
            "routes": self.routes, "iterations": self.iterations,
            "converged": self.converged, "seconds": round(self.seconds, 6),
            "refine": self.refine,
        }
        if self.reason is not None:
            out["reason"] = self.reason
        out.update(self.extra)
        return out


def default_max_rounds(world: World, adj: Adjacency) -> int:
    """A generous cap: convergence normally takes a small multiple of the diameter."""
    return 60 + 8 * (world.n_agents + world.n_tasks) * max(1, diameter(adj))


#: Hook called after every round with (round, agents, states); used by tests and tracing.
RoundObserver = Callable[[int, Sequence[Allocator], Sequence[AgentState]], None]


def simulate(
    world: World,
    algorithm: str = "gaca",
    *,
    options: dict[str, Any] | None = None,
    topology: str = "full",
    loss: float = 0.0,
    seed: int = 0,
    max_rounds: int | None = None,
    refine: bool = False,
    observer: RoundObserver | None = None,
) -> RunResult:
    """Run ``algorithm`` on ``world`` to convergence over synchronous rounds."""
    if not 0.0 <= loss < 1.0:
        raise ValueError("loss must be in [0, 1)")
    started = time.perf_counter()
    adj = world_adjacency(world, topology)
    parts = components(adj)
    if len(parts) > 1:
        return RunResult(world.name, algorithm, None, [[] for _ in range(world.n_agents)],
                         0, False, time.perf_counter() - started, refine,
                         reason=f"communication graph is disconnected ({len(parts)} parts)")
    cap = default_max_rounds(world, adj) if max_rounds is None else max_rounds
    rng = np.random.default_rng(seed)
    agents = [make_allocator(algorithm, world, i, adjacency=adj, **(options or {}))
              for i in range(world.n_agents)]
    rounds = 0
    while rounds < cap and not all(a.converged() for a in agents):
        rounds += 1
        for agent in agents:
            agent.local_step()
        states = [agent.outgoing_state() for agent in agents]
        for agent in agents:
            heard = sorted(adj[agent.agent_id])
            if loss > 0.0:
                keep = rng.random(len(heard)) >= loss
                heard = [k for k, kept in zip(heard, keep) if kept]
            agent.incoming_states([states[k] for k in heard])
        if observer is not None:
            observer(rounds, agents, states)
    return _finish(world, algorithm, agents, rounds, cap, started, refine)


def _finish(world: World, algorithm: str, agents: Sequence[Allocator], rounds: int, cap: int,
            started: float, refine: bool) -> RunResult:
    routes = [list(a.route()) for a in agents]
    converged = all(a.converged() for a in agents)
    reason = None if converged else f"no convergence within {cap} rounds"
    if converged:
        owners = [a.believed_owners() for a in agents]
        if any(not np.array_equal(owners[0], o) for o in owners[1:]):
            converged, reason = False, "agents disagree on task owners"
        elif problems := allocation_problems(world, routes):
            converged, reason = False, "; ".join(problems)
    if converged and refine:
        from gaca_ros.core.refine import refine_routes

        routes = refine_routes(world, routes)
    cost = world.allocation_cost(routes) if converged else None
    return RunResult(world.name, algorithm, cost, routes, rounds, converged,
                     time.perf_counter() - started, refine, reason=reason)
