"""CBBA, the Consensus-Based Bundle Algorithm of Choi, Brunet and How (2009), as a baseline.

Each round an agent greedily grows its bundle (phase 1), broadcasts its winners ``z``,
winning bids ``y`` and timestamps ``s``, and then runs the pairwise consensus table of Choi
et al. (Table 1) against every neighbour's state (phase 2), releasing any task it was
outbid on together with everything it added after that task. Every sender of a round is
judged against the receiver's timestamps as they stood when the round began, and the
timestamps are merged once, after all of them: the synchronous form of the consensus.

Two scores are offered (``score=``); on a heterogeneous world (``World.homogeneous``
False) either is the objective's marginal, infeasible insertions excluded
(:func:`objective_scores`).

More (design notes, measurements): docs/modules.md, ``gaca_ros.core.cbba.agent``.
"""

from __future__ import annotations

import math
import weakref
from enum import Enum
from functools import lru_cache
from typing import Iterable, Sequence

import numpy as np

from gaca_ros.core.algorithms import default_lost_after
from gaca_ros.core.insertion import MinsumDetours, insertion_geometry
from gaca_ros.core.interface import UNASSIGNED, AgentState, readonly, validate_state_shape
from gaca_ros.core.schedule import best_insertion, capable, route_value
from gaca_ros.core.topology import (Adjacency, components, diameter, hop_distances,
                                    world_adjacency)
from gaca_ros.core.world import World

ALGORITHM = "cbba"
SCORES = ("minsum", "discounted")

#: Discounted-score defaults, as zehuilu/CBBA-Python ships them: reward
#: ``100 * exp(-0.1 * t)`` at a nominal speed of 2 units per second.
DEFAULT_LAM = math.exp(-0.1)
DEFAULT_SPEED = 2.0
DEFAULT_TASK_VALUE = 100.0


class Action(Enum):
    """What a receiver does with one task after hearing one sender (Choi et al. Table 1)."""

    UPDATE = "update"  # take the sender's winner and bid
    RESET = "reset"  # forget the winner: nobody holds the task
    LEAVE = "leave"  # keep what the receiver had


def outbids(y_a: float, z_a: int, y_b: float, z_b: int) -> bool:
    """True when bid ``y_a`` by agent ``z_a`` beats bid ``y_b`` held by ``z_b``.

    Any bid beats "nobody" and "nobody" beats no bid, so scores need not be positive (CBBA
    traditionally resets to a bid of 0 and needs positive scores); equal bids go to the lower
    agent index. The comparison is exact, which keeps it a strict total order: a tolerance
    would make "beats" intransitive and consensus order-dependent.
    """
    if z_a == UNASSIGNED:
        return False
    if z_b == UNASSIGNED:
        return True
    return y_a > y_b or (y_a == y_b and z_a < z_b)


def outbids_many(bids: np.ndarray | float, agent: int | np.ndarray, y: np.ndarray,
                 z: np.ndarray) -> np.ndarray:
    """:func:`outbids` of ``agent``'s ``bids`` against many held ``(y, z)`` at once
    (``agent`` may be one bidder per bid; a bid by nobody needs masking by the caller)."""
    return (z == UNASSIGNED) | (bids > y) | ((bids == y) & (agent < z))


