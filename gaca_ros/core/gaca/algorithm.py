"""GACA's descriptor for the registry of ``core.algorithms`` (docs/gaca.md)."""

from gaca_ros.core.algorithms import Algorithm
from gaca_ros.core.gaca.agent import GacaAgent
from gaca_ros.core.state_checks import check_gaca_state

ALGORITHM = Algorithm(name="gaca", factory=GacaAgent, state_check=check_gaca_state, listed=0,
                      hetero=True)
