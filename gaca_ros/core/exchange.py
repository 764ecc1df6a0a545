"""Decentralized post-consensus exchange (beyond the paper): robots trade tasks pairwise.

Once an allocator has converged, gains remain that no robot can take alone: a task or a
segment that belongs in a neighbour's route, two tasks worth swapping, two route tails
worth exchanging. This module adds a phase after consensus, around *any* allocator behind
the :class:`~gaca_ros.core.interface.Allocator` interface (:class:`ExchangeAgent`,
``make_allocator(..., exchange=True)``).

Protocol, in iterations like GACA's:

More (design notes, measurements): docs/modules.md, ``gaca_ros.core.exchange``.
In a heterogeneous world moves are priced by its objective, every rule kept
(``core.objective_moves``, docs/heterogeneous.md).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from gaca_ros.core.insertion import slot_costs
from gaca_ros.core.interface import UNASSIGNED, AgentState, Allocator
from gaca_ros.core.objective_moves import (best_pair_move, best_placing_move,
                                           best_trading_move, pair_gain)
from gaca_ros.core.refine import refine_route
from gaca_ros.core.topology import Adjacency, world_adjacency
from gaca_ros.core.world import World

#: A move must shorten the total by more than this (float noise cannot cause cycling).
EPS = 1e-9
#: Partner routes a robot considers: owners of the tasks nearest to its own route's nodes
#: and robots whose starts are nearest to its tasks, this many of each per node.
DEFAULT_NEIGHBOURS = 8
#: Longest segment a relocation moves.
MAX_SEGMENT = 8
#: Two routes with at most this many tasks together are re-optimised exactly (Held-Karp
#: over the pair, 2^n subsets), longer pairs by the relocation, swap and tail moves.
EXACT_PAIR = 7
#: A robot with no improving pairwise move re-optimises three routes at once (its own and
#: two partners') exactly when they hold at most this many tasks together (the best of the
#: 3^n divisions, each part in its best order); 0 turns triples off.
EXACT_TRIPLE = 10
#: Proposals per robot and iteration (its best moves with different partners).
PROPOSALS = 1
#: Announce the inner route reordered by 2-opt/or-opt (a robot's own affair, no messages).
REFINE_START = True

Routes = tuple[tuple[int, ...], ...]
#: A priced proposal before it becomes a :class:`Move`: (change of total length, the
#: other robots it involves, the new routes of the proposer and of those robots).
_Found = tuple[float, tuple[int, ...], Routes]


@dataclass(frozen=True)
class Move:
    """``agent`` proposes that it drives ``mine`` and ``partner`` drives ``theirs``; a
    three-route move also names ``(robot, its new route)`` in ``others``."""

    agent: int
    partner: int
    mine: tuple[int, ...]
    theirs: tuple[int, ...]
    others: tuple[tuple[int, tuple[int, ...]], ...] = ()

    def robots(self) -> tuple[int, ...]:
        """Every robot whose route the move sets, proposer first."""
        return (self.agent, self.partner) + tuple(g for g, _ in self.others)

    def new_routes(self) -> tuple[tuple[int, ...], ...]:
        """The routes the move gives to :meth:`robots`, in that order."""
        return (self.mine, self.theirs) + tuple(r for _, r in self.others)


# -- pricing moves ---------------------------------------------------------------------------

def _nodes(world: World) -> np.ndarray:
    """``(N_a + N_t, N_t)``: distance from a path node (agent start ``a`` is row ``a``, task
    ``t`` row ``N_a + t``) to every task. Memoised on the world, shared by its robots."""
    cached = world.__dict__.get("_exchange_nodes")
    if cached is None:
        cached = world.__dict__["_exchange_nodes"] = np.vstack([world.agent_dist,
                                                                world.task_dist])
    return cached


def _near(world: World, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` tasks nearest to every path node, and the ``k`` agent starts nearest to
    every task (memoised on the world)."""
    key = f"_exchange_near_{k}"
    cached = world.__dict__.get(key)
    if cached is None:
        nodes = _nodes(world)
        tasks = np.argsort(nodes, axis=1, kind="stable")[:, :min(k + 1, world.n_tasks)]
        starts = np.argsort(world.agent_dist.T, axis=1, kind="stable")[:, :k]
        cached = world.__dict__[key] = (tasks, starts)
    return cached


