"""CBBA, the consensus-based bundle algorithm baseline (Choi, Brunet, How); see docs/cbba.md."""

from gaca_ros.core.cbba.agent import SCORES, CbbaAgent

__all__ = ["SCORES", "CbbaAgent"]
