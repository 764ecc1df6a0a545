"""One robot's GACA instance behind the :class:`~gaca_ros.core.interface.Allocator` API.

Iterations and communication rounds
-----------------------------------
An *iteration* is the paper's Phase 1 + Phase 2. Every agent starts iteration ``k`` from
the same committed lists ``C_{k-1}``, proposes at most one action, and commits ``C_k`` once
it holds the iteration-``k`` proposal of every agent. Because Phase 2 is a deterministic
function of ``C_{k-1}`` and that set of proposals, every agent commits the very same
``C_k``: the allocation never forks, whatever the topology or message loss.

More (design notes, measurements): docs/modules.md, ``gaca_ros.core.gaca.agent``.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from gaca_ros.core.algorithms import default_lost_after
from gaca_ros.core.gaca.actions import Action, CandidateTable, apply_action
from gaca_ros.core.gaca.allocation import Allocation
from gaca_ros.core.gaca.config import GacaConfig
from gaca_ros.core.gaca.consensus import EMPTY, TOMBSTONE, Delta
from gaca_ros.core.gaca.engine import (candidate_table, commit_iteration, groups_of,
                                       initial_allocation)
from gaca_ros.core.interface import AgentState, readonly
from gaca_ros.core.topology import Adjacency, diameter, is_connected, world_adjacency
from gaca_ros.core.world import World

ALGORITHM = "gaca"


@dataclass(frozen=True)
class Heard:
    """A received GACA state, decoded once however many receivers share the object."""

    iteration: int
    digest: str
    live: frozenset[int]
    own: Delta
    relay: tuple[tuple[int, int, str, Delta], ...]
    need: frozenset[int]


_PARSED: "weakref.WeakKeyDictionary[AgentState, Heard]" = weakref.WeakKeyDictionary()


def parse_state(state: AgentState) -> Heard:
    """Decode the sender's own proposal (from its lists and ``undo``) and its relays."""
    heard = _PARSED.get(state)
    if heard is None:
        payload = state.payload
        idx = list(map(int, payload["undo"]["tasks"]))
        assert state.o is not None, "a GACA state carries o (checked on receipt)"
        own = Delta(tuple(idx), tuple(state.z[idx].tolist()), tuple(state.o[idx].tolist()),
                    tuple(state.y[idx].tolist()), joins=tuple(payload.get("joins", ())))
        relay = tuple((int(r["iteration"]), int(r["agent"]), str(r["digest"]),
                       Delta.from_wire(r)) for r in payload["relay"])
        # map(int, ...): one C loop per list, where a generator costs a frame per agent
        heard = _PARSED[state] = Heard(
            int(payload["iteration"]), str(payload["digest"]),
            frozenset(map(int, payload["live"])), own, relay,
            frozenset(map(int, payload["need"])))
    return heard


def committed_lists(state: AgentState, heard: Heard, n_agents: int) -> Allocation:
    """The sender's committed lists: its proposal with the ``undo`` values put back."""
    z, o, y = (np.array(a) for a in (state.z, state.o, state.y))
    undo = state.payload["undo"]
    if undo["tasks"]:
        idx = list(undo["tasks"])
        z[idx], o[idx], y[idx] = undo["z"], undo["o"], undo["y"]
    return Allocation(z.astype(np.int64), o.astype(np.int64), y.astype(float), n_agents,
                      heard.live)


