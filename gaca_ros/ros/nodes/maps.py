"""``nav_msgs/OccupancyGrid`` <-> :class:`~gaca_ros.core.maps.OccupancyGrid` (thin).

What ``/map`` carries, both ways: the simulated fleet publishes its scenario's map as Nav2's
``map_server`` does (transient local, frame ``map``), and a fleet robot costs its tasks on
the grid it receives. Every rule (thresholds, inflation, search) lives in core.maps.
"""

from __future__ import annotations

from array import array
from typing import Any

from nav_msgs.msg import OccupancyGrid as GridMsg

from gaca_ros.core.maps import OccupancyGrid, grid_from_occupancy
from gaca_ros.ros.protocol import topics


def occupancy_msg(grid: OccupancyGrid, stamp: Any) -> GridMsg:
    """The grid as map_server publishes it: data row-major from the bottom row."""
    msg = GridMsg()
    msg.header.frame_id = topics.FRAME_ID
    msg.header.stamp = stamp
    msg.info.map_load_time = stamp
    msg.info.resolution = float(grid.resolution)
    msg.info.width, msg.info.height = grid.width, grid.height
    msg.info.origin.position.x, msg.info.origin.position.y = (float(v) for v in grid.origin)
    msg.info.origin.orientation.w = 1.0
    msg.data = array("b", grid.cells.tobytes())  # int8 cells, bottom row first
    return msg


def grid_of(msg: GridMsg, name: str = topics.MAP) -> OccupancyGrid:
    """The grid a received map holds (a MapError names what is wrong with it)."""
    info = msg.info
    q = info.origin.orientation
    return grid_from_occupancy(info.width, info.height, info.resolution,
                               (info.origin.position.x, info.origin.position.y),
                               (q.x, q.y, q.z, q.w), msg.data, name=name)
