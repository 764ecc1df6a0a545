"""CBBA's descriptor for the registry of ``core.algorithms`` (docs/cbba.md): its scoring
(``RunSettings.cbba_score``) is an option and part of the label (``cbba-minsum``)."""

from gaca_ros.core.algorithms import Algorithm
from gaca_ros.core.cbba.agent import SCORES, CbbaAgent
from gaca_ros.core.state_checks import check_cbba_state

ALGORITHM = Algorithm(name="cbba", factory=CbbaAgent, state_check=check_cbba_state,
                      options={"score": "cbba_score"}, variant="cbba_score", variants=SCORES,
                      listed=1, hetero=True)
