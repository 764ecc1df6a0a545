"""Occupancy grids read from Nav2 ``map_server`` files (YAML + PGM/PNG image).

The format is the one every Nav2 fleet already carries, so nothing new is invented: a
pixel's occupancy p is ``(255 - v) / 255`` (``v / 255`` with ``negate``); occupied when
``p > occupied_thresh``, free when ``p < free_thresh``, unknown otherwise (``trinary``).
Cells hold the ``nav_msgs/OccupancyGrid`` values (0 free, 100 occupied, -1 unknown) with
row 0 the image's *bottom* row, as ``map_server`` publishes them. Rotated maps (yaw != 0)
are refused rather than half supported. See docs/maps.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from PIL import Image, UnidentifiedImageError

FREE, OCCUPIED, UNKNOWN = 0, 100, -1

#: Defaults of the thresholds when a YAML leaves them out: Nav2 map_saver's defaults.
DEFAULT_OCCUPIED_THRESH = 0.65
DEFAULT_FREE_THRESH = 0.25


class MapError(ValueError):
    """A map, or a point placed on it, is unusable; the message names the file or point."""


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """A 2-D trinary grid: ``cells[row, col]`` in {0, 100, -1}, row 0 at the bottom (min y).

    ``origin`` is the world position of the bottom-left corner of cell (0, 0); ``name``
    identifies the map in error messages (its YAML path when read from a file).
    """

    cells: np.ndarray
    resolution: float
    origin: tuple[float, float]
    name: str = "map"

    @property
    def height(self) -> int:
        return int(self.cells.shape[0])

    @property
    def width(self) -> int:
        return int(self.cells.shape[1])

    def cell_of(self, x: float, y: float) -> tuple[int, int] | None:
        """``(row, col)`` of the cell holding (x, y), or ``None`` outside the map."""
        if not (math.isfinite(x) and math.isfinite(y)):
            return None
        col = math.floor((x - self.origin[0]) / self.resolution)
        row = math.floor((y - self.origin[1]) / self.resolution)
        if 0 <= row < self.height and 0 <= col < self.width:
            return row, col
        return None

    def centre(self, row: int, col: int) -> tuple[float, float]:
        """World position of a cell's centre."""
        return (self.origin[0] + (col + 0.5) * self.resolution,
                self.origin[1] + (row + 0.5) * self.resolution)

    def occupancy_values(self) -> list[int]:
        """The ``nav_msgs/OccupancyGrid.data`` list (row-major from the bottom row)."""
        return self.cells.ravel().tolist()


def make_grid(cells: Any, resolution: float, origin: tuple[float, float] = (0.0, 0.0),
              name: str = "map") -> OccupancyGrid:
    """A validated grid from ``cells[row, col]`` (row 0 at the bottom) in {0, 100, -1}.

    Also the way in for a ``nav_msgs/OccupancyGrid`` received on ``/map``: pass its data
    reshaped to (height, width); values other than 0 (costmap shades, -1) block.
    """
    arr = np.asarray(cells)
    if arr.ndim != 2 or arr.size == 0:
        raise MapError(f"map '{name}': cells must be a non-empty 2-D array, got shape "
                       f"{arr.shape}")
    if not np.issubdtype(arr.dtype, np.integer):
        raise MapError(f"map '{name}': cells must be integers (0 free, 100 occupied, -1 "
                       "unknown)")
    if arr.min() < -1 or arr.max() > 100:
        raise MapError(f"map '{name}': cells must lie in -1..100")
    res = _number(resolution, name, "resolution")
    if res <= 0:
        raise MapError(f"map '{name}': field 'resolution' must be positive, got {res:g}")
    ox, oy = (_number(v, name, "origin") for v in origin)
    out = np.where(arr == 0, FREE, np.where(arr < 0, UNKNOWN, OCCUPIED)).astype(np.int8)
    out.setflags(write=False)
    return OccupancyGrid(cells=out, resolution=res, origin=(ox, oy), name=name)


def grid_from_occupancy(width: int, height: int, resolution: float,
                        position: tuple[float, float], orientation: tuple[float, ...],
                        data: Any, name: str = "/map") -> OccupancyGrid:
    """A grid from the fields of a ``nav_msgs/OccupancyGrid`` (``info.width``, ``height``,
    ``resolution``, ``origin`` position x, y and quaternion x, y, z, w; ``data`` row-major
    from the bottom row). A rotated origin is refused, as a rotated map file is."""
    values = np.asarray(data, dtype=np.int16)
    if width < 1 or height < 1 or values.size != width * height:
        raise MapError(f"map '{name}': {values.size} cells do not fill {width} x {height}")
    qx, qy, qz, qw = (float(v) for v in orientation)
    if abs(qx) > 1e-9 or abs(qy) > 1e-9 or abs(qz) > 1e-9 or abs(abs(qw) - 1.0) > 1e-9:
        raise MapError(f"map '{name}': the origin is rotated (quaternion {qx:g}, {qy:g}, "
                       f"{qz:g}, {qw:g}); only an unrotated map is supported")
    # the message's resolution is a float32: 0.05 arrives as 0.0500000007, which would move
    # inflation edges (0.3 m / res is no longer 6 cells) and cell centres off the file's
    # grid; the shortest decimal that float32 rounds to is the YAML's value
    if isinstance(resolution, float) and math.isfinite(resolution):
        resolution = float(str(np.float32(resolution)))
    return make_grid(values.reshape(height, width), resolution, position, name=name)


