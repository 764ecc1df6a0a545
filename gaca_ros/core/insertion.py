"""Inserting tasks into open paths: the geometry CBBA's bundles, the oracle's heuristic and
the exchange phase all price moves with.

A path is a start followed by tasks; it is open (no return leg), so inserting a task
before ``path[n]`` replaces the edge into ``path[n]`` by two, and appending adds one edge.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np


def insertion_detours(reach: np.ndarray, onward: np.ndarray, legs: np.ndarray) -> np.ndarray:
    """Extra length of inserting tasks into slots: ``reach + (onward - legs)``.

    Row ``s`` is a slot between a node ``a`` and its successor ``b`` (or the open end):
    ``reach[s, c] = d(a, c)``, ``onward[s, c] = d(c, b)`` and ``legs[s] = d(a, b)``, with
    ``onward`` and ``legs`` zero at an open end (nothing to rejoin). One expression in one
    order, so every caller gets the same floating-point values.
    """
    return reach + (onward - legs[:, None])


def slot_costs(nodes: np.ndarray, before: np.ndarray, after: np.ndarray, n_agents: int,
               heads: np.ndarray, tails: np.ndarray) -> np.ndarray:
    """``(slots, blocks)``: extra length of putting each block ``heads[c] .. tails[c]`` (its
    inside excluded) between ``before[s]`` and ``after[s]`` (``-1``: the open end).

    ``nodes`` holds the distance from every path node (agent start ``a`` is row ``a``, task
    ``t`` row ``n_agents + t``) to every task; a single task is a block with ``heads ==
    tails``. The exchange phase prices its moves and the oracle's heuristic its insertions
    with it."""
    inner = after >= 0
    nxt = np.where(inner, after, 0)
    onward = np.where(inner[:, None], nodes[n_agents + tails][:, nxt].T, 0.0)
    legs = np.where(inner, nodes[before, nxt], 0.0)
    return insertion_detours(nodes[before][:, heads], onward, legs)


def insertion_geometry(
    start_to_task: np.ndarray,
    task_dist: np.ndarray,
    path: Sequence[int],
    tasks: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distances for inserting each of ``tasks`` (default: all) at every path position.

    Position ``n`` means "before ``path[n]``" and ``n = len(path)`` appends. Returns
    ``(reach, detour, prefix)``: ``reach[n, c]`` is the distance from the node before
    position ``n`` (the start for ``n = 0``) to ``tasks[c]``; ``detour[n, c]`` the increase
    in path length, never negative (clipped against rounding); ``prefix[n]`` the path length
    up to the node before position ``n``. All arrays have ``len(path) + 1`` rows.
    """
    cols = slice(None) if tasks is None else np.asarray(tasks, dtype=np.intp)
    start_row = start_to_task[cols][None, :]
    if not path:
        return start_row, start_row.copy(), np.zeros(1)
    p = np.asarray(path, dtype=np.intp)
    from_path = task_dist[p][:, cols]
    reach = np.vstack((start_row, from_path))
    legs = np.concatenate(([start_to_task[p[0]]], task_dist[p[:-1], p[1:]]))
    onward = np.vstack((from_path, np.zeros((1, start_row.shape[1]))))
    detour = np.maximum(insertion_detours(reach, onward, np.append(legs, 0.0)), 0.0)
    prefix = np.concatenate(([0.0], np.cumsum(legs)))
    return reach, detour, prefix


class MinsumDetours:
    """CBBA's min-sum insertion scores for a path that only grows, kept up to date.

    Bundle building inserts one task at a time and rescores every task; recomputing the
    whole ``(len(path) + 1, N_t)`` detour table each time made phase 1 quadratic in the
    bundle. An insertion at position ``p`` only replaces the table row of the edge it cuts
    by the rows of the two edges it makes, so this class keeps the rows (one per edge, in
    insertion order), each task's least detour and the row holding it, and touches only
    the tasks whose least detour was on the cut edge. Every row is the very expression
    :func:`insertion_geometry` evaluates and ties still go to the earliest position, so the
    scores and positions are bit-for-bit those of :func:`gaca_ros.core.cbba.agent.minsum_scores`.
    """

    def __init__(self, start_to_task: np.ndarray, task_dist: np.ndarray,
                 path: Sequence[int]) -> None:
        self._start, self._dist = start_to_task, task_dist
        self.path = list(path)
        _, detour, _ = insertion_geometry(start_to_task, task_dist, self.path)
        n_tasks = start_to_task.shape[0]
        self._rows = np.empty((detour.shape[0] + n_tasks, n_tasks))  # room for every insert
        self._rows[:detour.shape[0]] = detour
        self._used = detour.shape[0]
        self._order = list(range(detour.shape[0]))  # row per path position
        self._position = np.arange(self._rows.shape[0])  # path position per row
        self._best_row = np.argmin(detour, axis=0)
        self._best = detour[self._best_row, np.arange(n_tasks)]

    def scores(self, tasks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(score, position)`` of ``tasks``, as ``cbba.minsum_scores`` on :attr:`path`."""
        return -self._best[tasks], self._position[self._best_row[tasks]]

    def _edge_row(self, before: int | None, after: int | None) -> np.ndarray:
        """Detours of every task into the edge ``before -> after`` (``None``: the start /
        the open end), with :func:`insertion_geometry`'s operations in its order."""
        reach = self._start if before is None else self._dist[before]
        if after is None:
            return np.maximum(reach + 0.0, 0.0)
        leg = self._start[after] if before is None else self._dist[before, after]
        return np.maximum(reach + (self._dist[after] - leg), 0.0)

    def insert(self, position: int, task: int) -> None:
        """Put ``task`` into the path before ``path[position]`` (append at the end)."""
        before = self.path[position - 1] if position > 0 else None
        after = self.path[position] if position < len(self.path) else None
        self.path.insert(position, task)
        cut = self._order[position]
        made = self._used
        self._used += 1
        self._rows[cut] = self._edge_row(before, task)  # same position as the cut edge
        self._rows[made] = self._edge_row(task, after)
        self._order.insert(position + 1, made)
        self._position[self._order[position + 1:]] = np.arange(position + 1, len(self._order))
        lost = np.flatnonzero(self._best_row == cut)
        for row in (cut, made):
            value = self._rows[row]
            better = (value < self._best) | ((value == self._best)
                                             & (self._position[row]
                                                < self._position[self._best_row]))
            self._best_row[better], self._best[better] = row, value[better]
        if lost.size:
            order = np.asarray(self._order)
            table = self._rows[order][:, lost]
            first = np.argmin(table, axis=0)
            self._best_row[lost] = order[first]
            self._best[lost] = table[first, np.arange(lost.size)]
