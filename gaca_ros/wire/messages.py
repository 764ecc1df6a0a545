"""The messages of the ROS graph as Python values, and why a received one is refused.

Plain frozen dataclasses, one per message kind (``world``, ``state``, ``result``,
``oracle``), so nodes, the coordinator's campaign and tests build and read messages without
touching JSON. Their wire form is fixed by the schema files in ``msg_schemas/`` and
produced by :mod:`gaca_ros.wire.codec`; :class:`CodecError` is what every refusal raises, with a
``reason`` from :data:`REASONS` so a node counts drops without parsing error text.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

from gaca_ros.core.interface import AgentState
from gaca_ros.core.world import World

#: Why a message was rejected. Decode failures use the codec's own codes; ``stale`` and the
#: transport's other drop reasons (see ``gaca_ros.ros.protocol.rounds``) share the same counters.
REASONS = (
    "json",       # not JSON text (or not a JSON object)
    "size",       # larger than the receiver's limit (bytes, agents or tasks)
    "kind",       # a different message kind than the topic carries
    "version",    # a schema version this codec has no file for
    "schema",     # breaks the schema: missing or unknown field, wrong type, out of range
    "world",      # the world object is invalid (``world_from_dict`` refused it)
    "world_id",   # belongs to another world than the one the receiver is working on
    "algorithm",  # a state of another algorithm than the world's
    "sender",     # sender id outside the world's agents
    "length",     # a list whose length does not fit the world
    "nan",        # NaN, a null where a number is required, or a non-finite literal
    "stale",      # a state of a round the receiver has already completed
)

#: Largest message accepted by default (characters of JSON text).
DEFAULT_MAX_BYTES = 8 * 1024 * 1024

MESSAGE_KINDS = ("world", "state", "result", "oracle")


class CodecError(ValueError):
    """A message was rejected; ``reason`` is one of :data:`REASONS`, ``path`` the field."""

    def __init__(self, reason: str, detail: str, path: tuple[str | int, ...] = ()) -> None:
        if reason not in REASONS:
            raise ValueError(f"unknown codec reason {reason!r}")
        self.reason = reason
        self.detail = detail
        self.path = path
        super().__init__(str(self))

    def __str__(self) -> str:
        where = "".join(f"[{k}]" if isinstance(k, int) else f".{k}" for k in self.path)
        return f"{self.reason}: {where.lstrip('.')}: {self.detail}" if where else \
            f"{self.reason}: {self.detail}"

    def at(self, key: str | int) -> CodecError:
        """The same error one level further out, so the message names the whole path."""
        return CodecError(self.reason, self.detail, (key, *self.path))



@dataclass(frozen=True)
class WorldMessage:
    """A world to allocate with one algorithm configuration (``world.v1``)."""

    world_id: str
    world: World
    algorithm: str
    options: Mapping[str, Any] = field(default_factory=dict)
    topology: str = "full"
    loss: float = 0.0
    seed: int = 0
    max_rounds: int | None = None
    refine: bool = False
    oracle: bool = False
    label: str = ""


@dataclass(frozen=True)
class StateMessage:
    """One robot's state of one round plus the termination handshake (``state.v1``)."""

    world_id: str
    round: int
    state: AgentState
    conv: tuple[bool, ...] = ()
    final: bool = False
    stop: int | None = None
    converged: bool | None = None

    @property
    def sender(self) -> int:
        return self.state.sender


@dataclass(frozen=True)
class Counters:
    """A robot's transport figures for one world (part of ``result.v1``)."""

    sent: int = 0
    sent_bytes: int = 0
    received: int = 0
    resends: int = 0
    timeouts: int = 0
    lost_peers: tuple[int, ...] = ()  # still lost when the robot stopped
    catch_ups: int = 0
    dropped: Mapping[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class ResultMessage:
    """One robot's final result for one world (``result.v1``)."""

    world_id: str
    robot: int
    route: tuple[int, ...]
    iterations: int | None
    rounds: int
    converged: bool
    cost: float
    owners: tuple[int, ...]
    reason: str | None = None
    seconds: float = 0.0
    counters: Counters = field(default_factory=Counters)


@dataclass(frozen=True)
class OracleMessage:
    """The oracle's answer for one world (``oracle.v1``)."""

    world_id: str
    world: str
    cost: float | None
    optimal: bool
    gap: float | None
    routes: tuple[tuple[int, ...], ...]
    seconds: float
    solver: str
    error: str | None = None
