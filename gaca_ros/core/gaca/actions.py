"""GACA Phase 1: the four group-level actions, their bids, and applying one.

Every action appends a *block* of tasks to the acting agent's route tail, entering at the
block's first task (the root ``r``):

* Full Group Claim: a whole unassigned group, entered at either endpoint.
* Split Claim: an unassigned group from an interior root to one endpoint; the residual
  fragment stays unassigned (as a new canonical group, see ``allocation``).
* Full Steal: another agent's whole route, entered at either end.
* Split Steal: another agent's route from an interior task to its end (optionally entered
  at the far end); the victim keeps the prefix.

The candidate table depends only on the committed allocation, so the proposer and every
receiver that validates the proposal use the very same table and arithmetic; on a
heterogeneous world ``core.gaca.hetero`` prices its rows.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from functools import cached_property

import numpy as np

from gaca_ros.core.gaca.allocation import Allocation, Groups, write_runs
from gaca_ros.core.gaca.config import GacaConfig
from gaca_ros.core.gaca.hetero import Prices, Pricing
from gaca_ros.core.world import World


class Kind(IntEnum):
    FULL_CLAIM = 0
    SPLIT_CLAIM = 1
    FULL_STEAL = 2
    SPLIT_STEAL = 3

    @property
    def is_steal(self) -> bool:
        return self >= Kind.FULL_STEAL


@dataclass(frozen=True)
class Action:
    """One proposal: ``agent`` appends ``block`` (visiting order) taken from ``source``.

    ``source`` is the unassigned group id (claims) or the victim agent (steals); ``cut``
    is the victim's first task that changes hands (``-1`` for claims); ``bid`` is the
    paper's ``b`` and ``connection`` the travel distance from the agent's tail to the root.
    On a heterogeneous world ``position`` is where the block enters the agent's route and
    ``merit`` what consensus ranks it by (``core.gaca.hetero``); the paper's actions append
    (``-1``) and rank by Phi.
    """

    kind: Kind
    agent: int
    block: tuple[int, ...]
    source: int
    cut: int
    bid: float
    connection: float
    position: int = -1
    merit: float = 0.0

    @property
    def root(self) -> int:
        return self.block[0]


class CandidateTable:
    """All actions available on one committed allocation, for any acting agent.

    Stored column-wise (numpy) so an agent scores every candidate with a few vector ops.
    """

    def __init__(self, world: World, groups: Groups, alloc: Allocation,
                 config: GacaConfig) -> None:
        self.world, self.groups, self.alloc, self.config = world, groups, alloc, config
        kinds: list[int] = []
        roots: list[int] = []
        cuts: list[int] = []
        sources: list[int] = []
        owners: list[int] = []
        extras: list[float] = []
        blocks: list[tuple[int, ...]] = []

        def add(kind: Kind, block: tuple[int, ...], source: int, owner: int, cut: int,
                extra: float) -> None:
            kinds.append(kind)
            roots.append(block[0])
            cuts.append(cut)
            sources.append(source)
            owners.append(owner)
            extras.append(extra)
            blocks.append(block)

        dist = world.task_dist
        hetero = not world.homogeneous
        for gid, run in sorted(alloc.runs.items(), reverse=True):
            add(Kind.FULL_CLAIM, run, gid, -1, -1, 0.0)
            if len(run) > 1:
                add(Kind.FULL_CLAIM, run[::-1], gid, -1, -1, 0.0)
            if hetero:  # feasibility may leave any one task of a group as all that fits
                for task in run if len(run) > 1 else ():
                    add(Kind.SPLIT_CLAIM, (task,), gid, -1, -1, 0.0)
            for p in range(1, len(run) - 1):
                add(Kind.SPLIT_CLAIM, run[p:], gid, -1, -1,
                    self._split_cost(gid, run[p - 1], dist[run[p - 1], run[p]]))
                add(Kind.SPLIT_CLAIM, run[p::-1], gid, -1, -1,
                    self._split_cost(gid, run[p + 1], dist[run[p], run[p + 1]]))
                if config.split_from_endpoint:
                    add(Kind.SPLIT_CLAIM, run[:p + 1], gid, -1, -1,
                        self._split_cost(gid, run[p + 1], dist[run[p], run[p + 1]]))
                    add(Kind.SPLIT_CLAIM, run[p:][::-1], gid, -1, -1,
                        self._split_cost(gid, run[p - 1], dist[run[p - 1], run[p]]))
        for victim, route in enumerate(alloc.routes):
            if not route:
                continue
            add(Kind.FULL_STEAL, route, victim, victim, route[0], 0.0)
            if len(route) > 1:
                add(Kind.FULL_STEAL, route[::-1], victim, victim, route[0], 0.0)
            for p in range(1, len(route)):
                extra = float(dist[route[p - 1], route[p]]) if config.c_split == "severed" else 0.0
                add(Kind.SPLIT_STEAL, route[p:], victim, victim, route[p], extra)
                if config.reverse_split_steal and len(route) - p > 1:
                    add(Kind.SPLIT_STEAL, route[p:][::-1], victim, victim, route[p], extra)
        self.kinds = np.asarray(kinds, dtype=np.int64)
        self.roots = np.asarray(roots, dtype=np.int64)
        self.cuts = np.asarray(cuts, dtype=np.int64)
        self.sources = np.asarray(sources, dtype=np.int64)
        self.owners = np.asarray(owners, dtype=np.int64)
        self.extras = np.asarray(extras, dtype=float)
        self.blocks = blocks
        self.pricing = None if world.homogeneous else Pricing(world, alloc.routes, blocks,
                                                              self.owners, self.cuts)

    @cached_property
    def _endpoints(self) -> tuple[np.ndarray, np.ndarray]:
        ends: list[int] = []
        ids: list[int] = []
        for gid, run in self.alloc.runs.items():
            for task in {run[0], run[-1]}:
                ends.append(task)
                ids.append(gid)
        return np.asarray(ends, dtype=np.int64), np.asarray(ids, dtype=np.int64)

    def _split_cost(self, gid: int, residual_end: int, severed: float) -> float:
        """c_split for leaving a residual whose free end (at the cut) is ``residual_end``
        (0 on a heterogeneous world, whose bids price the route the block goes into)."""
        mode = self.config.c_split
        if mode == "zero" or not self.world.homogeneous:
            return 0.0
        if mode == "severed":
            return float(severed)
        ends, ids = self._endpoints
        others = ends[ids != gid]
        near = self.world.task_dist[residual_end, others]
        if mode == "reconnect_any":
            near = np.concatenate([near, self._tail_distances[:, residual_end]])
        reconnect = float(near.min()) if near.size else 0.0
        return reconnect - float(severed)

    @cached_property
    def _tail_distances(self) -> np.ndarray:
        """Distance from every agent's route tail (start when idle) to every task."""
        return np.stack([self.alloc.tail_distances(self.world, a)
                         for a in range(self.alloc.n_agents)])

    @cached_property
    def index(self) -> dict[tuple[int, int, int], int]:
        """(source, first task, last task) -> candidate row; unique per allocation."""
        return {(int(self.sources[k]), b[0], b[-1]): k for k, b in enumerate(self.blocks)}

    def score(self, agent: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(bids, connection distances, validity mask) of every candidate for ``agent``."""
        tail = self.alloc.tail_distances(self.world, agent)
        connection = tail[self.roots] if self.roots.size else np.zeros(0)
        bids = connection + self.extras
        valid = self.owners != agent
        steals = self.owners >= 0
        if self.config.steal_test == "cut":
            beat = connection + self.extras < self.alloc.y[np.maximum(self.cuts, 0)]
        else:
            beat = bids < self.alloc.y[self.roots]
        valid &= ~steals | beat
        return bids, connection, valid

    def action(self, row: int, agent: int, bid: float, connection: float) -> Action:
        return Action(Kind(int(self.kinds[row])), agent, self.blocks[row],
                      int(self.sources[row]), int(self.cuts[row]), float(bid),
                      float(connection))

    def _priced_action(self, row: int, agent: int, prices: Prices) -> Action:
        return Action(Kind(int(self.kinds[row])), agent, self.blocks[row],
                      int(self.sources[row]), int(self.cuts[row]), float(prices.bids[row]),
                      0.0, int(prices.positions[row]), float(prices.merits[row]))

    def best_action(self, agent: int) -> Action | None:
        """Phase 1: the agent's chosen action, or None when nothing satisfies b < y (on a
        heterogeneous world: nothing fits, and no steal improves the pair)."""
        if not self.blocks:
            return None
        if self.pricing is not None:
            prices = self.pricing.prices(agent)
            if not prices.valid.any():
                return None
            row = int(np.argmin(np.where(prices.valid, prices.bids, np.inf)))
            return self._priced_action(row, agent, prices)
        bids, connection, valid = self.score(agent)
        if not valid.any():
            return None
        key = np.where(valid, bids, np.inf)
        if self.config.ranking == "gain":
            steal = valid & (self.owners >= 0)
            if steal.any():
                gain = connection + self.extras - self.alloc.y[np.maximum(self.cuts, 0)]
                key = np.where(steal, gain, np.inf)
        row = int(np.argmin(key))
        return self.action(row, agent, bids[row], connection[row])

    def match(self, agent: int, block: tuple[int, ...], source: int) -> Action | None:
        """The valid candidate for ``agent`` whose block is ``block``, if there is one."""
        row = self.index.get((source, block[0], block[-1]))
        if row is None or self.blocks[row] != block:
            return None
        if self.pricing is not None:
            prices = self.pricing.prices(agent)
            return self._priced_action(row, agent, prices) if prices.valid[row] else None
        bids, connection, valid = self.score(agent)
        if not valid[row]:
            return None
        return self.action(row, agent, bids[row], connection[row])


def apply_action(world: World, groups: Groups, alloc: Allocation, action: Action,
                 config: GacaConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ``(z, o, y)`` lists after ``action``: the agent's proposal (paper Phase 1)."""
    z, o, y = alloc.z.copy(), alloc.o.copy(), alloc.y.copy()
    block = np.asarray(action.block, dtype=np.int64)
    route = alloc.routes[action.agent]
    start = len(route) if action.position < 0 else action.position
    z[block] = action.agent
    o[block] = start + np.arange(block.size)
    if route[start:]:  # the block went inside the route: the tasks after it move down
        o[list(route[start:])] += block.size
    if not world.homogeneous:
        y[block] = max(action.bid, 0.0)  # a record only: hetero prices read the routes
    elif config.bid_storage == "edge":
        y[block[0]] = action.connection
        y[block[1:]] = world.task_dist[block[:-1], block[1:]]
    elif config.bid_storage == "action":
        y[block] = action.bid
    else:
        y[block[0]] = action.bid
    if not action.kind.is_steal:
        write_runs(groups, int(groups.group_of[block[0]]), z, o, y)
    return z, o, y
