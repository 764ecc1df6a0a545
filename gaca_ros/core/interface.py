"""The one small interface every allocation algorithm implements.

A communication round is: every agent runs :meth:`Allocator.local_step`, publishes
:meth:`Allocator.outgoing_state`, and then consumes the states its neighbours published in
that round through :meth:`Allocator.incoming_states`. The in-process simulator and the ROS
robot node drive the very same objects, which is what makes "same world, same seed, same
allocation" hold across transports.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, Protocol, Sequence, runtime_checkable

import numpy as np

#: Owner value meaning "no agent holds this task" in :meth:`Allocator.believed_owners`.
UNASSIGNED = -1


@dataclass(frozen=True, eq=False)
class AgentState:
    """What one agent broadcasts in one round.

    ``z``, ``y`` and ``s`` are the lists every auction-consensus algorithm shares (owner or
    group per task, bid per task, timestamp per agent); ``o`` is GACA's ordering list.
    ``payload`` carries algorithm-specific, JSON-serialisable extras and ``done`` says the
    sender has locally converged, so a receiver can stop waiting for its later rounds.
    """

    algorithm: str
    sender: int
    step: int
    z: np.ndarray
    y: np.ndarray
    s: np.ndarray
    o: np.ndarray | None = None
    done: bool = False
    payload: Mapping[str, Any] = field(default_factory=dict)


@runtime_checkable
class Allocator(Protocol):
    """One agent's instance of a decentralised allocation algorithm."""

    agent_id: int

    def local_step(self) -> None:
        """Phase 1: decide this round's own action from local knowledge only."""

    def outgoing_state(self) -> AgentState:
        """The state to broadcast to neighbours this round."""

    def incoming_states(self, states: Sequence[AgentState]) -> None:
        """Phase 2: consensus over the neighbours' states received this round."""

    def converged(self) -> bool:
        """True once this agent has locally decided that the allocation is final."""

    def route(self) -> list[int]:
        """This agent's own tasks in visiting order."""

    def believed_owners(self) -> np.ndarray:
        """Owner per task as this agent believes it (``UNASSIGNED`` where none)."""


class AllocatorFactory(Protocol):
    """Builds agent ``agent_id``'s allocator for ``world`` (see ``core.algorithms``)."""

    def __call__(self, world: Any, agent_id: int, **options: Any) -> Allocator: ...


def validate_state_shape(state: AgentState, n_agents: int, n_tasks: int) -> None:
    """Raise ``ValueError`` when a state's list lengths do not fit the world."""
    if not 0 <= state.sender < n_agents:
        raise ValueError(f"sender {state.sender} outside 0..{n_agents - 1}")
    for name, arr, size in (("z", state.z, n_tasks), ("y", state.y, n_tasks),
                            ("s", state.s, n_agents)):
        if arr.shape != (size,):
            raise ValueError(f"list '{name}' has shape {arr.shape}, expected ({size},)")
    if state.o is not None and state.o.shape != (n_tasks,):
        raise ValueError(f"list 'o' has shape {state.o.shape}, expected ({n_tasks},)")


def readonly(arr: Sequence[float] | np.ndarray, dtype: Any) -> np.ndarray:
    """A read-only copy: states are shared between receivers and must not be mutated."""
    out = np.array(arr, dtype=dtype, copy=True)
    out.setflags(write=False)
    return out
