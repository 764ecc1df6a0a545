"""Registry of allocation algorithms behind the :class:`~gaca_ros.core.interface.Allocator`
interface. Adding an algorithm means adding one entry here; the simulator, the CLI and the
robot node pick it up by name.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

from gaca_ros.core.interface import Allocator
from gaca_ros.core.world import World

#: name -> "module:factory"; imported lazily so a robot only loads what it runs.
_REGISTRY = {
    "gaca": "gaca_ros.core.gaca:GacaAgent",
    "cbba": "gaca_ros.core.cbba.agent:CbbaAgent",
}

ALGORITHMS = tuple(_REGISTRY)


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
    try:
        target = _REGISTRY[algorithm]
    except KeyError:
        raise ValueError(
            f"unknown algorithm '{algorithm}'; choose from {', '.join(ALGORITHMS)}"
        ) from None
    module_name, attr = target.split(":")
    factory = getattr(import_module(module_name), attr)
    allocator = factory(world, agent_id, **options)
    if not isinstance(exchange, bool):
        raise ValueError(f"exchange must be a bool, got {exchange!r}")
    if exchange:
        from gaca_ros.core.exchange import ExchangeAgent

        return ExchangeAgent(allocator, world, adjacency=options.get("adjacency"))
    return allocator
