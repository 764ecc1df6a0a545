"""A map as a picture: RGB pixels for figures, dashboards and PNG files (pure, no GUI).

One colour per kind of cell, so a figure drawn over it reads the same everywhere: free
white, occupied black, unknown mid grey, free but inside the inflation radius light grey.
``map_rgb`` gives image rows top first (as a PNG or ``imshow(origin="upper")`` wants them);
``map_extent`` the world box for ``imshow(extent=...)``. docs/maps.md
"""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

from gaca_ros.core.maps.grid import GridCosts
from gaca_ros.core.maps.mapfile import FREE, OccupancyGrid

#: RGB of free, occupied, unknown and inflated (free but too near an obstacle) cells.
COLOURS = {"free": (255, 255, 255), "occupied": (0, 0, 0), "unknown": (128, 128, 128),
           "inflated": (205, 205, 205)}


def map_rgb(source: OccupancyGrid | GridCosts) -> np.ndarray:
    """``(height, width, 3)`` uint8 pixels, top image row first. A :class:`GridCosts`
    also shows its inflation (free cells it treats as blocked)."""
    grid = source.grid if isinstance(source, GridCosts) else source
    cells = grid.cells
    out = np.empty((*cells.shape, 3), dtype=np.uint8)
    out[cells == FREE] = COLOURS["free"]
    out[cells > 0] = COLOURS["occupied"]
    out[cells < 0] = COLOURS["unknown"]
    if isinstance(source, GridCosts):
        out[(cells == FREE) & ~source.free] = COLOURS["inflated"]
    return np.flipud(out)


def map_png(source: OccupancyGrid | GridCosts) -> bytes:
    """The pixels of :func:`map_rgb` as a PNG file's bytes (one pixel per cell)."""
    buffer = io.BytesIO()
    Image.fromarray(map_rgb(source), mode="RGB").save(buffer, format="PNG")
    return buffer.getvalue()


def map_extent(grid: OccupancyGrid) -> tuple[float, float, float, float]:
    """(left, right, bottom, top) of the map in world metres."""
    ox, oy = grid.origin
    return (ox, ox + grid.width * grid.resolution, oy, oy + grid.height * grid.resolution)
