"""GACA Phase 2: conflict graph over senders, components, lowest-Phi winners.

Follows the paper's consensus section. For every sender ``k`` (including the receiver),
relative to the receiver's committed lists:

* claimed set ``C_k``: tasks with ``z_k = k`` the receiver does not already give to ``k``;
* prerequisite set ``R_k``: tasks with ``z_k = k`` the receiver already gives to ``k``;
* donation set ``D_k``: tasks ``k`` lists as unassigned under another identifier.

More (design notes, measurements): docs/modules.md, ``gaca_ros.core.gaca.consensus``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from gaca_ros.core.gaca.actions import Action
from gaca_ros.core.gaca.allocation import Allocation, path_length
from gaca_ros.core.gaca.config import GacaConfig
from gaca_ros.core.topology import connected_components
from gaca_ros.core.world import World

CONFLICT_TYPES = ("claim", "prerequisite", "donation", "ordering")


@dataclass(frozen=True)
class Delta:
    """A proposal as the tasks it changes and their new ``(z, o, y)`` values."""

    tasks: tuple[int, ...]
    z: tuple[int, ...]
    o: tuple[int, ...]
    y: tuple[float, ...]
    #: a tombstone: the agent fell silent, its tasks return to the pool (see agent.py)
    lost: bool = False
    #: agents this proposal asks to (re)admit as live participants
    joins: tuple[int, ...] = ()

    def __hash__(self) -> int:
        # deltas key the shared commit memo, so their hash is computed once
        cached = self.__dict__.get("_hash")
        if cached is None:
            cached = hash((self.tasks, self.z, self.o, self.y, self.lost, self.joins))
            object.__setattr__(self, "_hash", cached)
        return cached

    @property
    def empty(self) -> bool:
        return not (self.tasks or self.lost or self.joins)

    @classmethod
    def between(cls, base: Allocation, z: np.ndarray, o: np.ndarray,
                y: np.ndarray) -> "Delta":
        idx = np.flatnonzero((z != base.z) | (o != base.o) | (y != base.y))
        return cls(tuple(idx.tolist()), tuple(z[idx].tolist()), tuple(o[idx].tolist()),
                   tuple(y[idx].tolist()))

    def lists(self, base: Allocation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The sender's full lists: the base with this delta written over it."""
        z, o, y = base.z.copy(), base.o.copy(), base.y.copy()
        if self.tasks:
            idx = list(self.tasks)
            z[idx], o[idx], y[idx] = self.z, self.o, self.y
        return z, o, y

    def to_wire(self, agent: int, iteration: int, digest: str) -> dict[str, Any]:
        """The JSON form used when relaying another agent's proposal; ``digest`` names the
        committed lists it applies to."""
        return {"agent": agent, "iteration": iteration, "digest": digest,
                "tasks": list(self.tasks), "z": list(self.z), "o": list(self.o),
                "y": list(self.y), "lost": self.lost, "joins": list(self.joins)}

    @classmethod
    def from_wire(cls, item: dict[str, Any]) -> "Delta":
        return cls(tuple(item["tasks"]), tuple(item["z"]), tuple(item["o"]),
                   tuple(item["y"]), bool(item.get("lost", False)),
                   tuple(item.get("joins", ())))

    def entries(self) -> dict[int, tuple[int, int, float]]:
        return {t: (zz, oo, yy) for t, zz, oo, yy in zip(self.tasks, self.z, self.o, self.y)}


EMPTY = Delta((), (), (), ())
TOMBSTONE = Delta((), (), (), (), lost=True)


