"""Travel costs through a building: map_server maps, grid distances, cost models.

Pure (numpy, scipy, Pillow; never rclpy). ``load_map`` reads a Nav2 map, ``GridCosts``
searches it, every cost source sits behind :class:`CostModel`, and ``map_rgb`` /
``map_png`` draw a map. docs/maps.md
"""

from gaca_ros.core.maps.costs import (CostModel, EuclideanCosts, MatrixCosts, map_cost_model,
                                      world_costs)
from gaca_ros.core.maps.grid import GridCosts
from gaca_ros.core.maps.mapfile import (MapError, OccupancyGrid, grid_from_occupancy,
                                        load_map, make_grid)
from gaca_ros.core.maps.render import map_extent, map_png, map_rgb

__all__ = ["CostModel", "EuclideanCosts", "GridCosts", "MapError", "MatrixCosts",
           "OccupancyGrid", "grid_from_occupancy", "load_map", "make_grid",
           "map_cost_model", "map_extent", "map_png", "map_rgb", "world_costs"]
