"""GACA, the Grouping Auction-Consensus Algorithm (Rodriguez, Koenig, Dong, Lu).

``GacaAgent`` is the per-robot allocator; the submodules hold the paper's pieces:
``allocation`` (the shared lists), ``actions`` (Phase 1), ``consensus`` (Phase 2).
"""

from gaca_ros.core.gaca.agent import GacaAgent
from gaca_ros.core.gaca.config import GacaConfig

__all__ = ["GacaAgent", "GacaConfig"]
