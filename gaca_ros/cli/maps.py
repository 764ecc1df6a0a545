"""``gaca maps``: inspect a Nav2 map_server map, draw it, or place free points on it.

Prints one JSON object (size, resolution, origin, free cells before and after inflation,
the connected free regions); ``--png`` writes the map as the allocators see it (one pixel
per cell: free white, occupied black, unknown grey, inflated light grey); ``--points N``
adds N seeded points in distinct free cells of the largest region (what ``gaca worlds
--map`` places robots and tasks with). docs/maps.md
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from gaca_ros.cli import UsageError
from gaca_ros.core.maps import GridCosts, MapError, map_cost_model, map_png
from gaca_ros.core.maps.mapfile import FREE


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("maps", help="inspect or draw a Nav2 map; place free points on it",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("map", type=Path, help="map_server YAML (image beside it)")
    p.add_argument("--inflation-radius", type=float, default=0.0, metavar="R",
                   help="free cells within R m of an obstacle block (default: 0)")
    p.add_argument("--png", type=Path, default=None, metavar="FILE",
                   help="write the map as a PNG, one pixel per cell (refuses an existing "
                   "file)")
    p.add_argument("--points", type=int, default=0, metavar="N",
                   help="N seeded points in distinct free cells of the largest region")
    p.add_argument("--seed", type=int, default=0, help="seed of --points (default: 0)")
    p.set_defaults(run=run)


def describe(model: GridCosts) -> dict[str, Any]:
    """The figures ``gaca maps`` prints for a map and inflation radius."""
    grid = model.grid
    labels = model.regions()
    regions = sorted(np.bincount(labels).tolist(), reverse=True) if labels.size else []
    return {"map": grid.name, "width": grid.width, "height": grid.height,
            "resolution": grid.resolution, "origin": list(grid.origin),
            "size_m": [grid.width * grid.resolution, grid.height * grid.resolution],
            "cells": {"free": int((grid.cells == FREE).sum()),
                      "occupied": int((grid.cells > 0).sum()),
                      "unknown": int((grid.cells < 0).sum())},
            "inflation_radius": model.inflation_radius,
            "free_after_inflation": int(model.free.sum()),
            "regions": {"count": len(regions), "largest": regions[:5]}}


def run(args: argparse.Namespace) -> int:
    if args.points < 0 or args.seed < 0:
        raise UsageError("--points and --seed must not be negative")
    if args.png is not None and args.png.exists():
        raise UsageError(f"--png {args.png} exists; refusing to overwrite it")
    try:
        model = map_cost_model(args.map, args.inflation_radius)
        out = describe(model)
        if args.points:
            out["points"] = np.round(model.free_points(args.points, args.seed), 6).tolist()
    except MapError as exc:
        raise UsageError(str(exc)) from None
    if args.png is not None:
        args.png.write_bytes(map_png(model))
        print(f"wrote {args.png}", file=sys.stderr)
    sys.stdout.write(json.dumps(out) + "\n")
    return 0