class Proposal:
    """One sender's iteration-k lists, read against the receiver's committed base.

    The paper's sets are derived once at construction: consensus compares every pair of
    senders, so they are read far more often than built.
    """

    def __init__(self, sender: int, base: Allocation, action: Action | None = None,
                 delta: Delta = EMPTY) -> None:
        self.sender, self.base, self.action, self.delta = sender, base, action, delta
        self.entries = delta.entries()
        base_z = base.entry_lists[0]
        claimed, donated, lost, touched = set(), set(), set(), set()
        for task, (z, _, _) in self.entries.items():
            before = base_z[task]
            touched.add(before)
            if z == sender:
                if before != sender:
                    claimed.add(task)
            else:
                lost.add(task)
                if z < 0 and z != before:
                    donated.add(task)
        self.claimed = frozenset(claimed)
        self.donated = frozenset(donated)
        self.prerequisite = frozenset(t for t in base.routes[sender] if t not in lost)
        #: base group identifiers (unassigned id or owner) of every changed task
        self.touched_groups = frozenset(touched)
        self.claimed_groups = frozenset(base_z[t] for t in claimed)
        self.donated_groups = frozenset(base_z[t] for t in donated)

    def value(self, task: int) -> tuple[int, int]:
        """This sender's ``(z, o)`` for ``task``."""
        entry = self.entries.get(task)
        if entry is None:
            base_z, base_o, _ = self.base.entry_lists
            return base_z[task], base_o[task]
        return entry[0], entry[1]

    def phi(self, world: World, mode: str, base_phi: float) -> float:
        """Total allocation cost of this sender's lists (paper's Phi); on a heterogeneous
        world the action's merit (``core.gaca.hetero``: a claim's bid, a steal's change of
        the objective), ``base_phi`` being 0 there."""
        if self.action is None:
            return base_phi
        if not world.homogeneous:
            return self.action.merit
        if mode == "priced" and not self.action.kind.is_steal:
            return base_phi + self.action.bid
        return base_phi + phi_change(world, self.base, self.action, self.entries, mode)


def phi_change(world: World, base: Allocation, action: Action,
               entries: dict[int, tuple[int, int, float]], mode: str) -> float:
    """Phi(after) - Phi(before), computed over the two groups an action touches."""
    agent, block = action.agent, action.block
    before_route = base.routes[agent]
    after_route = before_route + block
    if action.kind.is_steal:
        source_before = base.routes[action.source]
        source_after = source_before[:source_before.index(action.cut)]
        source_owner = action.source
    else:
        source_before = base.runs[action.source]
        taken = set(block)
        source_after = tuple(t for t in source_before if t not in taken)
        source_owner = -1

    def y_of(task: int) -> float:
        entry = entries.get(task)
        return entry[2] if entry is not None else float(base.y[task])

    def cost(owner: int, seq: tuple[int, ...]) -> float:
        if not seq:
            return 0.0
        if owner < 0:
            entry = 0.0
        elif mode != "bids":
            entry = float(world.agent_dist[owner, seq[0]])
        else:
            bid = y_of(seq[0])
            entry = bid if np.isfinite(bid) else 0.0
        return entry + path_length(world, seq)

    return (cost(agent, after_route) - cost(agent, before_route)
            + cost(source_owner, source_after) - cost(source_owner, source_before))


def _claim(a: Proposal, b: Proposal) -> bool:
    return not a.claimed.isdisjoint(b.claimed)


def _prerequisite(a: Proposal, b: Proposal) -> bool:
    return not (a.claimed.isdisjoint(b.prerequisite) and b.claimed.isdisjoint(a.prerequisite))


def _donation(a: Proposal, b: Proposal) -> bool:
    return not (a.donated_groups.isdisjoint(b.claimed_groups)
                and b.donated_groups.isdisjoint(a.claimed_groups))


def _ordering(a: Proposal, b: Proposal) -> bool:
    shared = a.touched_groups & b.touched_groups
    if not shared:
        return False
    base_z = a.base.entry_lists[0]
    tasks = {t for t in (*a.entries, *b.entries) if base_z[t] in shared}
    return any(a.value(t) != b.value(t) for t in tasks)


#: The paper's four incompatibilities (:data:`CONFLICT_TYPES`), cheapest test first.
_CONFLICTS = (("claim", _claim), ("prerequisite", _prerequisite), ("donation", _donation),
              ("ordering", _ordering))


def conflict_types(a: Proposal, b: Proposal) -> set[str]:
    """Which of the paper's four incompatibilities hold between two senders."""
    return {name for name, holds in _CONFLICTS if holds(a, b)}