def _path(world: World, agent: int, route: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """``(from_nodes, tasks)``: node rows before each position (start first), the tasks."""
    tasks = np.asarray(route, dtype=np.intp)
    return np.concatenate(([agent], world.n_agents + tasks)).astype(np.intp), tasks


def _removal_savings(nodes: np.ndarray, before: np.ndarray, tasks: np.ndarray, n_agents: int,
                     first: np.ndarray, last: np.ndarray) -> np.ndarray:
    """Length saved by cutting positions ``first[c] .. last[c]`` out of a path (the inside
    of the cut block excluded), the path's ``before`` rows and ``tasks`` given."""
    prev = before[first]
    has_next = last + 1 < tasks.size
    nxt = tasks[np.where(has_next, last + 1, 0)]
    rejoin = np.where(has_next, nodes[n_agents + tasks[last], nxt] - nodes[prev, nxt], 0.0)
    return nodes[prev, tasks[first]] + rejoin


def _relocations(world: World, a: int, ra: tuple[int, ...], b: int,
                 rb: tuple[int, ...]) -> tuple[float, Routes | None]:
    """Best move of a segment of ``ra`` (1..MAX_SEGMENT tasks, either way round) into ``rb``;
    ``(delta, (new ra, new rb))`` with ``delta`` the change of total length."""
    if not ra:
        return 0.0, None
    nodes, n = _nodes(world), world.n_agents
    before_a, tasks_a = _path(world, a, ra)
    before_b, tasks_b = _path(world, b, rb)
    first, last = [], []
    for length in range(1, min(MAX_SEGMENT, len(ra)) + 1):
        for i in range(len(ra) - length + 1):
            first.append(i)
            last.append(i + length - 1)
    first_a, last_a = np.array(first), np.array(last)
    saving = _removal_savings(nodes, before_a, tasks_a, n, first_a, last_a)
    heads = np.concatenate((tasks_a[first_a], tasks_a[last_a]))
    tails = np.concatenate((tasks_a[last_a], tasks_a[first_a]))
    after_b = np.append(tasks_b, -1)
    delta = slot_costs(nodes, before_b, after_b, n, heads, tails) - np.tile(saving, 2)
    slot, col = np.unravel_index(int(np.argmin(delta)), delta.shape)
    best = float(delta[slot, col])
    c = col % first_a.size
    segment = list(ra[first_a[c]:last_a[c] + 1])
    if col >= first_a.size:
        segment.reverse()
    new_a = ra[:first_a[c]] + ra[last_a[c] + 1:]
    new_b = rb[:slot] + tuple(segment) + rb[slot:]
    return best, (new_a, new_b)


def _best_insertion(world: World, agent: int, route: tuple[int, ...],
                    tasks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least extra length of inserting each of ``tasks`` into ``route``, and where."""
    nodes = _nodes(world)
    before, path = _path(world, agent, route)
    cost = slot_costs(nodes, before, np.append(path, -1), world.n_agents, tasks, tasks)
    where = np.argmin(cost, axis=0)
    return cost[where, np.arange(tasks.size)], where


def _swaps(world: World, a: int, ra: tuple[int, ...], b: int,
           rb: tuple[int, ...]) -> tuple[float, Routes | None]:
    """Best exchange of one task of ``ra`` with one of ``rb``, each put where it fits best."""
    if not ra or not rb:
        return 0.0, None
    nodes, n = _nodes(world), world.n_agents
    tables = []
    for agent, own, other in ((a, ra, rb), (b, rb, ra)):
        before, path = _path(world, agent, own)
        idx = np.arange(len(own))
        saving = _removal_savings(nodes, before, path, n, idx, idx)
        incoming = np.asarray(other, dtype=np.intp)
        add = np.empty((len(own), len(other)))
        place = np.empty((len(own), len(other)), dtype=np.intp)
        for u in range(len(own)):
            add[u], place[u] = _best_insertion(world, agent, own[:u] + own[u + 1:], incoming)
        tables.append((add - saving[:, None], place))
    (delta_a, place_a), (delta_b, place_b) = tables
    delta = delta_a + delta_b.T  # [u in ra, v in rb]
    u, v = (int(i) for i in np.unravel_index(int(np.argmin(delta)), delta.shape))
    rest_a, rest_b = ra[:u] + ra[u + 1:], rb[:v] + rb[v + 1:]
    new_a = rest_a[:place_a[u, v]] + (rb[v],) + rest_a[place_a[u, v]:]
    new_b = rest_b[:place_b[v, u]] + (ra[u],) + rest_b[place_b[v, u]:]
    return float(delta[u, v]), (new_a, new_b)


def _tail_exchanges(world: World, a: int, ra: tuple[int, ...], b: int,
                    rb: tuple[int, ...]) -> tuple[float, Routes | None]:
    """Best exchange of route tails ``ra[p:]`` and ``rb[q:]``, each kept or reversed."""
    nodes = _nodes(world)
    before_a, tasks_a = _path(world, a, ra)
    before_b, tasks_b = _path(world, b, rb)
    pa, qb = len(ra) + 1, len(rb) + 1
    # cut[p]: the edge into ra[p] (none at p = len(ra)); the new edges run from the node
    # before each cut into the first task of the other route's tail
    cut_a = np.append(nodes[before_a[:-1], tasks_a], 0.0)
    cut_b = np.append(nodes[before_b[:-1], tasks_b], 0.0)
    best: tuple[float, Routes | None] = (0.0, None)
    for reverse in (False, True):
        # the first task of each tail: rb[q] / ra[p] kept, the route's last task reversed
        heads_b = np.full(qb, tasks_b[-1]) if reverse and rb else np.append(tasks_b, 0)
        heads_a = np.full(pa, tasks_a[-1]) if reverse and ra else np.append(tasks_a, 0)
        into_b = np.where(np.arange(qb) < len(rb), nodes[before_a][:, heads_b], 0.0)
        into_a = np.where(np.arange(pa) < len(ra), nodes[before_b][:, heads_a], 0.0)
        delta = into_b + into_a.T - cut_a[:, None] - cut_b[None, :]
        delta[len(ra), len(rb)] = 0.0  # nothing exchanged
        p, q = np.unravel_index(int(np.argmin(delta)), delta.shape)
        if delta[p, q] < best[0]:
            tail_a, tail_b = ra[p:], rb[q:]
            if reverse:
                tail_a, tail_b = tail_a[::-1], tail_b[::-1]
            best = (float(delta[p, q]), (ra[:p] + tail_b, rb[:q] + tail_a))
    return best


def _layers(m: int) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...]:
    """Held-Karp's work plan over ``m`` tasks, by subset size (2..m): every ``(subset S,
    last task j in S)`` of that size and ``S`` without ``j`` (memoised per ``m``)."""
    cached = _LAYERS.get(m)
    if cached is None:
        subsets = np.arange(1 << m)
        size = np.array([int(v).bit_count() for v in subsets])
        plan = []
        for count in range(2, m + 1):  # by size: every subset's smaller ones come first
            layer = subsets[size == count]
            pairs = [(s, j) for j in range(m) for s in layer[(layer >> j) & 1 == 1]]
            ending, last = (np.array(v, dtype=np.intp) for v in zip(*pairs))
            plan.append((ending, last, ending ^ (1 << last)))
        cached = _LAYERS[m] = tuple(plan)
    return cached


_LAYERS: dict[int, tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...]] = {}


def _subset_paths(world: World, agents: Sequence[int],
                  tasks: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Held-Karp over a few ``tasks`` for each of ``agents`` at once: for every subset ``S``
    (bit ``c``: ``tasks[c]``) and last task ``j``, the shortest open path from the agent's
    start through ``S`` ending at ``j``. ``(best[g, S], ends[g, S, j], before[g, S, j])``,
    ``g`` the agent's place in ``agents``, ``before`` the previous task's column."""
    nodes, m = _nodes(world), tasks.size
    inner = nodes[world.n_agents + tasks][:, tasks]  # inner[i, j] = d(tasks[i], tasks[j])
    ends = np.full((len(agents), 1 << m, m), np.inf)
    before = np.full((len(agents), 1 << m, m), -1, dtype=np.intp)
    ends[:, 1 << np.arange(m), np.arange(m)] = nodes[np.asarray(agents, dtype=np.intp)][:, tasks]
    for ending, last, rest in _layers(m):
        total = ends[:, rest] + inner[:, last].T  # [agent, (S, j), previous task i]
        prev = np.argmin(total, axis=2)
        ends[:, ending, last] = np.take_along_axis(total, prev[..., None], axis=2)[..., 0]
        before[:, ending, last] = prev
    best = np.concatenate((np.zeros((len(agents), 1)), ends[:, 1:].min(axis=2)), axis=1)
    return best, ends, before


def _walk_back(ends: np.ndarray, before: np.ndarray, subset: int,
               tasks: np.ndarray) -> tuple[int, ...]:
    """The best path of ``subset`` out of :func:`_subset_paths`' tables."""
    path: list[int] = []
    last = int(np.argmin(ends[subset])) if subset else -1
    while subset:
        path.append(int(tasks[last]))
        last, subset = int(before[subset, last]), subset ^ (1 << last)
    return tuple(reversed(path))


def _best_split(world: World, a: int, ra: tuple[int, ...], b: int,
                rb: tuple[int, ...]) -> tuple[float, Routes | None]:
    """The two routes re-optimised exactly: the best division of their tasks between the
    two robots, each in its best order (every relocation, swap and tail exchange of the
    pair is one of the candidates). For at most :data:`EXACT_PAIR` tasks."""
    tasks = np.array(ra + rb, dtype=np.intp)
    if tasks.size == 0:
        return 0.0, None
    best, ends, before = _subset_paths(world, (a, b), tasks)
    full = (1 << tasks.size) - 1
    total = best[0] + best[1][full ^ np.arange(full + 1)]
    subset = int(np.argmin(total))
    delta = float(total[subset]) - world.route_cost(a, ra) - world.route_cost(b, rb)
    return delta, (_walk_back(ends[0], before[0], subset, tasks),
                   _walk_back(ends[1], before[1], full ^ subset, tasks))


def _divisions(m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every division of ``m`` tasks between three robots, as three subset bit masks per
    division (``3^m`` of them; memoised)."""
    cached = _DIVISIONS.get(m)
    if cached is None:
        digit = (np.arange(3 ** m)[:, None] // 3 ** np.arange(m)) % 3
        bits = 1 << np.arange(m)
        cached = _DIVISIONS[m] = ((digit == 0) @ bits, (digit == 1) @ bits, (digit == 2) @ bits)
    return cached


_DIVISIONS: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def _best_triple(world: World, robots: tuple[int, int, int],
                 routes: Routes) -> tuple[float, Routes | None]:
    """Three routes re-optimised exactly, as :func:`_best_split` does two: the best
    division of their tasks between the three robots, each part in its best order. For at
    most :data:`EXACT_TRIPLE` tasks."""
    tasks = np.array(sum(routes, ()), dtype=np.intp)
    if tasks.size == 0:
        return 0.0, None
    best, ends, before = _subset_paths(world, robots, tasks)
    parts = _divisions(tasks.size)
    total = best[0][parts[0]] + best[1][parts[1]] + best[2][parts[2]]
    k = int(np.argmin(total))
    delta = float(total[k]) - sum(world.route_cost(g, r) for g, r in zip(robots, routes))
    return delta, tuple(_walk_back(ends[g], before[g], int(parts[g][k]), tasks)
                        for g in range(3))


def _triple_moves(world: World, routes: Sequence[Sequence[int]], agent: int,
                  near: Sequence[int], memo: dict[Any, Any]) -> list[_Found]:
    """``agent``'s improving exact re-optimisations with two of its ``near`` partners
    (``(delta, (b, c), new routes)``); ``memo`` keeps each triple's result while its three
    routes stay the same (the robot's own cache: most routes survive an iteration)."""
    found: list[_Found] = []
    for i, b in enumerate(near):
        for c in near[i + 1:]:
            three = (tuple(routes[agent]), tuple(routes[b]), tuple(routes[c]))
            if sum(map(len, three)) > EXACT_TRIPLE:
                continue
            key = (agent, b, c, three)
            if key not in memo:
                memo[key] = _best_triple(world, (agent, b, c), three)
            delta, new = memo[key]
            if new is not None and delta < -EPS:
                found.append((delta, (b, c), new))
    return found


def partners(world: World, routes: Sequence[Sequence[int]], agent: int,
             candidates: Iterable[int], k: int = DEFAULT_NEIGHBOURS) -> list[int]:
    """Routes worth pricing moves with: owners of the tasks nearest to ``agent``'s start
    and tasks, and robots whose starts are nearest to its tasks (granular neighbourhood:
    moves between far-apart routes never pay)."""
    allowed = set(candidates) - {agent}
    owner = np.full(world.n_tasks, UNASSIGNED, dtype=np.int64)
    for g, route in enumerate(routes):
        owner[list(route)] = g
    near_tasks, near_starts = _near(world, k)
    rows = np.concatenate(([agent], world.n_agents + np.asarray(routes[agent], dtype=np.intp)))
    found = set(owner[near_tasks[rows].ravel()].tolist())
    if routes[agent]:
        found |= set(near_starts[list(routes[agent])].ravel().tolist())
    return sorted(found & allowed)


def propose(world: World, routes: Sequence[Sequence[int]], agent: int,
            candidates: Iterable[int], k: int | None = None,
            limit: int | None = None, memo: dict[Any, Any] | None = None) -> tuple[Move, ...]:
    """``agent``'s improving moves with nearby routes of ``routes``, best first: for each
    partner the best relocation (either way), swap or tail exchange, priced on both
    routes' true lengths; the ``limit`` best partners' moves (ties: lower partner), each
    completed by reordering both new routes with 2-opt/or-opt, which only shortens them.
    Several proposals let a robot whose best move loses to a better one still trade.
    With no pairwise move, the best exact re-optimisations of three small routes
    (:func:`_triple_moves`, ``memo`` the robot's cache of them)."""
    k = DEFAULT_NEIGHBOURS if k is None else k
    limit = PROPOSALS if limit is None else limit
    mine = tuple(routes[agent])
    if not world.homogeneous:
        return _propose_scored(world, routes, agent, partners(world, routes, agent,
                                                              candidates, k), limit)
    found: list[_Found] = []
    near = partners(world, routes, agent, candidates, k)
    for b in near:
        theirs = tuple(routes[b])
        if len(mine) + len(theirs) <= EXACT_PAIR:
            options = [_best_split(world, agent, mine, b, theirs)]
        else:
            options = [_relocations(world, agent, mine, b, theirs),
                       _swap_back(_relocations(world, b, theirs, agent, mine)),
                       _swaps(world, agent, mine, b, theirs),
                       _tail_exchanges(world, agent, mine, b, theirs)]
        best = min(((delta, k, new) for k, (delta, new) in enumerate(options)
                    if new is not None), default=None)
        if best is not None and best[0] < -EPS:
            found.append((best[0], (b,), best[2]))
    if not found and EXACT_TRIPLE:
        found = _triple_moves(world, routes, agent, near, {} if memo is None else memo)
    found.sort(key=lambda item: (item[0], item[1]))
    return tuple(_completed(world, agent, others, new) for _, others, new in found[:limit])


def _completed(world: World, agent: int, others: tuple[int, ...], new: Routes) -> Move:
    """The move giving ``new`` to ``agent`` and ``others``; pairs' routes reordered by
    2-opt/or-opt (a triple's are already in their best order)."""
    if len(others) == 1:
        return Move(agent, others[0], tuple(refine_route(world, agent, new[0])),
                    tuple(refine_route(world, others[0], new[1])))
    return Move(agent, others[0], new[0], new[1], ((others[1], new[2]),))


def _propose_scored(world: World, routes: Sequence[Sequence[int]], agent: int,
                    near: Sequence[int], limit: int) -> tuple[Move, ...]:
    """:func:`propose` for a heterogeneous world: with each partner, the cheapest move that
    places a task no route holds, else the best move priced by the world's objective,
    feasibility kept (``core.objective_moves``): a pair move, or a trade of one of the
    pair's tasks for one no route holds; placing moves first (more placed is better,
    ``schedule.allocation_key``)."""
    free = unplaced(world, routes)
    found = []
    for b in near:
        if free:
            gain, new = best_placing_move(world, agent, routes[agent], b, routes[b], free)
            if new is not None:
                found.append((-1, -gain, b, new))
                continue
        gain, new = max(best_pair_move(world, agent, routes[agent], b, routes[b]),
                        best_trading_move(world, agent, routes[agent], b, routes[b], free),
                        key=lambda priced: priced[0])
        if new is not None and gain > EPS:
            found.append((0, -gain, b, new))
    found.sort(key=lambda item: item[:3])
    return tuple(Move(agent, b, new[0], new[1]) for *_, b, new in found[:limit])


def unplaced(world: World, routes: Sequence[Sequence[int]]) -> list[int]:
    """The tasks no route holds (a heterogeneous world may leave some out)."""
    held = {t for r in routes for t in r}
    return [t for t in range(world.n_tasks) if t not in held]


def _swap_back(priced: tuple[float, Routes | None]) -> tuple[float, Routes | None]:
    """A move priced from the partner's side, with its two routes put in (mine, theirs)."""
    delta, new = priced
    return delta, None if new is None else (new[1], new[0])


def saving(world: World, routes: Sequence[Sequence[int]], move: Move) -> float | None:
    """How much ``move`` shortens ``routes``; ``None`` unless it is valid: two different
    agents, the same tasks before and after, and a saving above :data:`EPS`. On a
    heterogeneous world the change of its objective, and a move may also add one task no
    route holds (:func:`placed_by`; any feasible such move is valid, whatever it costs) or
    trade one of theirs for such a task (:func:`traded_in`)."""
    a, b = move.agent, move.partner
    robots = move.robots()
    if len(set(robots)) != len(robots) or not all(0 <= g < len(routes) for g in robots[1:]):
        return None
    if move.others and not world.homogeneous:
        return None
    placing = placed_by(world, routes, move)
    if placing is None and traded_in(world, routes, move) is None and (
            sorted(t for r in move.new_routes() for t in r)
            != sorted(t for g in robots for t in routes[g])):
        return None
    if not world.homogeneous:  # priced by the objective; -inf when a rule would break
        gain = pair_gain(world, a, routes[a], b, routes[b], move.mine, move.theirs)
        return gain if gain > (-math.inf if placing is not None else EPS) else None
    gain = sum(world.route_cost(g, routes[g]) - world.route_cost(g, r)
               for g, r in zip(robots, move.new_routes()))
    return gain if gain > EPS else None


def placed_by(world: World, routes: Sequence[Sequence[int]], move: Move) -> int | None:
    """The task ``move`` adds to its two routes when it holds theirs plus exactly one task
    no route holds (a heterogeneous world's placing move), else ``None``."""
    if world.homogeneous:
        return None
    before = tuple(routes[move.agent]) + tuple(routes[move.partner])
    after = move.mine + move.theirs
    extra = set(after) - set(before)
    if len(after) != len(before) + 1 or len(set(after)) != len(after) or len(extra) != 1:
        return None
    return _free_task(world, routes, extra.pop())


def traded_in(world: World, routes: Sequence[Sequence[int]], move: Move) -> int | None:
    """The task no route holds that ``move`` brings into its two routes in place of one
    of theirs (a heterogeneous world's trade), else ``None``."""
    if world.homogeneous:
        return None
    before = tuple(routes[move.agent]) + tuple(routes[move.partner])
    after = move.mine + move.theirs
    extra = set(after) - set(before)
    if len(after) != len(before) or len(set(after)) != len(after) or len(extra) != 1:
        return None
    return _free_task(world, routes, extra.pop())


def _free_task(world: World, routes: Sequence[Sequence[int]], task: int) -> int | None:
    """``task`` when it is one of the world's and no route holds it."""
    if not 0 <= task < world.n_tasks or any(task in r for r in routes):
        return None
    return task


def resolve(world: World, routes: Routes, moves: Mapping[int, Sequence[Move]],
            participants: frozenset[int]) -> tuple[Routes, list[Move]]:
    """One iteration's commit: the valid proposals of every agent, those placing a task
    first (a heterogeneous world's, by :func:`placed_by`), then by decreasing saving (ties:
    lower proposer, then its own order), each accepted unless a route it touches was already
    touched or the task it places (or trades in) already placed; the new routes and the
    accepted moves."""
    priced = []
    for agent in sorted(moves):
        for rank, move in enumerate(moves[agent]):
            if move.agent != agent or not participants.issuperset(move.robots()[1:]):
                continue
            gain = saving(world, routes, move)
            if gain is not None:
                placing = placed_by(world, routes, move)
                entering = placing if placing is not None else traded_in(world, routes, move)
                priced.append((placing is None, -gain, agent, rank, entering, move))
    new = list(routes)
    touched: set[int] = set()
    placed: set[int] = set()
    accepted = []
    for *_, entering, move in sorted(priced, key=lambda item: item[:4]):
        if touched.intersection(move.robots()) or entering in placed:
            continue
        if entering is not None:
            placed.add(entering)
        touched.update(move.robots())
        for g, route in zip(move.robots(), move.new_routes()):
            new[g] = route
        accepted.append(move)
    return tuple(new), accepted


def digest(routes: Routes, participants: frozenset[int]) -> str:
    """Short name of an allocation (and who takes part), carried by proposals."""
    text = json.dumps([sorted(participants), [list(r) for r in routes]])
    return hashlib.sha1(text.encode()).hexdigest()[:16]


def is_partition(routes: Routes, n_tasks: int, *, complete: bool = True) -> bool:
    """Every task in exactly one route; at most one when not ``complete`` (a heterogeneous
    world may leave tasks out)."""
    tasks = [t for r in routes for t in r]
    return len(set(tasks)) == len(tasks) and (len(tasks) == n_tasks or not complete)


# -- the wrapper -----------------------------------------------------------------------------

@dataclass(frozen=True)
class _Announcement:
    step: int
    route: tuple[int, ...]


class ExchangeAgent:
    """Runs ``inner`` to convergence, then the exchange phase (module docstring).

    Implements :class:`~gaca_ros.core.interface.Allocator`; every state is the inner
    allocator's with an ``exchange`` entry added to its payload, and received states reach
    the inner allocator unchanged (it ignores the entry).
    """

    def __init__(self, inner: Allocator, world: World, *, adjacency: Adjacency | None = None,
                 neighbours: int | None = None) -> None:
        neighbours = DEFAULT_NEIGHBOURS if neighbours is None else neighbours
        if not (isinstance(neighbours, int) and neighbours >= 1):
            raise ValueError("exchange neighbours must be a positive integer")
        self.inner = inner
        self.world = world
        self.agent_id = inner.agent_id
        self.neighbours = neighbours
        adj = world_adjacency(world) if adjacency is None else adjacency
        self._heard_from = frozenset(adj[self.agent_id]) - {self.agent_id}
        # what agent m says is worth forwarding only to neighbours m cannot reach itself
        self._forward = frozenset(m for m in range(world.n_agents)
                                  if not self._heard_from <= (adj[m] | {m}))
        self._step = 0
        self._announced: dict[int, _Announcement] = {}
        self._base: str | None = None  # digest of X_0
        self._routes: Routes | None = None  # X_{k-1}, None outside the phase
        self._participants: frozenset[int] = frozenset()
        self._iteration = 0
        self._digest = ""
        self._previous: tuple[int, str] = (0, "")  # (iteration, digest) committed last
        self._done = False
        # (iteration, digest of the routes it applies to) -> agent -> its proposals
        self._store: dict[tuple[int, str], dict[int, tuple[Move, ...]]] = {}
        self.accepted: list[tuple[int, Move]] = []  # (iteration, move), for inspection
        self.refine_start = REFINE_START
        self._own_route: tuple[tuple[int, ...], tuple[int, ...]] | None = None  # (inner, refined)
        self._memo: dict[Any, Any] = {}  # this robot's priced triples (propose)

    # ----------------------------------------------------------------- Allocator API
    def local_step(self) -> None:
        self._step += 1
        self.inner.local_step()
        own = tuple(self.inner.route())
        if self.refine_start and (self._own_route is None or self._own_route[0] != own):
            self._own_route = (own, tuple(refine_route(self.world, self.agent_id, own)))
        announced = self._own_route[1] if self._own_route is not None else own
        self._announced[self.agent_id] = _Announcement(self._step, announced)
        if self._routes is not None and not self._done:
            slot = self._store.setdefault((self._iteration, self._digest), {})
            if self.agent_id not in slot:
                slot[self.agent_id] = propose(self.world, self._routes, self.agent_id,
                                              self._participants, self.neighbours,
                                              memo=self._memo)

    def outgoing_state(self) -> AgentState:
        state = self.inner.outgoing_state()
        keys = [(self._iteration, self._digest), self._previous]
        moves = []
        for key in dict.fromkeys(keys):
            for agent, move in sorted(self._store.get(key, {}).items()):
                if agent == self.agent_id or agent in self._forward:
                    moves.append(_moves_to_wire(key, agent, move))
        routes = [{"agent": m, "step": ann.step, "tasks": list(ann.route)}
                  for m, ann in sorted(self._announced.items())
                  if m == self.agent_id or m in self._forward]
        extra = {"active": self._routes is not None, "iteration": self._iteration,
                 "digest": self._digest, "routes": routes, "moves": moves}
        return dataclasses.replace(state, done=self.converged(),
                                   payload={**state.payload, "exchange": extra})

    def incoming_states(self, states: Sequence[AgentState]) -> None:
        self.inner.incoming_states(states)
        for state in states:
            if state.sender in self._heard_from and "exchange" in state.payload:
                self._absorb(state.payload["exchange"])
        self._sync()
        while self._ready():
            self._commit()

    def converged(self) -> bool:
        return self.inner.converged() and self._done

    def route(self) -> list[int]:
        if self._routes is None:
            return list(self.inner.route())
        return list(self._routes[self.agent_id])

    def believed_owners(self) -> np.ndarray:
        if self._routes is None:
            return self.inner.believed_owners()
        owners = np.full(self.world.n_tasks, UNASSIGNED, dtype=np.int64)
        for agent, route in enumerate(self._routes):
            owners[list(route)] = agent
        return owners

    # ------------------------------------------------------------------ internals
    def _absorb(self, extra: Mapping[str, Any]) -> None:
        for item in extra["routes"]:
            agent, step = int(item["agent"]), int(item["step"])
            held = self._announced.get(agent)
            if agent != self.agent_id and (held is None or step > held.step):
                self._announced[agent] = _Announcement(step, tuple(int(t)
                                                                   for t in item["tasks"]))
        for item in extra["moves"]:
            key = (int(item["iteration"]), str(item["digest"]))
            agent = int(item["agent"])
            self._store.setdefault(key, {}).setdefault(agent, _moves_from_wire(agent, item))

    def _live(self) -> frozenset[int]:
        live = getattr(self.inner, "live_agents", None)
        return frozenset(range(self.world.n_agents)) if live is None else frozenset(live())

    def _sync(self) -> None:
        """Enter, leave or restart the phase from the inner state and the announcements."""
        if not self.inner.converged():
            self._leave()
            return
        participants = self._live()
        if not participants <= set(self._announced):
            self._leave()
            return
        routes = tuple(self._announced[m].route if m in participants else ()
                       for m in range(self.world.n_agents))
        base = digest(routes, participants)
        if base == self._base:
            return
        self._base, self._participants = base, participants
        self._routes, self._iteration, self._digest = routes, 1, base
        self._previous = (0, "")
        self._done = not is_partition(routes, self.world.n_tasks,
                                      complete=self.world.homogeneous)
        if self._done:
            self._routes = None  # the inner allocators disagree: keep their routes
        self._store = {key: moves for key, moves in self._store.items() if key[1] == base}

    def _leave(self) -> None:
        self._base, self._routes, self._done = None, None, False
        self._iteration, self._digest, self._previous = 0, "", (0, "")

    def _ready(self) -> bool:
        if self._routes is None or self._done:
            return False
        held = self._store.get((self._iteration, self._digest), {})
        return self._participants <= set(held)

    def _commit(self) -> None:
        assert self._routes is not None
        key = (self._iteration, self._digest)
        moves = {m: move for m, move in self._store[key].items() if m in self._participants}
        routes, accepted = resolve(self.world, self._routes, moves, self._participants)
        self.accepted += [(self._iteration, move) for move in accepted]
        if not accepted:
            self._done = True
            return
        self._routes = routes
        self._previous = key
        self._iteration += 1
        self._digest = digest(routes, self._participants)
        self._store = {k: v for k, v in self._store.items()
                       if k in (key, (self._iteration, self._digest))}


def _moves_to_wire(key: tuple[int, str], agent: int,
                   moves: Sequence[Move]) -> dict[str, Any]:
    return {"agent": agent, "iteration": key[0], "digest": key[1],
            "proposals": [_move_to_wire(m) for m in moves]}


def _move_to_wire(move: Move) -> dict[str, Any]:
    out: dict[str, Any] = {"partner": move.partner, "mine": list(move.mine),
                           "theirs": list(move.theirs)}
    if move.others:  # three-route moves only: pairs' states stay as they were
        out["others"] = [{"agent": g, "tasks": list(r)} for g, r in move.others]
    return out


def _moves_from_wire(agent: int, item: Mapping[str, Any]) -> tuple[Move, ...]:
    return tuple(Move(agent, int(p["partner"]), tuple(int(t) for t in p["mine"]),
                      tuple(int(t) for t in p["theirs"]),
                      tuple((int(o["agent"]), tuple(int(t) for t in o["tasks"]))
                            for o in p.get("others", ())))
                 for p in item["proposals"])