def win_floors(agent: int, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Per task, the largest bid with which ``agent`` would not win it: a bid wins exactly
    when it exceeds its floor (:func:`outbids_many` as one comparison).

    Unassigned tasks have floor ``-inf``, the agent's own ``+inf`` (not to be bid on
    again); a holder with a higher index loses ties, so its floor is the float just below
    its bid (for finite floats ``b >= y`` is ``b > nextafter(y, -inf)``).
    """
    floor = np.where(z > agent, np.nextafter(y, -np.inf), y)
    floor[z == UNASSIGNED] = -np.inf
    floor[z == agent] = np.inf
    return floor


def table_action(
    i: int,
    k: int,
    z_kj: int,
    y_kj: float,
    z_ij: int,
    y_ij: float,
    s_k: Sequence[float],
    s_i: Sequence[float],
) -> Action:
    """Receiver ``i``'s action on one task after hearing sender ``k`` (Choi et al. Table 1).

    ``z``/``y`` are the sender's and receiver's winner and bid for the task, ``s_k``/``s_i``
    their timestamp lists: ``s[m]`` is when that agent last heard (directly or through
    others) from agent ``m``, so ``s_k[m] > s_i[m]`` means "the sender's news of ``m`` is
    fresher". One task of :func:`table_actions`, which holds the rules.
    """
    code = table_actions(i, k, np.array([z_kj]), np.array([y_kj], dtype=float),
                         np.array([z_ij]), np.array([y_ij], dtype=float),
                         np.asarray(s_k, dtype=float), np.asarray(s_i, dtype=float))[0]
    return _ACTIONS[int(code)]


#: Codes of :func:`table_actions`, indexing this tuple.
LEAVE, UPDATE, RESET = 0, 1, 2
_ACTIONS = (Action.LEAVE, Action.UPDATE, Action.RESET)
#: Who holds the task, relative to the sender ``k`` and receiver ``i``: the sender's view is
#: one of k, i, nobody, a third party m; the receiver's one of i, k, nobody, the sender's
#: m, another third party n.
_K, _I, _NONE, _M, _N = 0, 1, 2, 3, 4


def _table_rule(sender: int, receiver: int, beats: bool, fresh_receiver: bool,
                fresh_sender: bool, stale_sender: bool) -> int:
    """One cell of Choi et al.'s Table 1.

    ``beats``: the sender's (winner, bid) outbids the receiver's; ``fresh_receiver``: the
    sender's news of the receiver's third party (m or n) is fresher; ``fresh_sender`` /
    ``stale_sender``: its news of its own third party m is fresher / older.
    """
    if sender == _K:  # the sender thinks it holds the task
        if receiver == _I:
            return UPDATE if beats else LEAVE
        if receiver in (_K, _NONE):
            return UPDATE
        return UPDATE if fresh_receiver or beats else LEAVE
    if sender == _I:  # the sender thinks the receiver holds it
        if receiver == _K:
            return RESET
        if receiver in (_I, _NONE):
            return LEAVE
        return RESET if fresh_receiver else LEAVE
    if sender == _NONE:  # the sender thinks nobody holds it
        if receiver == _K:
            return UPDATE
        if receiver in (_I, _NONE):
            return LEAVE
        return UPDATE if fresh_receiver else LEAVE
    if receiver == _I:  # the sender thinks a third party m holds it
        return UPDATE if fresh_sender and beats else LEAVE
    if receiver == _K:
        return UPDATE if fresh_sender else RESET
    if receiver in (_M, _NONE):
        return UPDATE if fresh_sender else LEAVE
    if fresh_sender and (fresh_receiver or beats):  # the receiver thinks another n holds it
        return UPDATE
    if fresh_receiver and stale_sender:
        return RESET
    return LEAVE


#: Table 1 as a lookup table: ``[sender * 5 + receiver, beats + 2 fresh_receiver +
#: 4 fresh_sender + 8 stale_sender]``, so many tasks are decided with one indexing.
_TABLE = np.array([[_table_rule(sender, receiver, *(bool(c >> b & 1) for b in range(4)))
                    for c in range(16)]
                   for sender in range(4) for receiver in range(5)], dtype=np.int8)


def table_actions(i: int, k: int, z_k: np.ndarray, y_k: np.ndarray, z_i: np.ndarray,
                  y_i: np.ndarray, s_k: np.ndarray, s_i: np.ndarray) -> np.ndarray:
    """Table 1 for many tasks at once: ``LEAVE``/``UPDATE``/``RESET`` codes per task.

    Tasks are independent of each other in the table (only the timestamp lists are shared),
    so one sender's tasks are decided together: classify who holds each task in either
    view, evaluate the four conditions, and look the cell up in :data:`_TABLE`.
    """
    sender = np.full(z_k.shape, _M, dtype=np.intp)
    sender[z_k == UNASSIGNED] = _NONE
    sender[z_k == i] = _I
    sender[z_k == k] = _K
    receiver = np.where(z_i == z_k, _M, _N)
    receiver[z_i == UNASSIGNED] = _NONE
    receiver[z_i == k] = _K
    receiver[z_i == i] = _I
    theirs, mine = np.maximum(z_k, 0), np.maximum(z_i, 0)
    beats = outbids_many(y_k, z_k, y_i, z_i) & (z_k != UNASSIGNED)
    cond = (beats.astype(np.intp) + 2 * (s_k[mine] > s_i[mine])
            + 4 * (s_k[theirs] > s_i[theirs]) + 8 * (s_i[theirs] > s_k[theirs]))
    return _TABLE[sender * 5 + receiver, cond]


#: :data:`_TABLE` flattened for index arithmetic, with a fifth sender class whose cells are
#: all ``LEAVE``: claims naming an agent presumed gone (:func:`merge_senders`).
_GONE = 4
_FLAT = np.concatenate((_TABLE.ravel(), np.full(5 * 16, LEAVE, dtype=np.int8)))


#: Up to this many contested tasks :func:`merge_senders` works task-parallel, in passes
#: (each costs about as much as a sender of the sender-by-sender loop per task): measured
#: at 100x300, round 1 (every task contested, five to ten changes each) is cheaper sender by
#: sender, every later round (a few dozen to a hundred tasks) in passes. Either way exact.
PASSES_UP_TO = 128


def merge_senders(i: int, senders: Sequence[int], z_k: np.ndarray, y_k: np.ndarray,
                  s_k: np.ndarray, z: np.ndarray, y: np.ndarray, before: np.ndarray,
                  gone: np.ndarray, passes_up_to: int = PASSES_UP_TO) -> None:
    """Table 1 against one round's senders, in their order, into receiver ``i``'s ``z``
    and ``y`` (in place); row ``n`` of ``z_k``/``y_k``/``s_k`` is sender ``senders[n]``.

    ``before`` are the receiver's timestamps at the start of the round, against which every
    sender of the round is judged (the synchronous form of the consensus): merged after
    each sender instead, the first sender's stamps would make no later sender of the round
    look fresher, and a stale claim that only a later neighbour could dislodge would be left
    forever (see ``docs/cbba.md``). ``gone`` marks the agents presumed gone on the freshest
    news of the round; a claim naming one is left alone: its sender will drop it as soon as
    it notices too. Tasks where sender and receiver agree keep their values.

    Tasks are independent in the table. Those every sender claims for itself, as in round
    1, are mostly decided by bids alone (:func:`_bid_only`): the best bid takes them.
    Of the others only contested tasks (some sender's (z, y) differs from the receiver's)
    can change: on the rest every sender agrees all along. A task's (z, y) changes only at
    the senders that act on it; :class:`_Senders` holds what does not depend on the
    receiver's (z, y), and the tasks go through the senders either one sender at a time
    (:func:`_merge_in_turn`) or, with up to ``passes_up_to`` of them, all senders at once,
    each pass finding every task's next acting sender (:func:`_merge_in_passes`).
    """
    who = np.asarray(senders, dtype=np.intp)
    by_bids = _bid_only(i, who, z_k, s_k, z, before, gone)
    if by_bids.any():
        _take_best_bids(who, y_k, z, y, np.flatnonzero(by_bids))
    contested = np.flatnonzero(((z_k != z) | (y_k != y)).any(axis=0) & ~by_bids)
    if not contested.size:
        return
    cols = slice(None) if contested.size == z.size else contested
    table = _Senders(i, senders, z_k[:, cols], y_k[:, cols], s_k, before, gone)
    held, bids = z[cols] + 1, y[cols]
    if contested.size <= passes_up_to:
        _merge_in_passes(table, held, bids)
    else:
        _merge_in_turn(table, held, bids)
    z[cols], y[cols] = held - 1, bids


def _bid_only(i: int, who: np.ndarray, z_k: np.ndarray, s_k: np.ndarray, z: np.ndarray,
              before: np.ndarray, gone: np.ndarray) -> np.ndarray:
    """Mask of the tasks Table 1 decides by bids alone.

    Where every sender claims the task for itself, a sender takes it over exactly when it
    outbids the holder so far (Table 1 rows 1-4), unless it is fresher about that holder
    (it could then take it with a lower bid) or that holder is itself (then it takes it
    whatever its bid). The holders a task passes through are the receiver's and earlier
    senders, so with senders in index order, none gone, none fresher about an earlier one,
    and a receiver's holder that is the receiver, nobody, or an agent no sender is fresher
    about and who is no sender, the task ends with the best bid (ties: lowest index).
    """
    mask = np.zeros(z.shape, dtype=bool)
    if not who.size or gone[who].any() or (np.diff(who) <= 0).any():
        return mask
    tasks = np.flatnonzero(z_k[0] == who[0])  # the first sender's claims, then everyone's
    tasks = tasks[(z_k[:, tasks] == who[:, None]).all(axis=0)]
    if not tasks.size:
        return mask
    fresh = s_k > before
    if np.tril(fresh[:, who], -1).any():
        return mask
    settled = np.any(fresh, axis=0)
    settled[who] = True  # a sender holding it from before would take it back at any bid
    holder = z[tasks]
    mask[tasks] = (holder == UNASSIGNED) | (holder == i) | ~settled[np.maximum(holder, 0)]
    return mask


def _take_best_bids(who: np.ndarray, y_k: np.ndarray, z: np.ndarray, y: np.ndarray,
                    tasks: np.ndarray) -> None:
    """The best bid of the senders on ``tasks`` (the first in index order on a tie) where
    it outbids the receiver's holder (:func:`outbids`)."""
    bids = y_k[:, tasks]
    best = bids.argmax(axis=0)
    top, winner = bids[best, np.arange(tasks.size)], who[best]
    held, mine = z[tasks], y[tasks]
    take = (held == UNASSIGNED) | (top > mine) | ((top == mine) & (winner < held))
    z[tasks], y[tasks] = np.where(take, winner, held), np.where(take, top, mine)


