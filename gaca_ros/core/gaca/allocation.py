"""GACA's shared lists ``(z, o, y)`` and the routes and groups they encode.

Encoding (paper Section 4.1, with 0-based agents): ``z[j] >= 0`` is the agent that owns
task ``j`` and ``o[j]`` its position in that agent's route; ``z[j] < 0`` is the identifier
of the unassigned group holding ``j`` and ``o[j]`` its position in that group.

Unassigned groups are *canonical*: the maximal runs of still-unassigned tasks inside each
preprocessing group, in the group's original orientation, identified by
``-(1 + smallest task index in the run)``. A Split Claim's residual fragment therefore gets
the same new negative identifier on every agent without any negotiation, and tasks that
return to the pool (a lost robot's route) rejoin their original segments.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from gaca_ros.core.gaca.grouping import group_tasks
from gaca_ros.core.gaca.hetero import grouping_distances
from gaca_ros.core.world import World


@dataclass(frozen=True, eq=False)
class Groups:
    """The preprocessing result every agent computes identically (Steps 1-4)."""

    paths: tuple[tuple[int, ...], ...]
    group_of: np.ndarray  # task -> index into paths

    @classmethod
    def of(cls, world: World, grouping: str = "tasks") -> "Groups":
        """Steps 1-4 (``grouping="tasks"``) or cut at robot starts as well (``"agents"``);
        on a heterogeneous world two tasks no robot can do together are never linked."""
        starts = world.agent_dist if grouping == "agents" else None
        dist = world.task_dist if world.homogeneous else grouping_distances(world)
        paths = tuple(tuple(p) for p in group_tasks(dist, starts))
        group_of = np.empty(world.n_tasks, dtype=np.int64)
        for g, path in enumerate(paths):
            group_of[list(path)] = g
        return cls(paths, group_of)

    def runs(self, g: int, assigned: np.ndarray) -> list[list[int]]:
        """Maximal runs of unassigned tasks along preprocessing group ``g``."""
        out: list[list[int]] = []
        current: list[int] = []
        for task in self.paths[g]:
            if assigned[task]:
                if current:
                    out.append(current)
                    current = []
            else:
                current.append(task)
        if current:
            out.append(current)
        return out


def run_id(run: list[int] | tuple[int, ...]) -> int:
    """Canonical negative identifier of an unassigned run."""
    return -(1 + min(run))


def write_runs(groups: Groups, g: int, z: np.ndarray, o: np.ndarray, y: np.ndarray) -> None:
    """Re-derive group ``g``'s unassigned runs in place from which tasks are owned."""
    for run in groups.runs(g, z >= 0):
        z[run] = run_id(run)
        o[run] = np.arange(len(run))
        y[run] = np.inf


class Allocation:
    """One consistent ``(z, o, y)`` with its routes and unassigned runs derived once.

    ``live`` is the set of agents taking part (all of them unless some fell silent and were
    released); it is part of what every agent must agree on, so it is in the digest.
    """

    def __init__(self, z: np.ndarray, o: np.ndarray, y: np.ndarray, n_agents: int,
                 live: frozenset[int] | None = None) -> None:
        for arr in (z, o, y):
            arr.setflags(write=False)
        self.z, self.o, self.y, self.n_agents = z, o, y, n_agents
        self.live = frozenset(range(n_agents)) if live is None else frozenset(live)
        order = np.lexsort((o, z))
        zs = z[order]
        cuts = np.flatnonzero(np.diff(zs)) + 1
        routes: list[tuple[int, ...]] = [() for _ in range(n_agents)]
        runs: dict[int, tuple[int, ...]] = {}
        for chunk in np.split(order, cuts):
            if chunk.size == 0:
                continue
            owner = int(z[chunk[0]])
            if owner >= 0:
                routes[owner] = tuple(int(t) for t in chunk)
            else:
                runs[owner] = tuple(int(t) for t in chunk)
        self.routes = tuple(routes)
        self.runs = runs

    @classmethod
    def initial(cls, groups: Groups, n_agents: int, n_tasks: int) -> "Allocation":
        """Everything unassigned: ``z`` holds the group ids, ``y`` is ``+inf``."""
        z = np.full(n_tasks, -1, dtype=np.int64)
        o = np.zeros(n_tasks, dtype=np.int64)
        y = np.full(n_tasks, np.inf)
        for g in range(len(groups.paths)):
            write_runs(groups, g, z, o, y)
        return cls(z, o, y, n_agents)

    @cached_property
    def entry_lists(self) -> tuple[list[int], list[int], list[float]]:
        """``z``, ``o`` and ``y`` as Python lists, made once: consensus reads the base's
        entries one task at a time for every peer's proposal, and each read of a numpy
        array makes a scalar object."""
        return self.z.tolist(), self.o.tolist(), self.y.tolist()

    @cached_property
    def digest(self) -> str:
        """Short content hash: two agents with equal digests hold the same allocation."""
        h = hashlib.blake2b(digest_size=8)
        for arr in (self.z, self.o, self.y):
            h.update(np.ascontiguousarray(arr, dtype=arr.dtype.newbyteorder("<")).tobytes())
        h.update(",".join(map(str, sorted(self.live))).encode())
        return h.hexdigest()

    def same_lists(self, z: np.ndarray, o: np.ndarray, y: np.ndarray) -> bool:
        return (np.array_equal(self.z, z) and np.array_equal(self.o, o)
                and np.array_equal(self.y, y))

    def released(self, groups: Groups, agents: frozenset[int]) -> "Allocation":
        """These lists with ``agents``' routes returned to the unassigned pool."""
        gone = np.isin(self.z, list(agents)) & (self.z >= 0)
        if not gone.any():
            return Allocation(self.z, self.o, self.y, self.n_agents, self.live - agents)
        z, o, y = self.z.copy(), self.o.copy(), self.y.copy()
        z[gone] = -1
        for g in sorted(set(groups.group_of[gone].tolist())):
            write_runs(groups, g, z, o, y)
        return Allocation(z, o, y, self.n_agents, self.live - agents)

    def owners(self) -> np.ndarray:
        """Owner per task, ``-1`` for unassigned (the simulator's agreement check)."""
        return np.where(self.z >= 0, self.z, -1)

    def tail_distances(self, world: World, agent: int) -> np.ndarray:
        """Distance from ``agent``'s route tail (its start when idle) to every task."""
        route = self.routes[agent]
        return world.task_dist[route[-1]] if route else world.agent_dist[agent]

    def phi(self, world: World, mode: str) -> float:
        """Total allocation cost of these lists (paper Eq. for Phi).

        ``true``: agents' open-path lengths plus each unassigned group's internal length.
        ``bids``: each group's internal length plus the stored bid of its entry task.
        """
        total = 0.0
        for agent, route in enumerate(self.routes):
            if route:
                entry = (self._entry_bid(route[0]) if mode == "bids"
                         else world.agent_dist[agent, route[0]])
                total += float(entry) + path_length(world, route)
        for run in self.runs.values():
            total += path_length(world, run)
        return total

    def _entry_bid(self, task: int) -> float:
        bid = float(self.y[task])
        return bid if np.isfinite(bid) else 0.0


def path_length(world: World, tasks: tuple[int, ...] | list[int]) -> float:
    """Internal length of a task sequence (no entry edge)."""
    if len(tasks) < 2:
        return 0.0
    idx = np.asarray(tasks, dtype=np.intp)
    return float(world.task_dist[idx[:-1], idx[1:]].sum())
