"""One robot's GACA instance behind the :class:`~gaca_ros.core.interface.Allocator` API.

Iterations and communication rounds
-----------------------------------
An *iteration* is the paper's Phase 1 + Phase 2. Every agent starts iteration ``k`` from
the same committed lists ``C_{k-1}``, proposes at most one action, and commits ``C_k`` once
it holds the iteration-``k`` proposal of every agent. Because Phase 2 is a deterministic
function of ``C_{k-1}`` and that set of proposals, every agent commits the very same
``C_k``: the allocation never forks, whatever the topology or message loss.

On a fully connected, lossless network one round delivers every proposal, so rounds and
iterations coincide, as in the paper. Otherwise proposals travel further inside the
states (``payload["relay"]``, see below): on a multi-hop graph an iteration takes as many
rounds as proposals need to cross it, and a lost message costs a round, not correctness.
The timestamp list ``s`` records, per agent, the latest iteration whose proposal this
agent holds, which is what tells stale information from fresh.

What a state carries
--------------------
``z, o, y``: the paper's lists after this agent's own Phase 1 (its proposal).
``payload``: ``iteration`` (``k``), ``digest`` (of ``C_{k-1}``), ``undo`` (the tasks the
proposal changed with their committed values, so a receiver recovers both the proposal and
``C_{k-1}`` from one message), ``relay`` (other agents' proposals a neighbour may lack),
``need`` (agents beyond the neighbourhood whose iteration-``k`` proposal this agent
still lacked after the last round; neighbours answer from what they hold). Every state also
relays its sender's own previous proposal, so a receiver that lost a direct message catches
up from the sender's next state.

Convergence: iteration ``k`` in which no agent proposed anything; every agent sees the
same empty set of proposals, so they all stop at the same iteration (paper: "no agent
proposes a new action and all senders agree").
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from gaca_ros.core.gaca.actions import Action, CandidateTable, apply_action
from gaca_ros.core.gaca.allocation import Allocation
from gaca_ros.core.gaca.config import GacaConfig
from gaca_ros.core.gaca.consensus import EMPTY, Delta
from gaca_ros.core.gaca.engine import (candidate_table, commit_iteration, groups_of,
                                       initial_allocation)
from gaca_ros.core.interface import AgentState, readonly
from gaca_ros.core.topology import Adjacency, world_adjacency
from gaca_ros.core.world import World

ALGORITHM = "gaca"

@dataclass(frozen=True)
class Heard:
    """A received GACA state, decoded once however many receivers share the object."""

    iteration: int
    digest: str
    own: Delta
    relay: tuple[tuple[int, int, Delta], ...]
    need: frozenset[int]


_PARSED: "weakref.WeakKeyDictionary[AgentState, Heard]" = weakref.WeakKeyDictionary()


def parse_state(state: AgentState) -> Heard:
    """Decode the sender's own proposal (from its lists and ``undo``) and its relays."""
    heard = _PARSED.get(state)
    if heard is None:
        payload = state.payload
        idx = [int(t) for t in payload["undo"]["tasks"]]
        own = Delta(tuple(idx), tuple(state.z[idx].tolist()), tuple(state.o[idx].tolist()),
                    tuple(state.y[idx].tolist()))
        relay = tuple((int(r["iteration"]), int(r["agent"]),
                       Delta(tuple(r["tasks"]), tuple(r["z"]), tuple(r["o"]), tuple(r["y"])))
                      for r in payload["relay"])
        heard = _PARSED[state] = Heard(int(payload["iteration"]), str(payload["digest"]), own,
                                       relay, frozenset(int(m) for m in payload["need"]))
    return heard


