"""Travel costs through a building: map_server maps, grid distances, cost models.

Pure (numpy, scipy, Pillow; never rclpy). ``load_map`` reads a Nav2 map, ``GridCosts``
searches it, and every cost source sits behind :class:`CostModel`. docs/maps.md
"""

from gaca_ros.core.maps.costs import (CostModel, EuclideanCosts, MatrixCosts, map_cost_model,
                                      world_costs)
from gaca_ros.core.maps.grid import GridCosts
from gaca_ros.core.maps.mapfile import MapError, OccupancyGrid, load_map, make_grid

__all__ = ["CostModel", "EuclideanCosts", "GridCosts", "MapError", "MatrixCosts",
           "OccupancyGrid", "load_map", "make_grid", "map_cost_model", "world_costs"]