class _Senders:
    """Table 1's inputs that do not depend on the receiver's (z, y), for all senders.

    Of what :func:`table_actions` works out per sender and task only the receiver's (z, y)
    changes from one sender to the next, so the sender's view of each task and its
    freshness (``sender_part``), and per sender and possible holder the receiver's class
    and freshness bit (``holder_part``) are computed once; the cell of a sender and task is
    then ``_FLAT[sender_part + holder_part[z + 1] + beats - third * same]``. Winners are
    held shifted by one (``held = z + 1``, 0 for nobody: ``holder_part``'s index; the
    order, which breaks ties, is kept). The "beats" bit is not masked where a holder is
    nobody: no cell of the table reads it.
    """

    def __init__(self, i: int, senders: Sequence[int], z_k: np.ndarray, y_k: np.ndarray,
                 s_k: np.ndarray, before: np.ndarray, gone: np.ndarray) -> None:
        rows = np.arange(s_k.shape[0])
        who = np.asarray(senders, dtype=np.intp)
        theirs = np.maximum(z_k, 0)
        view = np.full(z_k.shape, _M, dtype=np.intp)
        view[z_k == UNASSIGNED] = _NONE
        view[z_k == i] = _I
        view[z_k == who[:, None]] = _K
        #: A receiver holding the sender's m is class _M, not _N: subtracted where same.
        self.third = np.where(view == _M, 16, 0)
        view[(z_k != UNASSIGNED) & gone[theirs]] = _GONE
        news = np.take_along_axis(s_k, theirs, axis=1)
        self.sender_part = view * 80 + 4 * (news > before[theirs]) + 8 * (before[theirs] > news)
        fresh = 2 * (s_k > before)  # the sender's news of the receiver's holder is fresher
        self.holder_part = np.hstack((fresh[:, :1] + _NONE * 16, fresh + _N * 16))
        self.holder_part[:, i + 1] = fresh[:, i] + _I * 16
        self.holder_part[rows, who + 1] = fresh[rows, who] + _K * 16
        self.held, self.bids = z_k + 1, y_k
        #: What an update takes: the sender's bid, 0 where it names nobody.
        self.taken = np.where(z_k != UNASSIGNED, y_k, 0.0)


