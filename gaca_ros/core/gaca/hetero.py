"""GACA on a heterogeneous world: groups a robot can do together, actions priced by the objective.

The paper prices an action by edge arithmetic (the connection distance, ``y`` as the edge a
robot paid), which holds for identical robots on the distance objective only. When
``World.homogeneous`` is False the candidate table keeps its rows (the four actions, plus a
claim of any single unassigned task) and prices each for an agent here, with
``core.schedule``: the block goes where in the agent's route it raises the objective least
and breaks no rule (capabilities, capacity, reach, deadlines), or the row is not valid. The
bid is that rise per task claimed (makespan: the route's new finish); a steal is valid only
when the thief's and the victim's routes together improve (``objective_moves.scores_gain``).
Consensus ranks conflicting proposals by :attr:`Prices.merits`. docs/gaca.md, "Heterogeneous
worlds", says why each choice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from gaca_ros.core.objective_moves import EPS, scores_gain
from gaca_ros.core.schedule import best_insertion, capable, route_value
from gaca_ros.core.world import World


def grouping_distances(world: World) -> np.ndarray:
    """Task-to-task distances for the preprocessing, ``inf`` between two tasks no robot can
    do one after the other (either order) within capabilities, capacity and deadlines, so
    no group asks a robot for what none can do. Vectorised: ``(N_a, N_t, N_t)`` once per
    world, the same arithmetic as ``schedule.visits``."""
    speed = world.speed[:, None]
    opens, closes = world.window[:, 0], world.window[:, 1]
    can = capable(world)
    first = np.maximum(world.agent_dist / speed, opens) + world.duration
    alone = can & (first <= closes)
    arrive = first[:, :, None] + world.task_dist[None, :, :] / speed[:, :, None]
    second = np.maximum(arrive, opens) + world.duration
    room = np.array([c is None or c >= 2 for c in world.capacity])
    pair = (alone[:, :, None] & can[:, None, :] & (second <= closes)
            & room[:, None, None]).any(axis=0)
    return np.where(pair | pair.T, world.task_dist, np.inf)


@dataclass(frozen=True)
class Prices:
    """One agent's view of every candidate row: ``bids`` (what it pays per task, the paper's
    ``b``), ``merits`` (what consensus ranks conflicting proposals by, lower first: a claim's
    bid, a steal's change of the pair's objective), ``positions`` (where in its route the
    block goes) and ``valid``."""

    bids: np.ndarray
    merits: np.ndarray
    positions: np.ndarray
    valid: np.ndarray


class Pricing:
    """The rows of one candidate table priced for any agent (memoised per agent: the table
    is shared by every robot of a process, and a receiver prices each sender's proposal)."""

    def __init__(self, world: World, routes: Sequence[tuple[int, ...]],
                 blocks: Sequence[tuple[int, ...]], owners: np.ndarray,
                 cuts: np.ndarray) -> None:
        self.world, self.routes, self.blocks = world, routes, blocks
        self.owners, self.cuts = owners, cuts
        self.values = [route_value(world, a, r) for a, r in enumerate(routes)]
        self._kept: dict[int, float] = {}
        self._prices: dict[int, Prices] = {}

    def _victim_after(self, row: int) -> float:
        """The victim's route value once a steal of ``row`` took its tasks from the cut."""
        if row not in self._kept:
            victim = int(self.owners[row])
            route = self.routes[victim]
            kept = route[:route.index(int(self.cuts[row]))]
            self._kept[row] = route_value(self.world, victim, kept)
        return self._kept[row]

    def prices(self, agent: int) -> Prices:
        held = self._prices.get(agent)
        if held is None:
            held = self._prices[agent] = self._price(agent)
        return held

    def _price(self, agent: int) -> Prices:
        world, n = self.world, len(self.blocks)
        bids, merits = np.full(n, np.inf), np.full(n, np.inf)
        positions, valid = np.full(n, -1, dtype=np.int64), np.zeros(n, dtype=bool)
        route, before = self.routes[agent], self.values[agent]
        cap = world.capacity[agent]
        room = math.inf if cap is None else cap - len(route)
        can = capable(world)[agent]
        makespan = world.objective == "makespan"
        for row, block in enumerate(self.blocks):
            owner = int(self.owners[row])
            if owner == agent or len(block) > room or not can[list(block)].all():
                continue
            value, pos = best_insertion(world, agent, route, block)
            if pos < 0:
                continue
            bid = value if makespan else (value - before) / len(block)
            merit = bid
            if owner >= 0:
                gain = scores_gain(world, (before, self.values[owner]),
                                   (value, self._victim_after(row)))
                if not gain > EPS:
                    continue
                merit = -gain
            bids[row], merits[row], positions[row], valid[row] = bid, merit, pos, True
        return Prices(bids, merits, positions, valid)
