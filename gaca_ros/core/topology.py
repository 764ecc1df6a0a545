"""Communication graphs: from a world's ``comm`` edges or from a named topology.

Graphs are plain ``tuple[frozenset[int], ...]`` adjacency (neighbours of agent ``i`` at
index ``i``), so they hash, compare and cross process boundaries trivially.
"""

from __future__ import annotations

from collections import deque
from functools import lru_cache
from typing import Iterable, Sequence

import numpy as np

from gaca_ros.core.world import World

Adjacency = tuple[frozenset[int], ...]

TOPOLOGIES = ("full", "line", "ring", "star", "range:R")


def range_radius(spec: str) -> float:
    """The radius of a ``range:R`` spec, refused unless it is a positive number."""
    try:
        radius = float(spec.split(":", 1)[1])
    except ValueError:
        raise ValueError(f"topology '{spec}': range must be a number, e.g. range:20") from None
    if not radius > 0:
        raise ValueError(f"topology '{spec}': range must be positive")
    return radius


def check_topology(spec: str) -> None:
    """Refuse a topology spec that no world could use, before any world is seen."""
    if spec.startswith("range:"):
        range_radius(spec)
    elif spec not in TOPOLOGIES:
        raise ValueError(f"unknown topology '{spec}'; choose from {', '.join(TOPOLOGIES)}")


def adjacency_from_edges(n_agents: int, edges: Sequence[Sequence[int]] | None) -> Adjacency:
    """Adjacency for ``edges``; ``None`` means fully connected."""
    if edges is None:
        everyone = frozenset(range(n_agents))
        return tuple(everyone - {i} for i in range(n_agents))
    nbrs: list[set[int]] = [set() for _ in range(n_agents)]
    for a, b in edges:
        if a == b or not (0 <= a < n_agents and 0 <= b < n_agents):
            raise ValueError(f"edge ({a}, {b}) is not between two distinct agents")
        nbrs[a].add(b)
        nbrs[b].add(a)
    return tuple(frozenset(n) for n in nbrs)


def topology_edges(spec: str, world: World) -> list[tuple[int, int]] | None:
    """Edges of a named topology over ``world``'s agents (``None`` = fully connected).

    ``line`` and ``ring`` follow agent index order; ``star`` is centred on agent 0;
    ``range:R`` links agents whose start positions are at most ``R`` apart.
    """
    n = world.n_agents
    if spec == "full":
        return None
    if spec == "line":
        return [(i, i + 1) for i in range(n - 1)]
    if spec == "ring":
        edges = [(i, i + 1) for i in range(n - 1)]
        return edges + [(0, n - 1)] if n > 2 else edges
    if spec == "star":
        return [(0, i) for i in range(1, n)]
    if spec.startswith("range:"):
        radius = range_radius(spec)
        diff = world.agents[:, None, :] - world.agents[None, :, :]
        dist = np.sqrt((diff**2).sum(-1))
        return [(i, k) for i in range(n) for k in range(i + 1, n) if dist[i, k] <= radius]
    raise ValueError(f"unknown topology '{spec}'; choose from {', '.join(TOPOLOGIES)}")


def world_adjacency(world: World, topology: str = "full") -> Adjacency:
    """The graph a run uses: the world's own ``comm`` wins over ``topology``."""
    edges = world.comm if world.comm is not None else topology_edges(topology, world)
    return adjacency_from_edges(world.n_agents, edges)


def hop_distances(adj: Adjacency, source: int) -> list[int]:
    """BFS hop counts from ``source``; ``-1`` for unreachable agents."""
    dist = [-1] * len(adj)
    dist[source] = 0
    queue = deque([source])
    while queue:
        u = queue.popleft()
        for v in adj[u]:  # any order: a BFS level is a hop count
            if dist[v] < 0:
                dist[v] = dist[u] + 1
                queue.append(v)
    return dist


def components(adj: Adjacency) -> list[list[int]]:
    """Connected components, each sorted, ordered by their smallest agent."""
    return [list(comp) for comp in _components(adj)]


@lru_cache(maxsize=256)
def _components(adj: Adjacency) -> tuple[tuple[int, ...], ...]:
    """Cached: every agent of a team asks the same question about the same graph."""
    return tuple(tuple(comp) for comp in connected_components(adj))


def connected_components(adj: Sequence[Iterable[int]]) -> list[list[int]]:
    """Connected components of the undirected graph whose vertex ``v`` has the neighbours
    ``adj[v]``: each sorted, ordered by their smallest vertex (uncached, for graphs built
    once, such as GACA's task groups and its consensus conflicts)."""
    seen = [False] * len(adj)
    out: list[list[int]] = []
    for start in range(len(adj)):
        if seen[start]:
            continue
        stack, comp = [start], []
        seen[start] = True
        while stack:
            v = stack.pop()
            comp.append(v)
            for u in adj[v]:
                if not seen[u]:
                    seen[u] = True
                    stack.append(u)
        out.append(sorted(comp))
    return out


def is_connected(adj: Adjacency) -> bool:
    return len(components(adj)) <= 1


@lru_cache(maxsize=256)
def diameter(adj: Adjacency) -> int:
    """Largest hop distance between two agents; raises ``ValueError`` if disconnected.

    Cached: each agent of a team derives its timeouts from the diameter of the same graph,
    and an all-pairs BFS per agent was the largest cost of a 20-robot run.
    """
    if not adj:
        return 0
    worst = 0
    for source in range(len(adj)):
        dist = hop_distances(adj, source)
        if min(dist) < 0:
            raise ValueError("the communication graph is disconnected")
        worst = max(worst, max(dist))
    return worst