class GacaAgent:
    """GACA for robot ``agent_id``: Phase 1 in :meth:`local_step`, Phase 2 on receipt."""

    def __init__(self, world: World, agent_id: int, *, adjacency: Adjacency | None = None,
                 lost_after: int | None = None, **options: Any) -> None:
        if not 0 <= agent_id < world.n_agents:
            raise ValueError(f"agent_id {agent_id} outside 0..{world.n_agents - 1}")
        self.world = world
        self.agent_id = agent_id
        self.config = GacaConfig.from_options(options)
        self.groups = groups_of(world, self.config.grouping)
        adjacency = world_adjacency(world) if adjacency is None else adjacency
        self.neighbors = frozenset(adjacency[agent_id]) - {agent_id}
        if lost_after is not None and lost_after < 1:
            raise ValueError("lost_after must be at least 1 round")
        hops = diameter(adjacency) if is_connected(adjacency) else len(adjacency)
        self.lost_after = default_lost_after(hops) if lost_after is None else lost_after
        # A proposal heard from agent m is worth forwarding only to neighbours m cannot
        # reach itself; on a complete graph nothing is ever forwarded unasked.
        self._forward = frozenset(m for m in range(world.n_agents)
                                  if not self.neighbors <= (adjacency[m] | {m}))
        self.base = initial_allocation(world, self.config.grouping)
        self.iteration = 1
        self.step = 0
        self._own: Delta | None = None
        self._own_action: Action | None = None
        # iteration -> agent -> (proposal, digest of the committed lists it applies to)
        self._store: dict[int, dict[int, tuple[Delta, str]]] = {1: {}}
        self._fresh: set[tuple[int, int]] = set()
        self._requests: dict[int, tuple[int, frozenset[int]]] = {}
        self._need: frozenset[int] = frozenset()
        self._silent: dict[int, int] = {}
        self._last_heard: dict[int, int] = {}
        self._joiners: set[int] = set()
        self._iteration_step = 0
        self._seen = [0] * world.n_agents
        self._converged = False
        self.lost: set[int] = set()
        self.counters: dict[str, int] = {}

    # ----------------------------------------------------------------- Allocator API
    def local_step(self) -> None:
        """Phase 1 for the current iteration, once per iteration."""
        self.step += 1
        if self._converged or self._own is not None:
            return
        joins = tuple(sorted(self._joiners - self.base.live))
        action = None
        if self.agent_id in self.base.live:
            action = self.table.best_action(self.agent_id)
        self._own_action = action
        if action is None:
            self._own = Delta((), (), (), (), joins=joins)
        else:
            z, o, y = apply_action(self.world, self.groups, self.base, action, self.config)
            delta = Delta.between(self.base, z, o, y)
            self._own = Delta(delta.tasks, delta.z, delta.o, delta.y, joins=joins)
        if self.agent_id in self.base.live:
            self._remember(self.iteration, self.agent_id, self._own, self.base.digest)

    def outgoing_state(self) -> AgentState:
        own = self._own if self._own is not None else EMPTY
        z, o, y = own.lists(self.base)
        idx = list(own.tasks)
        undo = {"tasks": idx, "z": self.base.z[idx].tolist(), "o": self.base.o[idx].tolist(),
                "y": self.base.y[idx].tolist()}
        payload = {"iteration": self.iteration, "digest": self.base.digest,
                   "live": sorted(self.base.live), "undo": undo, "joins": list(own.joins),
                   "relay": self._relay(), "need": sorted(self._need)}
        s = list(self._seen)
        s[self.agent_id] = self.iteration
        return AgentState(ALGORITHM, self.agent_id, self.step, readonly(z, np.int64),
                          readonly(y, float), readonly(s, float), o=readonly(o, np.int64),
                          done=self.converged(), payload=payload)

    def incoming_states(self, states: Sequence[AgentState]) -> None:
        """Phase 2: collect proposals (direct and relayed) and commit every iteration whose
        proposals are all in; declare peers lost that stay silent too long."""
        for state in states:
            if state.sender not in self.neighbors or state.algorithm != ALGORITHM:
                self._count("ignored_sender")
                continue
            self._last_heard[state.sender] = self.step
            self._absorb(state)
        self._commit_ready()
        if self._converged:
            # after convergence a neighbour's silence is the only sign it is gone
            gone = sorted(m for m in self.neighbors & self.base.live
                          if self.step - self._last_heard.get(m, 0) > self.lost_after)
            if gone:
                self._start_iteration()
            self._silent.update({m: self.lost_after for m in gone})
        # also while not live itself: the live agents it waits for may all have died
        for agent in self._missing():
            self._silent[agent] = self._silent.get(agent, 0) + 1
            if self._silent[agent] > self.lost_after:
                self._count("declared_lost")
                self._remember(self.iteration, agent, TOMBSTONE, self.base.digest)
        self._commit_ready()
        started_now = self._iteration_step == self.step
        self._need = frozenset() if started_now else frozenset(self._missing())

    def converged(self) -> bool:
        """Nothing left to do: the last iteration changed nothing, and this agent takes
        part (an agent alive but outside ``live`` still has to rejoin)."""
        return self._converged and self.agent_id in self.base.live

    def route(self) -> list[int]:
        return list(self.base.routes[self.agent_id])

    def believed_owners(self) -> np.ndarray:
        return self.base.owners()

    def live_agents(self) -> frozenset[int]:
        """The agents taking part in the committed allocation (lost ones released)."""
        return self.base.live

    # ------------------------------------------------------------------ internals
    @property
    def table(self) -> CandidateTable:
        """Every action available on the committed lists (shared by identical robots)."""
        return candidate_table(self.world, self.base, self.config)

    @property
    def own_action(self) -> Action | None:
        """The action this agent proposed in the current iteration (None: no proposal)."""
        return self._own_action

    def _count(self, reason: str) -> None:
        self.counters[reason] = self.counters.get(reason, 0) + 1

    def _remember(self, iteration: int, agent: int, delta: Delta, digest: str) -> None:
        if iteration == self.iteration and digest != self.base.digest:
            self._count("digest_mismatch")
            return
        slot = self._store.get(iteration)
        if slot is None:
            slot = self._store[iteration] = {}
        held = slot.get(agent)
        # a real proposal beats a tombstone
        if held is None or (held[0].lost and not delta.lost):
            slot[agent] = (delta, digest)
            if agent in self._forward or delta.lost:
                self._fresh.add((iteration, agent))
            if iteration > self._seen[agent]:
                self._seen[agent] = iteration

    def _missing(self) -> set[int]:
        if self._converged:
            return set()
        have = self._store.get(self.iteration, {})
        return set(self.base.live) - set(have)

    def _relay(self) -> list[dict[str, Any]]:
        """Proposals to forward: fresh ones others cannot hear directly (and tombstones),
        this agent's own previous proposal, and any a neighbour asked for."""
        wanted: set[tuple[int, int]] = {(k, m) for k, m in self._fresh if k in self._store}
        if self.iteration - 1 in self._store:
            wanted.add((self.iteration - 1, self.agent_id))
        for iteration, agents in self._requests.values():
            have = self._store.get(iteration, {})
            wanted |= {(iteration, m) for m in agents if m in have}
        wanted.discard((self.iteration, self.agent_id))
        self._fresh.clear()
        return [self._store[k][m][0].to_wire(m, k, self._store[k][m][1])
                for k, m in sorted(wanted) if m in self._store[k]]

    def _absorb(self, state: AgentState) -> None:
        heard = parse_state(state)
        if heard.need:
            self._requests[state.sender] = (heard.iteration, heard.need)
        else:
            self._requests.pop(state.sender, None)
        ahead = heard.iteration - self.iteration
        if ahead > 0 or (ahead == 0 and heard.digest != self.base.digest):
            # a neighbour further on has committed what this agent would commit next (or
            # it is the other side of a fork): take its lists and catch up
            if not self._adopt(state, heard):
                return
        if state.sender not in self.base.live:
            # not a participant (yet): it asks to join, and its relays still count
            if state.sender not in self._joiners:
                self._joiners.add(state.sender)
                if self._converged:
                    self._start_iteration()
        elif heard.iteration >= self.iteration:
            self._remember(heard.iteration, state.sender, heard.own, heard.digest)
        for k, agent, digest, delta in heard.relay:
            if k >= self.iteration:
                self._remember(k, agent, delta, digest)

    def _adopt(self, state: AgentState, heard: Heard) -> bool:
        """Take over a neighbour's committed lists (late start, restart, lagging, fork)."""
        if heard.iteration == self.iteration and heard.digest > self.base.digest:
            self._count("digest_mismatch")
            return False  # the other side of the fork adopts ours
        lists = committed_lists(state, heard, self.world.n_agents)
        if lists.digest != heard.digest:
            self._count("bad_state")
            return False
        self._count("adopted")
        self.base = lists
        self.iteration = heard.iteration
        self._store = {self.iteration: {}}
        self._converged = False
        self._own = None
        self._own_action = None
        self._silent.clear()
        self._iteration_step = self.step
        return True

    def _start_iteration(self) -> None:
        self._converged = False
        self.iteration += 1
        self._store = {k: v for k, v in self._store.items() if k >= self.iteration - 1}
        digest = self.base.digest
        self._store[self.iteration] = {m: held for m, held in
                                       self._store.get(self.iteration, {}).items()
                                       if held[1] == digest}
        self._own = None
        self._own_action = None
        self._silent.clear()
        self._iteration_step = self.step

    def _commit_ready(self) -> None:
        while not self._converged and not self._missing():
            self._commit()

    def _commit(self) -> None:
        """Phase 2 over the complete set of iteration-k proposals, then start k+1."""
        received = {m: held[0] for m, held in self._store[self.iteration].items()
                    if m in self.base.live}
        outcome = commit_iteration(self.world, self.base, self.config, received)
        for _ in outcome.invalid:
            self._count("invalid_proposal")
        self.lost |= set(outcome.lost)
        self.lost -= set(outcome.joined)
        self._joiners -= set(outcome.joined)
        self.base = outcome.base
        if not self.base.live:
            # every participant is gone: carry on alone (another survivor doing the same
            # forks, and fork healing merges the two)
            base = self.base
            self.base = Allocation(base.z, base.o, base.y, base.n_agents,
                                   frozenset({self.agent_id}))
        if outcome.changed or self._joiners - self.base.live:
            self._start_iteration()  # (pending joiners: the next proposal admits them)
        else:
            self._converged = True
