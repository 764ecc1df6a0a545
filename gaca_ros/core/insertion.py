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
    by the rows of the two edges it makes, so this class keeps the table (one row per edge,
    numbered in order of making, with their path order alongside), each task's least
    detour (:attr:`least`) and the row holding it. Only a task whose least was on the cut
    edge and is not beaten by a new edge rescans the table. Rows keep their numbers when
    later edges move down, so an insertion renumbers nothing. Every row is
    the very expression :func:`insertion_geometry` evaluates and a tie goes to the earliest
    position (the least ``(detour, position)`` pair), so scores and positions are
    bit-for-bit those of :func:`gaca_ros.core.cbba.agent.minsum_scores`. The array
    operations per insertion are few and fixed: at a few hundred tasks their count, not
    their length, is the cost.
    """

    def __init__(self, start_to_task: np.ndarray, task_dist: np.ndarray,
                 path: Sequence[int]) -> None:
        self._start, self._dist = start_to_task, task_dist
        self.path = list(path)
        _, detour, _ = insertion_geometry(start_to_task, task_dist, self.path)
        edges, n_tasks = detour.shape
        self._rows = np.empty((edges + n_tasks, n_tasks))  # room for every insertion
        self._rows[:edges] = detour
        self._order = np.arange(edges + n_tasks)  # row of each path position
        self._edges = edges  # positions in use: len(path) + 1
        self._row = np.argmin(detour, axis=0)  # of each task's least (so far row = position)
        #: Each task's least detour (read-only; NaN for a task on the path).
        self.least = detour[self._row, np.arange(n_tasks)]
        self._drop(self.path)

    def _drop(self, tasks: Sequence[int] | int) -> None:
        """Stop tracking tasks now on the path: their least detour is NaN (no comparison
        holds, so no new row updates it) and their row none (no cut rescans them). Kept,
        each new edge next to them would tie their zero detour and be rescanned."""
        self.least[tasks], self._row[tasks] = np.nan, -1

    def scores(self, tasks: np.ndarray | slice = slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """``(score, position)`` of ``tasks`` (default: all), as ``cbba.minsum_scores`` on
        :attr:`path` (NaN for a task on the path); valid until the next :meth:`insert`."""
        rank = np.empty(self._edges, dtype=np.intp)
        rank[self._order[:self._edges]] = np.arange(self._edges)
        return -self.least[tasks], rank[self._row[tasks]]

    def position(self, task: int) -> int:
        """The earliest path position of ``task``'s least detour (as :meth:`scores`)."""
        return int((self._order[:self._edges] == self._row[task]).argmax())

    def _edge_row(self, before: int | None, after: int | None, out: np.ndarray) -> None:
        """Detours of every task into the edge ``before -> after`` (``None``: the start /
        the open end) into ``out``, with :func:`insertion_geometry`'s operations in its
        order (``reach + (onward - leg)``; addition commutes exactly)."""
        reach = self._start if before is None else self._dist[before]
        if after is None:
            np.add(reach, 0.0, out=out)
        else:
            leg = self._start[after] if before is None else self._dist[before, after]
            np.subtract(self._dist[after], leg, out=out)
            np.add(reach, out, out=out)
        np.maximum(out, 0.0, out=out)

    def insert(self, position: int, task: int) -> None:
        """Put ``task`` into the path before ``path[position]`` (append at the end).

        The cut edge's row becomes the first new edge (position ``position``), the second
        new edge (``position + 1``) takes a fresh row and every later edge moves one down.
        A task compares its least detour with the two new rows: below it they are its new
        least (on the cut edge or not: no other edge was below it), on an exact tie they win
        where the old best lies after them, and a task whose least was on the cut edge and
        is not beaten rescans the table.
        """
        before = self.path[position - 1] if position > 0 else None
        after = self.path[position] if position < len(self.path) else None
        self.path.insert(position, task)
        self._drop(task)
        made, order = self._edges, self._order
        cut = int(order[position])
        self._edges += 1
        first, second = self._rows[cut], self._rows[made]
        self._edge_row(before, task, first)
        self._edge_row(task, after, second)
        order[position + 2:made + 1] = order[position + 1:made]  # numpy copies overlaps
        order[position + 1] = made
        row, least = self._row, self.least
        lost = row == cut  # least detour on the cut edge
        pick_second = second < first  # a tie goes to the earlier edge
        new = np.where(pick_second, second, first)
        better = new < least  # on a lost task too: every other edge was no better
        tied = new == least
        if np.count_nonzero(tied):
            rank = np.empty(made + 1, dtype=np.intp)
            rank[order[:made + 1]] = np.arange(made + 1)
            cols = tied.nonzero()[0]
            better[cols[rank[row[cols]] > position + 1]] = True  # old best after the new
        np.copyto(least, new, where=better)
        np.copyto(row, np.where(pick_second, made, cut), where=better)
        # the cut edge was the least and the new ones are not below it: rescan the table
        cols = (lost > better).nonzero()[0]
        if cols.size:
            rows = order[:made + 1]
            table = self._rows[rows[:, None], cols]  # in path order
            at = table.argmin(axis=0)
            row[cols] = rows[at]
            least[cols] = table[at, np.arange(cols.size)]
