"""GACA preprocessing (paper Section 4.1, Steps 1-4): tasks grouped into path segments.

Every agent runs this identically and independently (it needs only task positions), so
it must be deterministic: every tie is broken towards the lowest task index, and edges
are compared by ``(weight, low end, high end)``.

The steps are separate functions over plain data (edge sets and a distance matrix) so
each can be tested on hand-built graphs, including cases Step 1 cannot produce itself.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from gaca_ros.core.topology import connected_components

Edge = tuple[int, int]


def _edge(a: int, b: int) -> Edge:
    return (a, b) if a < b else (b, a)


def nearest_neighbor_edges(dist: np.ndarray) -> set[Edge]:
    """Step 1: each task links to its nearest other task; mutual picks merge into one edge.

    ``np.argmin`` returns the first minimum, so equidistant neighbours resolve to the
    lowest index, which also rules out nearest-neighbour cycles longer than two. An
    infinite distance is no link: a task whose every neighbour is that far stays alone (a
    heterogeneous world's pairs no robot can do together, ``core.gaca.hetero``).
    """
    n = dist.shape[0]
    if n < 2:
        return set()
    masked = dist.astype(float, copy=True)
    np.fill_diagonal(masked, np.inf)
    nearest = np.argmin(masked, axis=1)
    return {_edge(j, int(k)) for j, k in enumerate(nearest) if np.isfinite(masked[j, k])}


def _adjacency(n: int, edges: set[Edge]) -> list[set[int]]:
    adj: list[set[int]] = [set() for _ in range(n)]
    for a, b in edges:
        adj[a].add(b)
        adj[b].add(a)
    return adj


def resolve_conflicts(edges: set[Edge], dist: np.ndarray) -> set[Edge]:
    """Step 2: remove the heaviest edge at any vertex of degree > 2 until none is left.

    A removal that isolates a vertex reroutes it with one new edge to the nearest task of
    degree one (if any exists); that edge cannot create a conflict or a loop.
    """
    n = dist.shape[0]
    edges = set(edges)
    adj = _adjacency(n, edges)
    while True:
        conflict = [v for v in range(n) if len(adj[v]) > 2]
        if not conflict:
            return edges
        incident = {_edge(v, u) for v in conflict for u in adj[v]}
        a, b = max(incident, key=lambda e: (dist[e[0], e[1]], -e[0], -e[1]))
        edges.discard((a, b))
        adj[a].discard(b)
        adj[b].discard(a)
        for v in (a, b):
            if adj[v]:
                continue
            ends = [u for u in range(n) if u != v and len(adj[u]) == 1
                    and np.isfinite(dist[v, u])]
            if ends:
                u = min(ends, key=lambda t: (dist[v, t], t))
                edges.add(_edge(u, v))
                adj[u].add(v)
                adj[v].add(u)


def open_loops(edges: set[Edge], dist: np.ndarray) -> set[Edge]:
    """Step 3: in every closed loop (a component where all degrees are two) remove the
    heaviest edge, leaving an open path with two distinct endpoints."""
    n = dist.shape[0]
    edges = set(edges)
    adj = _adjacency(n, edges)
    for comp in connected_components(adj):
        if len(comp) >= 3 and all(len(adj[v]) == 2 for v in comp):
            loop = {_edge(v, u) for v in comp for u in adj[v]}
            edges.discard(max(loop, key=lambda e: (dist[e[0], e[1]], -e[0], -e[1])))
    return edges


def paths_from_edges(n: int, edges: set[Edge]) -> list[list[int]]:
    """Step 4: each component of a graph of simple paths becomes an ordered route.

    A route starts at its lower-index endpoint; routes are ordered by their smallest task,
    so group ``l`` (0-based) is the same group on every agent.
    """
    adj = _adjacency(n, edges)
    degree = defaultdict(int, {v: len(adj[v]) for v in range(n)})
    if any(d > 2 for d in degree.values()):
        raise ValueError("graph still has a vertex of degree > 2; run resolve_conflicts")
    routes: list[list[int]] = []
    for comp in connected_components(adj):
        ends = [v for v in comp if degree[v] <= 1]
        if not ends:
            raise ValueError(f"component {comp} is a closed loop; run open_loops")
        route, prev = [min(ends)], -1
        while len(route) < len(comp):
            nxt = next(u for u in sorted(adj[route[-1]]) if u != prev)
            prev = route[-1]
            route.append(nxt)
        routes.append(route)
    routes.sort(key=min)
    return routes


def group_tasks(dist: np.ndarray, starts: np.ndarray | None = None) -> list[list[int]]:
    """Steps 1-4 on a task-to-task distance matrix: the initial unassigned groups.

    With ``starts`` (the ``(N_a, N_t)`` start-to-task distances) the groups are also cut
    where a robot starts (:func:`cut_at_starts`), before Step 4 orders them.
    """
    n = dist.shape[0]
    edges = nearest_neighbor_edges(dist)
    edges = resolve_conflicts(edges, dist)
    edges = open_loops(edges, dist)
    if starts is not None:
        edges = cut_at_starts(edges, dist, starts)
    return paths_from_edges(n, edges)


def cut_at_starts(edges: set[Edge], dist: np.ndarray, starts: np.ndarray) -> set[Edge]:
    """Agent-aware grouping (the paper's future work): drop every group edge ``(j, k)``
    that some robot start lies *between*, nearer to both ``j`` and ``k`` than they are to
    each other (the edge's lune holds a start). A robot there enters the group in the
    middle anyway; cut there, the group offers it two ends instead of a split."""
    if not edges or starts.shape[0] == 0:
        return set(edges)
    pairs = sorted(edges)
    a = np.array([e[0] for e in pairs])
    b = np.array([e[1] for e in pairs])
    inside = (starts[:, a] < dist[a, b]) & (starts[:, b] < dist[a, b])
    return {e for e, cut in zip(pairs, inside.any(axis=0)) if not cut}