def _merge_in_turn(table: _Senders, held: np.ndarray, bids: np.ndarray) -> None:
    """:func:`merge_senders` one sender at a time over all its tasks (``held = z + 1``)."""
    for n in range(table.held.shape[0]):
        theirs, yk = table.held[n], table.bids[n]
        same = held == theirs
        tie = yk == bids
        agree = same & tie
        if np.count_nonzero(agree) == agree.size:
            continue
        beats = yk > bids
        if np.count_nonzero(tie):
            beats |= tie & (theirs < held)
        cell = table.sender_part[n] + table.holder_part[n].take(held)
        cell += beats
        cell -= table.third[n] * same
        code = _FLAT.take(cell)
        update = (code == UPDATE) > agree  # and the views differ
        np.copyto(held, theirs, where=update)
        np.copyto(bids, table.taken[n], where=update)
        reset = code == RESET
        if np.count_nonzero(reset):
            held[reset], bids[reset] = 0, 0.0


def _merge_in_passes(table: _Senders, held: np.ndarray, bids: np.ndarray) -> None:
    """:func:`merge_senders` all senders at once (``held = z + 1``): each pass evaluates,
    for every task still open, the cell of every sender after the one that last acted on
    it against its current (z, y), and applies the first that acts (an update where the
    views differ, or a reset). A task is done when no later sender acts; senders between
    two acting ones saw the same (z, y) in the sequential order, so did nothing there."""
    n_senders = table.held.shape[0]
    rows = np.arange(n_senders)[:, None]
    open_ = np.arange(held.size)
    last = np.full(held.size, -1)  # the sender that last acted on each task
    while open_.size:
        start = int(last[open_].min()) + 1
        r, sl = rows[start:], slice(start, n_senders)
        zs, ys = held[open_], bids[open_]
        zk, yk = table.held[sl, open_], table.bids[sl, open_]
        same = zk == zs
        differ = ~same | (yk != ys)
        beats = (yk > ys) | ((yk == ys) & (zk < zs))
        code = _FLAT[table.sender_part[sl, open_] + table.holder_part[r, zs] + beats
                     - table.third[sl, open_] * same]
        acts = (code != LEAVE) & differ & (r > last[open_])
        first = acts.argmax(axis=0)
        k = np.arange(open_.size)
        hit = acts[first, k]
        open_, first, k = open_[hit], first[hit], k[hit]
        update = code[first, k] == UPDATE
        who = first + start
        held[open_] = np.where(update, table.held[who, open_], 0)
        bids[open_] = np.where(update, table.taken[who, open_], 0.0)
        last[open_] = who
        open_ = open_[who < n_senders - 1]  # the last sender acted: nobody follows


