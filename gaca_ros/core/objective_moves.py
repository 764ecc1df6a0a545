"""Local-search moves priced by a heterogeneous world's objective, feasibility kept.

The paper's refinement and exchange price moves by edge arithmetic on path lengths
(``core.refine``, ``core.exchange``), which holds for homogeneous distance worlds only:
with windows, durations, speeds or the time and makespan objectives a move changes every
later finish of a route. Here every candidate route is priced whole by
:func:`~gaca_ros.core.schedule.route_score` (``inf`` when it breaks a rule), so no move can
make a route infeasible; refine and exchange switch to these moves when
``World.homogeneous`` is False and keep their own code, and numbers, otherwise.

Moves between two routes keep their task set, so the tasks placed never change. A move is
better when it lowers the pair's summed score (distance, time) or, for makespan, the pair's
later finish, or that unchanged and the two finishes' sum: a lexicographic decrease of the
sorted route finishes, so the searches terminate.
"""

from __future__ import annotations

import heapq
import math
from typing import Sequence

from gaca_ros.core.schedule import best_insertion, greedy_routes, route_score
from gaca_ros.core.world import World

#: A move must gain more than this (float noise cannot cause cycling).
EPS = 1e-9
#: For makespan, a saving on the pair's summed finishes counts at this weight below any
#: saving on its later finish.
_TIE_WEIGHT = 1e-6
#: Longest segment or-opt moves within a route, and relocations between two move.
_SEGMENT = 3
#: Longest segments two routes trade (a cross exchange; a swap is two of one task).
_CROSS = 4
#: Pair moves refined before the best is chosen (their own gain ranks them).
REFINED = 8

Pair = tuple[tuple[int, ...], tuple[int, ...]]


def _orders(route: Sequence[int]) -> list[list[int]]:
    """Every 2-opt reversal and or-opt segment move (1-3 tasks, either way) of ``route``."""
    route = list(route)
    n = len(route)
    out = [route[:i] + route[i:j + 1][::-1] + route[j + 1:]
           for i in range(n) for j in range(i + 1, n)]
    for length in range(1, min(_SEGMENT, n - 1) + 1):
        for i in range(n - length + 1):
            piece, rest = route[i:i + length], route[:i] + route[i + length:]
            for p in range(len(rest) + 1):
                if p == i:
                    continue
                out.append(rest[:p] + piece + rest[p:])
                if length > 1:
                    out.append(rest[:p] + piece[::-1] + rest[p:])
    return out


def refine_scored(world: World, agent: int, route: Sequence[int]) -> list[int]:
    """``route`` reordered by its best 2-opt / or-opt move until none lowers its score."""
    best, score = list(route), route_score(world, agent, route)
    while len(best) >= 2:
        found = min(((route_score(world, agent, r), r) for r in _orders(best)),
                    key=lambda item: item[0])
        if not found[0] < score - EPS:
            break
        score, best = found
    return best


def pair_gain(world: World, a: int, ra: Sequence[int], b: int, rb: Sequence[int],
              new_a: Sequence[int], new_b: Sequence[int]) -> float:
    """How much better ``(new_a, new_b)`` is than ``(ra, rb)`` (module docstring); ``-inf``
    when a new route breaks a rule, never positive unless it is strictly better."""
    before = (route_score(world, a, ra), route_score(world, b, rb))
    after = (route_score(world, a, new_a), route_score(world, b, new_b))
    return scores_gain(world, before, after)


def scores_gain(world: World, before: tuple[float, float],
                after: tuple[float, float]) -> float:
    """:func:`pair_gain` of two routes' scores before and after a move (``inf``: broken)."""
    if math.isinf(max(after)):
        return -math.inf
    if world.objective != "makespan":
        return sum(before) - sum(after)
    gain = max(before) - max(after)
    if gain < -EPS:
        return gain
    return max(gain, 0.0) + _TIE_WEIGHT * (sum(before) - sum(after))


def _candidates(ra: tuple[int, ...], rb: tuple[int, ...]) -> list[Pair]:
    """Every relocation of a segment of 1-3 tasks either way (in either orientation), every
    trade of two segments of 0-4 tasks in place (a cross exchange; a swap is 1 and 1) and
    every tail exchange (2-opt*: ``ra[:i] + rb[j:]``, ``rb[:j] + ra[i:]``) of the pair."""
    out: list[Pair] = []
    for src, dst, flip in ((ra, rb, False), (rb, ra, True)):
        for length in range(1, min(_SEGMENT, len(src)) + 1):
            for i in range(len(src) - length + 1):
                piece, rest = src[i:i + length], src[:i] + src[i + length:]
                for seg in (piece, piece[::-1]) if length > 1 else (piece,):
                    for p in range(len(dst) + 1):
                        moved = dst[:p] + seg + dst[p:]
                        out.append((moved, rest) if flip else (rest, moved))
    for i in range(len(ra) + 1):  # segments of up to _CROSS tasks trade places
        for j in range(i, min(i + _CROSS, len(ra)) + 1):
            for k in range(len(rb) + 1):
                for m in range(k + (i == j), min(k + _CROSS, len(rb)) + 1):
                    out.append((ra[:i] + rb[k:m] + ra[j:], rb[:k] + ra[i:j] + rb[m:]))
    for i in range(len(ra) + 1):
        for j in range(len(rb) + 1):
            if (i, j) != (len(ra), len(rb)):  # (0, 0): the robots trade whole routes
                out.append((ra[:i] + rb[j:], rb[:j] + ra[i:]))
    return out


