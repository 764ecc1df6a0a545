"""Registry of the decentralized allocators: one :class:`Algorithm` descriptor each.

An algorithm is a package of ``gaca_ros.core`` with an ``algorithm`` module whose
``ALGORITHM`` describes it (its allocator factory, the semantic check of its states, the
payload schema ``msg_schemas/payload.<name>.v1.json`` and the options it takes from the run
settings); the registry finds those modules, so adding an algorithm is one package plus
one schema. The simulator, the command line, the codec and the robot node use it by name.
"""

from __future__ import annotations

import pkgutil
from dataclasses import dataclass, field
from functools import cache
from importlib import import_module
from typing import Any, Callable, Mapping

from gaca_ros.core.interface import Allocator, AgentState
from gaca_ros.core.world import World


@dataclass(frozen=True)
class Algorithm:
    """What the rest of the code needs to know about one decentralized allocator."""

    name: str
    #: ``factory(world, agent_id, **options)``: the allocator of one robot.
    factory: Callable[..., Allocator]
    #: Raises ``core.state_checks.StateError`` for a received state that passes the schema
    #: but means nothing in the world (``None``: the shape check alone).
    state_check: Callable[[AgentState, int, int], None] | None = None
    #: ``make_allocator`` keyword -> the run-settings field it is read from.
    options: Mapping[str, str] = field(default_factory=dict)
    #: A run-settings field whose value is part of the label (``cbba-minsum``), and its
    #: values; the first is the default.
    variant: str | None = None
    variants: tuple[str, ...] = ()
    #: Place in listings (help, error messages), lowest first.
    listed: int = 100
    #: The allocator honours heterogeneous worlds (capabilities, capacities, windows, the
    #: objective); the online layer hands a heterogeneous epoch of an algorithm without it
    #: to ``core.online.epoch.schedule_allocator`` instead.
    hetero: bool = False

    @property
    def payload_schema(self) -> str:
        """The schema of this algorithm's state payload, in ``msg_schemas/``."""
        return f"payload.{self.name}.v1.json"

    def settings_options(self, settings: Any) -> dict[str, Any]:
        """``make_allocator`` keywords from run settings (any object with the fields)."""
        return {option: getattr(settings, name) for option, name in self.options.items()}

    def label(self, variant: str | None = None) -> str:
        """The label's base: the name, with the variant (or the default one) if it has any."""
        if not self.variants:
            return self.name
        return f"{self.name}-{variant or self.variants[0]}"


@cache
def registry() -> Mapping[str, Algorithm]:
    """Every algorithm: the ``ALGORITHM`` of each ``gaca_ros.core.<package>.algorithm``."""
    import gaca_ros.core as core

    found: dict[str, Algorithm] = {}
    for package in pkgutil.iter_modules(core.__path__):
        if not package.ispkg:
            continue
        path = [f"{core.__path__[0]}/{package.name}"]
        if any(m.name == "algorithm" for m in pkgutil.iter_modules(path)):
            spec = import_module(f"gaca_ros.core.{package.name}.algorithm").ALGORITHM
            found[spec.name] = spec
    return dict(sorted(found.items(), key=lambda item: (item[1].listed, item[0])))


def descriptor(name: str) -> Algorithm:
    """The descriptor of ``name``; a ValueError naming the known ones otherwise."""
    try:
        return registry()[name]
    except KeyError:
        raise ValueError(
            f"unknown algorithm '{name}'; choose from {', '.join(registry())}") from None


def __getattr__(name: str) -> Any:
    if name == "ALGORITHMS":  # found on first use, after this module is initialised
        return tuple(registry())
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def default_lost_after(hops: int) -> int:
    """Rounds of silence before an allocator presumes a peer gone, for a graph of ``hops``
    diameter: ``4 * hops + 8``. Lossless news crosses the graph in ``hops`` rounds, so only
    a silent robot, not loss or relaying, goes that long unheard. Shared by every
    allocator, so GACA and CBBA give up on a dead robot after the same time."""
    return 4 * hops + 8


def make_allocator(algorithm: str, world: World, agent_id: int, *, exchange: bool = False,
                   **options: Any) -> Allocator:
    """Agent ``agent_id``'s allocator for ``world``; options are algorithm keywords.

    Every factory accepts ``adjacency`` (the communication graph the run uses, see
    ``core.topology``; ``None`` means the world's own ``comm`` or fully connected) besides its
    own keywords, so callers can pass it uniformly. ``exchange=True`` runs the
    decentralized exchange phase after the algorithm converges (``core.exchange``), for any
    algorithm of the registry.
    """
    allocator = descriptor(algorithm).factory(world, agent_id, **options)
    if not isinstance(exchange, bool):
        raise ValueError(f"exchange must be a bool, got {exchange!r}")
    if exchange:
        from gaca_ros.core.exchange import ExchangeAgent

        return ExchangeAgent(allocator, world, adjacency=options.get("adjacency"))
    return allocator