def minsum_scores(start_to_task: np.ndarray, task_dist: np.ndarray, path: Sequence[int],
                  tasks: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Best ``(score, position)`` per task: score is minus the least open-path detour."""
    _, detour, _ = insertion_geometry(start_to_task, task_dist, path, tasks)
    best = np.argmin(detour, axis=0)  # first minimum: earliest position on ties
    return -detour[best, np.arange(detour.shape[1])], best


def discounted_log_gains(
    start_to_task: np.ndarray,
    task_dist: np.ndarray,
    path: Sequence[int],
    tasks: np.ndarray | None = None,
    *,
    lam: float,
    speed: float,
    task_value: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Best ``(log marginal gain, position)`` per task under the time-discounted reward.

    Inserting task ``j`` at position ``n`` earns ``A = v * lam ** t_j`` and delays every
    later task ``k`` by ``delta = detour / speed``, losing
    ``B = (1 - lam ** delta) * sum_k v * lam ** t_k``. The gain ``A - B`` is evaluated as
    ``log A + log(1 - exp(log B - log A))`` with ``logaddexp`` for the sum and
    ``expm1``/``log1p``-style terms, so no power of ``lam`` is ever formed: at 50 units and
    ``lam = e^-1`` per unit, ``lam ** t`` is 1e-22 and the linear difference ``A - B`` is
    pure rounding noise, while its logarithm is exact to a few ulps. Positions with no gain
    score ``-inf``; appending always gains, so every task's best score is finite.
    """
    reach, detour, prefix = insertion_geometry(start_to_task, task_dist, path, tasks)
    log_lam = math.log(lam)
    log_value = math.log(task_value)
    log_a = log_value + log_lam * (prefix[:, None] + reach) / speed
    # log of sum_{k >= n} v * lam ** t_k for n < L (nothing follows an appended task).
    log_arrivals = log_value + log_lam * prefix[1:] / speed
    log_after = np.append(np.logaddexp.accumulate(log_arrivals[::-1])[::-1], -np.inf)
    with np.errstate(divide="ignore"):  # log(0) = -inf is meant: "no loss" / "no gain"
        log_b = np.log(-np.expm1(log_lam * detour / speed)) + log_after[:, None]
        ratio = np.minimum(log_b - log_a, 0.0)
        gain = np.where(log_b < log_a, log_a + np.log(-np.expm1(ratio)), -np.inf)
    best = np.argmax(gain, axis=0)
    return gain[best, np.arange(gain.shape[1])], best


def objective_scores(world: World, agent: int, path: Sequence[int],
                     tasks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Best ``(score, position)`` per task on a heterogeneous world: minus the rise of the
    world's objective when ``agent`` puts the task where that rise is least (makespan: minus
    the route's new finish, so the robot that would finish first bids highest), ``-inf``
    where no place keeps every rule (capability, capacity, reach, deadlines), so the task is
    never bid on."""
    scores = np.full(len(tasks), -np.inf)
    positions = np.zeros(len(tasks), dtype=np.int64)
    cap = world.capacity[agent]
    if cap is not None and len(path) >= cap:
        return scores, positions
    can = capable(world)[agent]
    before = route_value(world, agent, path)
    makespan = world.objective == "makespan"
    for k, task in enumerate(tasks.tolist()):
        if not can[task]:
            continue
        value, pos = best_insertion(world, agent, path, (task,))
        if pos >= 0:
            scores[k], positions[k] = (-value if makespan else before - value), pos
    return scores, positions


@lru_cache(maxsize=16)
def _convergence_windows(adj: Adjacency) -> tuple[int, ...]:
    """Rounds of agreement each agent needs: its component's diameter, at least 1.

    A change anywhere in the component reaches every member within that many rounds, so
    agreement held that long is not an echo of stale news. Computed once per graph for the
    whole team (one BFS per agent), not once per agent; of a connected graph it is the
    (cached) diameter the simulator and the round rules ask for too.
    """
    parts = components(adj)
    if len(parts) == 1:
        return (max(1, diameter(adj)),) * len(adj)
    window = [1] * len(adj)
    for members in parts:
        span = max(1, max(max(hop_distances(adj, v)) for v in members))
        for v in members:
            window[v] = span
    return tuple(window)


class CbbaAgent:
    """One agent's CBBA (see the module docstring); implements ``interface.Allocator``.

    ``score`` is ``"minsum"`` or ``"discounted"``; ``max_bundle`` caps the bundle size
    (``None``: unlimited); ``lam`` (discount per unit time, in (0, 1)), ``speed`` and
    ``task_value`` shape the discounted score only and are rejected with ``"minsum"``;
    ``lost_after`` is how many rounds old the news of an agent may grow before it is presumed
    gone (``None``: :func:`default_lost_after` of the graph's diameter).
    """

    def __init__(
        self,
        world: World,
        agent_id: int,
        *,
        adjacency: Adjacency | None = None,
        score: str = "minsum",
        max_bundle: int | None = None,
        lam: float | None = None,
        speed: float | None = None,
        task_value: float | None = None,
        lost_after: int | None = None,
    ) -> None:
        if not 0 <= agent_id < world.n_agents:
            raise ValueError(f"agent_id {agent_id} outside 0..{world.n_agents - 1}")
        if score not in SCORES:
            raise ValueError(f"unknown CBBA score '{score}'; choose from {', '.join(SCORES)}")
        if max_bundle is not None and not (_is_whole(max_bundle) and max_bundle >= 1):
            raise ValueError("max_bundle must be a positive integer or None")
        if lost_after is not None and not (_is_whole(lost_after) and lost_after >= 1):
            raise ValueError("lost_after must be a positive integer (rounds) or None")
        raw = world_adjacency(world) if adjacency is None else adjacency
        adj = _hashable(raw)
        if len(adj) != world.n_agents:
            raise ValueError(f"adjacency has {len(adj)} entries for {world.n_agents} agents")
        self.agent_id = agent_id
        self.world = world
        self.score = score
        self.max_bundle = max_bundle
        self._discount = _discount_options(score, lam, speed, task_value)
        self._neighbours = frozenset(adj[agent_id]) - {agent_id}
        self._window = _convergence_windows(adj)[agent_id]
        self.lost_after = default_lost_after(self._window) if lost_after is None else lost_after
        self._z = np.full(world.n_tasks, UNASSIGNED, dtype=np.int64)
        self._y = np.zeros(world.n_tasks, dtype=np.float64)
        self._s = np.zeros(world.n_agents, dtype=np.float64)
        self._bundle: list[int] = []  # tasks in the order they were bid on
        self._path: list[int] = []  # the same tasks in visiting order
        self._detours: MinsumDetours | None = None  # min-sum scores of _path, kept in step
        self._round = 0
        self._joined = 0  # the round (on the shared clock) before this instance's first
        self._last_plan: tuple[tuple[int, ...], tuple[int, ...]] = ((), ())
        self._stable_rounds = 0
        self._unheard = set(self._neighbours)  # not yet heard since the last count

    # -- phase 1 ------------------------------------------------------------------------

    def local_step(self) -> None:
        """Start a round: grow the bundle greedily against the current winning bids.

        Only tasks the capped bid could still win are scored: with the cap, a task whose
        holder already beats the cap is out of reach whatever its marginal score. Tasks of
        agents presumed gone are released first, so they are bid on like unassigned ones.
        """
        self._round += 1
        self._s[self.agent_id] = self._round
        self._release_gone()
        floor = win_floors(self.agent_id, self._y, self._z)
        if self.world.homogeneous and self._discount is None:
            self._grow_minsum(floor)
            return
        while self._room():
            cap = self._cap()
            tasks, scores, positions = self._marginal_scores(floor, cap)
            bids = np.minimum(scores, cap)
            winning = np.where(bids > floor[tasks], scores, -np.inf)
            if winning.size == 0:
                return
            best = int(np.argmax(winning))  # lowest task on ties
            if winning[best] == -np.inf:
                return
            self._take(int(tasks[best]), int(positions[best]), float(bids[best]), floor)

    def _room(self) -> bool:
        return self.max_bundle is None or len(self._bundle) < self.max_bundle

    def _cap(self) -> float:
        """The bid cap: no bid may exceed the bundle's last (diminishing marginal gain)."""
        return self._y[self._bundle[-1]] if self._bundle else np.inf

    def _take(self, task: int, position: int, bid: float, floor: np.ndarray) -> None:
        """Bid ``bid`` on ``task``, visited at path ``position``."""
        if self._detours is not None:
            self._detours.insert(position, task)
        self._path.insert(position, task)
        self._bundle.append(task)
        self._z[task], self._y[task] = self.agent_id, bid
        floor[task] = np.inf

    def _grow_minsum(self, floor: np.ndarray) -> None:
        """:meth:`local_step`'s loop for the paper's min-sum score, in fewer array passes.

        A capped bid ``min(-d, cap)`` beats its floor ``f`` exactly when ``d < -f`` and
        ``cap > f``; the second test is void while the cap exceeds every finite floor (in
        round 1 there is none). The least detour among the winnable tasks is the highest
        score (first task on ties), so the choice and the bid are the generic loop's.
        """
        start, dist = self.world.agent_dist[self.agent_id], self.world.task_dist
        if self._detours is None:  # first bid, or tasks released since
            self._detours = MinsumDetours(start, dist, self._path)
        detours = self._detours
        if floor.size == 0:
            return
        beatable = -floor  # a detour below it wins the task (ignoring the cap)
        finite = floor[np.isfinite(floor)]
        top = finite.max() if finite.size else -np.inf
        while self._room():
            cap = self._cap()
            wins = detours.least < beatable
            if not cap > top:
                wins &= floor < cap
            task = int(np.where(wins, detours.least, np.inf).argmin())
            if not wins[task]:
                return
            bid = float(np.minimum(-detours.least[task], cap))
            self._take(task, detours.position(task), bid, floor)
            beatable[task] = -np.inf

    def _gone(self, news: np.ndarray) -> np.ndarray:
        """Mask of agents whose latest news (timestamps ``news``) is over ``lost_after``
        rounds old. News from before this instance joined counts as of joining: a robot that
        starts late or restarts gives everyone the full ``lost_after`` to be heard from."""
        return self._round - np.maximum(news, self._joined) > self.lost_after

    def _release_gone(self) -> None:
        """Reset every task held by an agent presumed gone; knowing that is a change, so the
        convergence count restarts."""
        held = self._gone(self._s)[np.maximum(self._z, 0)] & (self._z != UNASSIGNED)
        if held.any():
            self._z[held], self._y[held] = UNASSIGNED, 0.0
            self._restart_count()

    def _marginal_scores(self, floor: np.ndarray,
                         cap: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(tasks, score, position)`` for the tasks the capped bid could still win, for
        the discounted score and on a heterogeneous world (the min-sum score of the paper's
        problem has its own loop, :meth:`_grow_minsum`)."""
        tasks = np.flatnonzero(cap > floor)
        if self.world.homogeneous and self._discount is not None:
            start, dist = self.world.agent_dist[self.agent_id], self.world.task_dist
            return (tasks, *discounted_log_gains(start, dist, self._path, tasks,
                                                 **self._discount))
        return (tasks, *objective_scores(self.world, self.agent_id, self._path, tasks))

    def outgoing_state(self) -> AgentState:
        return AgentState(
            algorithm=ALGORITHM, sender=self.agent_id, step=self._round,
            z=readonly(self._z, np.int64), y=readonly(self._y, np.float64),
            s=readonly(self._s, np.float64), done=self.converged(),
        )

    # -- phase 2 ------------------------------------------------------------------------

    def incoming_states(self, states: Sequence[AgentState]) -> None:
        """Consensus with this round's neighbour states, bundle release, convergence count.

        States from non-neighbours, from itself or from another algorithm are ignored; a
        sender heard twice counts once (its latest step). Senders are processed in index
        order so the outcome never depends on arrival order, each against the timestamps
        held before the round (:func:`merge_senders`); the timestamps become the maximum over the
        receiver and every sender first, as that is also the freshest news of who is gone.
        Agreement counts once every neighbour not presumed gone has been heard since the
        previous count (see :meth:`converged`).
        """
        heard = self._neighbour_states(states)
        self._catch_up(heard)
        before = self._s.copy()
        agree = True
        if heard:
            z_k, y_k, s_k = (np.array([getattr(st, key) for st in heard])
                             for key in ("z", "y", "s"))
            agree = bool((z_k == self._z).all() and (y_k == self._y).all())
            self._merge_stamps(heard, s_k)
            merge_senders(self.agent_id, [st.sender for st in heard], z_k, y_k, s_k,
                          self._z, self._y, before, self._gone(self._s))
        self._release_outbid()
        plan = (tuple(self._bundle), tuple(self._path))
        if plan != self._last_plan or not agree:
            self._restart_count()
        else:
            self._unheard -= {st.sender for st in heard} | self._gone_ids()
            if not self._unheard:
                self._stable_rounds += 1
                self._unheard = set(self._neighbours)
        self._last_plan = plan

    def _merge_stamps(self, heard: Sequence[AgentState], s_k: np.ndarray) -> None:
        """Every sender's stamps into this agent's, in turn, each sender's own stamp then
        set to this round. With no stamp beyond this round and no negative zero (which
        ``maximum`` may order either way) that is one maximum over all senders at once."""
        if (s_k <= self._round).all() and not (np.signbit(s_k).any()
                                               or np.signbit(self._s).any()):
            np.maximum(self._s, s_k.max(axis=0), out=self._s)
            self._s[[st.sender for st in heard]] = self._round
            return
        for state in heard:
            np.maximum(self._s, state.s, out=self._s)
            self._s[state.sender] = self._round

    def _restart_count(self) -> None:
        """Something changed: agreement must be seen afresh from every neighbour."""
        self._stable_rounds = 0
        self._unheard = set(self._neighbours)

    def _catch_up(self, heard: Sequence[AgentState]) -> None:
        """Move this agent's round clock up to the latest neighbour's.

        Only a robot that started late or restarted is behind (it counts from round 1); its
        timestamps must be on the shared clock for Table 1 and the staleness test to compare
        them with anyone else's.
        """
        ahead = max((st.step for st in heard), default=0) - self._round
        if ahead > 0:
            self._round += ahead
            self._joined += ahead
            self._s[self.agent_id] = self._round

    def _gone_ids(self) -> frozenset[int]:
        """Agents presumed gone on this agent's own news (no sender's in view)."""
        return frozenset(np.flatnonzero(self._gone(self._s)).tolist())

    def _neighbour_states(self, states: Sequence[AgentState]) -> list[AgentState]:
        latest: dict[int, AgentState] = {}
        for state in states:
            if state.algorithm != ALGORITHM or state.sender not in self._neighbours:
                continue
            _check_state(state, self.world.n_agents, self.world.n_tasks)
            if state.sender not in latest or state.step > latest[state.sender].step:
                latest[state.sender] = state
        return [latest[k] for k in sorted(latest)]

    def _release_outbid(self) -> None:
        """Drop the first task this agent no longer wins and every task bid after it.

        Later bids were computed on a path that included the lost task, so they are void;
        those the agent still holds as winner are reset so others can bid on them.
        """
        i = self.agent_id
        lost = next((n for n, j in enumerate(self._bundle) if self._z[j] != i), None)
        if lost is None:
            return
        for j in self._bundle[lost + 1:]:
            if self._z[j] == i:
                self._z[j], self._y[j] = UNASSIGNED, 0.0
        self._bundle = self._bundle[:lost]
        kept = set(self._bundle)
        self._path = [j for j in self._path if j in kept]
        self._detours = None

    # -- results ------------------------------------------------------------------------

    def converged(self) -> bool:
        """Agreement with every neighbour and an unchanged plan, counted D times.

        D is the diameter of the agent's communication graph (1 when fully connected). A
        count needs every neighbour (not presumed gone) heard since the previous count,
        not necessarily in one round: with lossless links that is every round, while under
        loss a round hearing all of many neighbours is rare (``(1 - p) ** degree``). Any
        disagreement or plan change resets the count.
        """
        return self._stable_rounds >= self._window

    def route(self) -> list[int]:
        return list(self._path)

    def bundle(self) -> list[int]:
        """Own tasks in the order they were bid on (the bundle; ``route`` is the path)."""
        return list(self._bundle)

    def believed_owners(self) -> np.ndarray:
        return self._z.copy()

    def live_agents(self) -> frozenset[int]:
        """The agents not presumed gone on this agent's news."""
        return frozenset(range(self.world.n_agents)) - self._gone_ids()


def _hashable(adjacency: Sequence[Iterable[int]]) -> Adjacency:
    """``adjacency`` as a tuple of frozensets (the window cache's key). An ``Adjacency``
    already is one and is kept as it is: the simulator hands every agent the same object,
    whose hash is then computed once, where rebuilding it was a tenth of a 100-robot run."""
    if isinstance(adjacency, tuple) and all(type(n) is frozenset for n in adjacency):
        return adjacency
    return tuple(frozenset(int(v) for v in nbrs) for nbrs in adjacency)


def _is_whole(value: object) -> bool:
    """An integer, numpy's included, but not a bool (``True`` is no bundle size)."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def _discount_options(score: str, lam: float | None, speed: float | None,
                      task_value: float | None) -> dict[str, float] | None:
    """Validated discounted-score parameters, or ``None`` for the min-sum score."""
    given = {"lam": lam, "speed": speed, "task_value": task_value}
    if score == "minsum":
        named = [name for name, value in given.items() if value is not None]
        if named:
            raise ValueError(f"{', '.join(named)} only apply to score='discounted'")
        return None
    out = {"lam": DEFAULT_LAM if lam is None else float(lam),
           "speed": DEFAULT_SPEED if speed is None else float(speed),
           "task_value": DEFAULT_TASK_VALUE if task_value is None else float(task_value)}
    if not 0.0 < out["lam"] < 1.0:
        raise ValueError(f"lam must be in (0, 1), got {lam}")
    for name in ("speed", "task_value"):
        if not (math.isfinite(out[name]) and out[name] > 0.0):
            raise ValueError(f"{name} must be a positive finite number, got {given[name]}")
    return out


#: States already checked, with the team and task counts they were checked against: a
#: broadcast state reaches every neighbour, and checking it once per receiver was a tenth
#: of a 100-robot run. States are read-only, so a check stays valid.
_CHECKED: "weakref.WeakKeyDictionary[AgentState, tuple[int, int]]" = weakref.WeakKeyDictionary()


def _check_state(state: AgentState, n_agents: int, n_tasks: int) -> None:
    """Shape and table checks of a received state (``ValueError`` if it is malformed)."""
    if _CHECKED.get(state) == (n_agents, n_tasks):
        return
    validate_state_shape(state, n_agents, n_tasks)
    validate_table(state, n_agents)
    _CHECKED[state] = (n_agents, n_tasks)


def validate_table(state: AgentState, n_agents: int) -> None:
    """Reject winners outside the team and non-finite bids: both would corrupt the table
    (also run by ``core.state_checks`` before a receiver accepts the state)."""
    if state.z.size and (state.z.min() < UNASSIGNED or state.z.max() >= n_agents):
        raise ValueError(f"state from agent {state.sender}: winner outside -1..{n_agents - 1}")
    if not np.all(np.isfinite(state.y)):
        raise ValueError(f"state from agent {state.sender}: non-finite bid")