class GacaAgent:
    """GACA for robot ``agent_id``: Phase 1 in :meth:`local_step`, Phase 2 on receipt."""

    def __init__(self, world: World, agent_id: int, *, adjacency: Adjacency | None = None,
                 **options: Any) -> None:
        if not 0 <= agent_id < world.n_agents:
            raise ValueError(f"agent_id {agent_id} outside 0..{world.n_agents - 1}")
        self.world = world
        self.agent_id = agent_id
        self.config = GacaConfig.from_options(options)
        self.groups = groups_of(world)
        adjacency = world_adjacency(world) if adjacency is None else adjacency
        self.neighbors = frozenset(adjacency[agent_id]) - {agent_id}
        # A proposal heard from agent m is worth forwarding only to neighbours m cannot
        # reach itself; on a complete graph nothing is ever forwarded unasked.
        self._forward = frozenset(m for m in range(world.n_agents)
                                  if not self.neighbors <= (adjacency[m] | {m}))
        self.base = initial_allocation(world)
        self.iteration = 1
        self.step = 0
        self._own: Delta | None = None
        self._own_action: Action | None = None
        self._store: dict[int, dict[int, Delta]] = {1: {}}
        self._fresh: set[tuple[int, int]] = set()
        self._requests: dict[int, tuple[int, frozenset[int]]] = {}
        self._need: frozenset[int] = frozenset()
        self._seen = [0] * world.n_agents
        self._converged = False
        self.counters: dict[str, int] = {}

    # ----------------------------------------------------------------- Allocator API
    def local_step(self) -> None:
        """Phase 1 for the current iteration, once per iteration."""
        self.step += 1
        if self._converged or self._own is not None:
            return
        action = self.table.best_action(self.agent_id)
        self._own_action = action
        if action is None:
            self._own = EMPTY
        else:
            z, o, y = apply_action(self.world, self.groups, self.base, action, self.config)
            self._own = Delta.between(self.base, z, o, y)
        self._remember(self.iteration, self.agent_id, self._own)

    def outgoing_state(self) -> AgentState:
        own = self._own if self._own is not None else EMPTY
        z, o, y = own.lists(self.base)
        undo = {"tasks": list(own.tasks), "z": self.base.z[list(own.tasks)].tolist(),
                "o": self.base.o[list(own.tasks)].tolist(),
                "y": self.base.y[list(own.tasks)].tolist()}
        payload = {"iteration": self.iteration, "digest": self.base.digest, "undo": undo,
                   "relay": self._relay(), "need": sorted(self._need)}
        s = list(self._seen)
        s[self.agent_id] = self.iteration
        return AgentState(ALGORITHM, self.agent_id, self.step, readonly(z, np.int64),
                          readonly(y, float), readonly(s, float), o=readonly(o, np.int64),
                          done=self._converged, payload=payload)

    def incoming_states(self, states: Sequence[AgentState]) -> None:
        """Phase 2: collect proposals (direct and relayed) and commit every iteration whose
        proposals are all in."""
        for state in states:
            if state.sender not in self.neighbors or state.algorithm != ALGORITHM:
                self._count("ignored_sender")
                continue
            self._absorb(state)
        self._commit_ready()
        self._need = frozenset(self._missing() - self.neighbors - {self.agent_id})

    def converged(self) -> bool:
        return self._converged

    def route(self) -> list[int]:
        return list(self.base.routes[self.agent_id])

    def believed_owners(self) -> np.ndarray:
        return self.base.owners()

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

    def _remember(self, iteration: int, agent: int, delta: Delta) -> None:
        slot = self._store.get(iteration)
        if slot is None:
            slot = self._store[iteration] = {}
        if agent not in slot:
            slot[agent] = delta
            if agent in self._forward:
                self._fresh.add((iteration, agent))
            if iteration > self._seen[agent]:
                self._seen[agent] = iteration

    def _missing(self) -> set[int]:
        have = self._store.get(self.iteration, {})
        if len(have) == self.world.n_agents:
            return set()
        return set(range(self.world.n_agents)) - set(have)

    def _relay(self) -> list[dict[str, Any]]:
        """Proposals to forward: fresh ones others cannot hear directly, and any a
        neighbour asked for in its last state."""
        wanted: set[tuple[int, int]] = {(k, m) for k, m in self._fresh
                                        if m != self.agent_id}
        if self.iteration - 1 in self._store:
            wanted.add((self.iteration - 1, self.agent_id))
        for iteration, agents in self._requests.values():
            have = self._store.get(iteration, {})
            wanted |= {(iteration, m) for m in agents if m in have}
        wanted.discard((self.iteration, self.agent_id))
        self._fresh.clear()
        return [self._store[k][m].to_wire(m, k) for k, m in sorted(wanted)]

    def _absorb(self, state: AgentState) -> None:
        heard = parse_state(state)
        if heard.need:
            self._requests[state.sender] = (heard.iteration, heard.need)
        else:
            self._requests.pop(state.sender, None)
        if heard.iteration == self.iteration and heard.digest != self.base.digest:
            self._count("digest_mismatch")
            return
        if heard.iteration >= self.iteration:
            self._remember(heard.iteration, state.sender, heard.own)
        for k, agent, delta in heard.relay:
            if k >= self.iteration:
                self._remember(k, agent, delta)

    def _commit_ready(self) -> None:
        while not self._converged and not self._missing():
            self._commit()

    def _commit(self) -> None:
        """Phase 2 over the complete set of iteration-k proposals, then start k+1."""
        outcome = commit_iteration(self.world, self.base, self.config,
                                   self._store[self.iteration])
        for _ in outcome.invalid:
            self._count("invalid_proposal")
        self.base = outcome.base
        self._converged = not outcome.changed
        self._store = {k: v for k, v in self._store.items() if k >= self.iteration}
        if not self._converged:
            self.iteration += 1
            self._store.setdefault(self.iteration, {})
            self._own = None
            self._own_action = None