def classify(values: np.ndarray, *, negate: bool, occupied_thresh: float,
             free_thresh: float) -> np.ndarray:
    """Trinary cells (image row order) from 8-bit pixel values, by the map_server rule."""
    v = values.astype(np.float64)
    p = v / 255.0 if negate else (255.0 - v) / 255.0
    out = np.full(values.shape, UNKNOWN, dtype=np.int8)
    out[p > occupied_thresh] = OCCUPIED
    out[p < free_thresh] = FREE
    return out


def load_map(path: str | Path) -> OccupancyGrid:
    """Read a ``map_server`` YAML and its image; every malformed field is refused by name."""
    path = Path(path)
    name = str(path)
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise MapError(f"map '{name}': cannot read ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        raise MapError(f"map '{name}': not valid YAML ({exc})") from None
    if not isinstance(doc, dict):
        raise MapError(f"map '{name}': must be a YAML mapping")
    for key in ("image", "resolution", "origin"):
        if key not in doc:
            raise MapError(f"map '{name}': field '{key}' is missing")
    mode = doc.get("mode", "trinary")
    if mode != "trinary":
        raise MapError(f"map '{name}': field 'mode' must be 'trinary', got {mode!r}")
    origin = doc["origin"]
    if not isinstance(origin, list) or len(origin) != 3:
        raise MapError(f"map '{name}': field 'origin' must be [x, y, yaw]")
    ox, oy, yaw = (_number(v, name, "origin") for v in origin)
    if yaw != 0:
        raise MapError(f"map '{name}': field 'origin' has yaw {yaw:g}; only yaw 0 "
                       "(an unrotated map) is supported")
    negate = doc.get("negate", 0)
    if negate not in (0, 1) or isinstance(negate, float):
        raise MapError(f"map '{name}': field 'negate' must be 0 or 1, got {negate!r}")
    occ = _number(doc.get("occupied_thresh", DEFAULT_OCCUPIED_THRESH), name,
                  "occupied_thresh")
    free = _number(doc.get("free_thresh", DEFAULT_FREE_THRESH), name, "free_thresh")
    for key, value in (("occupied_thresh", occ), ("free_thresh", free)):
        if not 0 <= value <= 1:
            raise MapError(f"map '{name}': field '{key}' must lie in [0, 1], got {value:g}")
    if free > occ:
        raise MapError(f"map '{name}': field 'free_thresh' ({free:g}) exceeds "
                       f"'occupied_thresh' ({occ:g})")
    image = doc["image"]
    if not isinstance(image, str) or not image:
        raise MapError(f"map '{name}': field 'image' must be a file name")
    values = _read_image(path.parent / image, name, image)
    cells = classify(values, negate=bool(negate), occupied_thresh=occ, free_thresh=free)
    return make_grid(np.flipud(cells), doc["resolution"], (ox, oy), name=name)


def _read_image(path: Path, name: str, image: str) -> np.ndarray:
    """8-bit grey pixel values, top row first; colour is reduced to Pillow's luma (L)."""
    try:
        with Image.open(path) as img:
            if img.mode in ("I", "I;16", "I;16B", "F"):
                raise MapError(f"map '{name}': image '{image}' is {img.mode}; only 8-bit "
                               "grey or colour images are supported")
            grey = img if img.mode == "L" else img.convert("L")
            return np.asarray(grey, dtype=np.uint8)
    except FileNotFoundError:
        raise MapError(f"map '{name}': field 'image' names '{image}', which does not "
                       "exist") from None
    except (OSError, UnidentifiedImageError) as exc:
        raise MapError(f"map '{name}': image '{image}' cannot be read ({exc})") from None


def _number(value: Any, name: str, key: str) -> float:
    # bool is an int subclass; a resolution of `true` is a typo, not 1.0.
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MapError(f"map '{name}': field '{key}' must be numeric, got {value!r}")
    if not math.isfinite(value):
        raise MapError(f"map '{name}': field '{key}' must be finite")
    return float(value)
