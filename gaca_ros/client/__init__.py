"""Operate a running fleet from Python: :class:`FleetClient` (docs/operating.md).

``FleetClient(domain=N).submit((x, y))`` from a script; ``FleetClient(node)`` and the
``*_async`` methods from inside a running node. :class:`FleetView` is the pure fold of
the fleet's topics that answers both (and the dashboard).
"""

from gaca_ros.client.fleet_client import FleetClient, NoFleetError, TaskHandle
from gaca_ros.client.requests import TaskRequest
from gaca_ros.client.view import FleetView, RobotInfo, TaskInfo

__all__ = ["FleetClient", "FleetView", "NoFleetError", "RobotInfo", "TaskHandle", "TaskInfo",
           "TaskRequest"]