def conflicts(a: Proposal, b: Proposal) -> bool:
    """Whether any incompatibility holds (``conflict_types`` is not empty), decided at
    the first that does: the conflict graph and the winners need no more."""
    return any(holds(a, b) for _, holds in _CONFLICTS)


def conflict_components(proposals: list[Proposal]) -> list[list[Proposal]]:
    """Connected components of the conflict graph (depth-first), ordered by sender.

    Every conflict needs the two senders to change a common group, or one to claim from
    the other's route (prerequisite), so only those pairs are examined.
    """
    by_sender = sorted(proposals, key=lambda p: p.sender)
    position = {p.sender: i for i, p in enumerate(by_sender)}
    touching: dict[int, list[int]] = {}
    for i, p in enumerate(by_sender):
        for group in p.touched_groups:
            touching.setdefault(group, []).append(i)
    pairs: set[tuple[int, int]] = set()
    for members in touching.values():
        pairs.update((a, b) for k, a in enumerate(members) for b in members[k + 1:])
    for i, p in enumerate(by_sender):
        for owner in p.claimed_groups:
            k = position.get(owner)
            if k is not None and k != i:
                pairs.add((min(i, k), max(i, k)))
    adj: list[list[int]] = [[] for _ in by_sender]
    for a, b in sorted(pairs):
        if conflicts(by_sender[a], by_sender[b]):
            adj[a].append(b)
            adj[b].append(a)
    return [[by_sender[v] for v in comp] for comp in connected_components(adj)]


def select_winners(component: list[Proposal], world: World, config: GacaConfig,
                   base_phi: float) -> list[Proposal]:
    """The component's winner(s) by lowest Phi (ties to the lower sender id).

    With no active claimant the disagreement is pure ordering and the lowest-Phi sender's
    lists stand (if any differ from the base at all).
    """
    def pick(candidates: list[Proposal]) -> Proposal:
        return min(candidates, key=lambda p: (p.phi(world, config.phi, base_phi), p.sender))

    claimants = [p for p in component if p.claimed]
    if not claimants:
        movers = [p for p in component if p.entries]
        return [pick(movers)] if movers else []
    if config.winners == "component" or len(claimants) == 1:
        return [pick(claimants)]
    winners: list[Proposal] = []
    remaining = list(claimants)
    while remaining:
        best = pick(remaining)
        winners.append(best)
        remaining = [p for p in remaining if p is not best and not conflicts(p, best)]
    return winners


def resolve(world: World, base: Allocation, proposals: list[Proposal],
            config: GacaConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[int]]:
    """Phase 2 on one receiver: the revised ``(z*, o*, y*)`` and the winning senders.

    A winner's lists are applied over every group it affects; since its lists equal the
    base outside its delta, that is writing its delta.
    """
    z, o, y = base.z.copy(), base.o.copy(), base.y.copy()
    resolved: set[int] = set()
    winners: list[int] = []
    base_phi = base.phi(world, config.phi) if world.homogeneous else 0.0
    for component in conflict_components(proposals):
        for win in select_winners(component, world, config, base_phi):
            _write(win.delta, z, o, y)
            resolved |= win.touched_groups | {win.sender}
            winners.append(win.sender)
    _propagate_uncontested(base, proposals, resolved, z, o, y)
    return z, o, y, sorted(winners)


def _write(delta: Delta, z: np.ndarray, o: np.ndarray, y: np.ndarray) -> None:
    if delta.tasks:
        idx = list(delta.tasks)
        z[idx], o[idx], y[idx] = delta.z, delta.o, delta.y


def _propagate_uncontested(base: Allocation, proposals: list[Proposal], resolved: set[int],
                           z: np.ndarray, o: np.ndarray, y: np.ndarray) -> None:
    """Final pass: a task outside every claimed set whose group was not resolved takes
    the values all senders agree on (a change every sender reports alike)."""
    if not proposals:
        return
    claimed = set().union(*(p.claimed for p in proposals))
    first, rest = proposals[0], proposals[1:]
    base_z = base.entry_lists[0]
    for task, entry in first.entries.items():
        if task in claimed or base_z[task] in resolved:
            continue
        if all(p.entries.get(task) == entry for p in rest):
            z[task], o[task], y[task] = entry