def best_pair_move(world: World, a: int, ra: Sequence[int], b: int,
                   rb: Sequence[int]) -> tuple[float, Pair | None]:
    """The best move of :func:`_candidates` between routes ``ra`` and ``rb`` once both new
    routes are refined: the :data:`REFINED` best feasible candidates by their own gain are
    refined and the best of those is ``(gain, (new ra, new rb))``, or ``(0, None)`` when
    none gains. A candidate that loses as it stands may win once reordered (a task moved
    to a route whose window order it upsets: measured, a third of the 3-robot worlds below
    92 % of the optimum left that way)."""
    ra, rb = tuple(ra), tuple(rb)
    priced = [(pair_gain(world, a, ra, b, rb, new_a, new_b), -i, (new_a, new_b))
              for i, (new_a, new_b) in enumerate(_candidates(ra, rb))]
    best: tuple[float, Pair | None] = (EPS, None)
    for gain, _, (new_a, new_b) in heapq.nlargest(REFINED, priced):
        if math.isinf(gain):
            break
        new = (tuple(refine_scored(world, a, new_a)), tuple(refine_scored(world, b, new_b)))
        gain = pair_gain(world, a, ra, b, rb, *new)
        if gain > best[0]:
            best = (gain, new)
    return (0.0, None) if best[1] is None else best


def _placements(world: World, a: int, ra: tuple[int, ...], b: int, rb: tuple[int, ...],
                task: int) -> list[Pair]:
    """The pair with ``task`` put into one route where it fits best, that route as it is or
    after one of its tasks moved to the other route's best place (making room: capacity,
    time before a deadline, a capability only it has)."""
    out: list[Pair] = []
    for src_agent, src, dst_agent, dst, flip in ((a, ra, b, rb, False), (b, rb, a, ra, True)):
        options = [(src, dst)]
        for i, moved in enumerate(src):
            _, pos = best_insertion(world, dst_agent, dst, (moved,))
            if pos >= 0:
                options.append((src[:i] + src[i + 1:], dst[:pos] + (moved,) + dst[pos:]))
        for rest, other in options:
            _, pos = best_insertion(world, src_agent, rest, (task,))
            if pos >= 0:
                grown = rest[:pos] + (task,) + rest[pos:]
                out.append((other, grown) if flip else (grown, other))
    return out


def best_placing_move(world: World, a: int, ra: Sequence[int], b: int, rb: Sequence[int],
                      free: Sequence[int]) -> tuple[float, Pair | None]:
    """The cheapest way to put one task of ``free`` (in no route) into routes ``ra`` and
    ``rb`` (:func:`_placements`), both then refined: ``(gain, (new ra, new rb))`` (the gain
    is usually negative: placing a task costs), or ``(-inf, None)`` when none fits."""
    ra, rb = tuple(ra), tuple(rb)
    best: tuple[float, Pair | None] = (-math.inf, None)
    for task in free:
        for new_a, new_b in _placements(world, a, ra, b, rb, task):
            gain = pair_gain(world, a, ra, b, rb, new_a, new_b)
            if gain > best[0]:
                best = (gain, (new_a, new_b))
    if best[1] is None:
        return best
    new = (tuple(refine_scored(world, a, best[1][0])), tuple(refine_scored(world, b,
                                                                           best[1][1])))
    return pair_gain(world, a, ra, b, rb, *new), new


def best_trading_move(world: World, a: int, ra: Sequence[int], b: int, rb: Sequence[int],
                      free: Sequence[int]) -> tuple[float, Pair | None]:
    """The best trade of a task of ``ra`` or ``rb`` for one of ``free`` (in no route): the
    free task put where it fits best in either route, both then refined; ``(gain, (new ra,
    new rb))`` or ``(0, None)`` when none gains. As many tasks placed as before: the move
    for a robot whose capability only it has and whose capacity is full, holding the
    wrong one of the tasks it alone can do."""
    ra, rb = tuple(ra), tuple(rb)
    best: tuple[float, Pair | None] = (EPS, None)
    for out in ra + rb:
        pair = (tuple(t for t in ra if t != out), tuple(t for t in rb if t != out))
        for task in free:
            for side, (agent, route) in enumerate(((a, pair[0]), (b, pair[1]))):
                _, pos = best_insertion(world, agent, route, (task,))
                if pos < 0:
                    continue
                grown = list(pair)
                grown[side] = route[:pos] + (task,) + route[pos:]
                new = (tuple(refine_scored(world, a, grown[0])),
                       tuple(refine_scored(world, b, grown[1])))
                gain = pair_gain(world, a, ra, b, rb, *new)
                if gain > best[0]:
                    best = (gain, new)
    return (0.0, None) if best[1] is None else best


def improve(world: World, routes: Sequence[Sequence[int]]) -> list[list[int]]:
    """Centralized local search: each route refined, then the best pair move of all pairs
    applied until none gains; then every left-out task that now fits is inserted (more
    placed is better, :func:`~gaca_ros.core.schedule.allocation_key`) and the search goes
    on. The oracle's incumbent polish."""
    current = [refine_scored(world, k, r) for k, r in enumerate(routes)]
    while True:
        best: tuple[float, int, int, Pair | None] = (EPS, -1, -1, None)
        for a in range(world.n_agents):
            for b in range(a + 1, world.n_agents):
                gain, new = best_pair_move(world, a, current[a], b, current[b])
                if new is not None and gain > best[0]:
                    best = (gain, a, b, new)
        _, a, b, new = best
        if new is not None:
            current[a], current[b] = list(new[0]), list(new[1])
            continue
        grown = greedy_routes(world, current)  # the moves may have made room for a task
        if sum(map(len, grown)) == sum(map(len, current)):
            return current
        current = [refine_scored(world, k, r) for k, r in enumerate(grown)]
