#!/usr/bin/env python3
"""Map cost benchmark: the 20 robots x 80 tasks matrix on a 400 x 400-cell map, then an epoch.

The map is a drawn warehouse (walls, a dividing wall with two doors, rows of racks) at
0.05 m, inflated by 0.2 m. Robots and tasks are seeded in free cells. It prints, per
repeat and as medians: seconds to build the free-cell graph, seconds (wall and CPU) and
searches for the first matrix, then for a re-plan epoch in which the robots stand on 20
served tasks and 5 new tasks join the 60 open ones (issue 20's goals: <= 5 s, <= 0.5 s).
A benchmark, never a test: it prints figures and asserts nothing.

    .venv/bin/python scripts/bench_maps.py --repeats 3
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

from gaca_ros.core.maps import GridCosts, make_grid

SIDE, RES, INFLATION = 400, 0.05, 0.2


def warehouse(side: int) -> np.ndarray:
    """Cells (row 0 at the bottom): shell, a wall at mid-width with two doors, rack rows."""
    cells = np.zeros((side, side), dtype=np.int8)
    cells[[0, -1], :] = cells[:, [0, -1]] = 100
    mid = side // 2
    cells[:, mid:mid + 4] = 100
    for door in (side // 5, 3 * side // 4):
        cells[door:door + 24, mid:mid + 4] = 0
    for col in range(20, side - 20, 36):
        if abs(col - mid) < 30:
            continue
        for row in range(30, side - 60, 110):
            cells[row:row + 90, col:col + 16] = 100
    return cells


def timed(fn):
    wall, cpu = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - wall, time.process_time() - cpu


def one_run(seed: int) -> dict[str, float]:
    grid = make_grid(warehouse(SIDE), RES)
    model, build, _ = timed(lambda: GridCosts(grid, INFLATION))
    points = np.random.default_rng(seed).permutation(model.free_points(105, seed))
    robots, tasks, new = points[:20], points[20:100], points[100:]
    _, first, first_cpu = timed(lambda: model.matrices(robots, tasks))
    first_searches = model.searches
    open_tasks = np.concatenate([tasks[20:], new])
    _, epoch, epoch_cpu = timed(lambda: model.matrices(tasks[:20], open_tasks))
    return {"build": build, "first": first, "first_cpu": first_cpu,
            "first_searches": first_searches, "epoch": epoch, "epoch_cpu": epoch_cpu,
            "epoch_searches": model.searches - first_searches}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3, help="fresh maps timed (default 3)")
    parser.add_argument("--seed", type=int, default=0, help="placement seed (default 0)")
    args = parser.parse_args(argv)
    print(f"map {SIDE} x {SIDE} cells at {RES} m, inflation {INFLATION} m; "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"{'run':>4} {'graph s':>8} {'20x80 s':>8} {'cpu s':>6} {'searches':>8} "
          f"{'epoch s':>8} {'cpu s':>6} {'searches':>8}")
    runs = []
    for k in range(args.repeats):
        r = one_run(args.seed + k)
        runs.append(r)
        print(f"{k:>4} {r['build']:>8.3f} {r['first']:>8.3f} {r['first_cpu']:>6.3f} "
              f"{r['first_searches']:>8} {r['epoch']:>8.3f} {r['epoch_cpu']:>6.3f} "
              f"{r['epoch_searches']:>8}")
    med = {key: statistics.median(r[key] for r in runs) for key in runs[0]}
    print(f"median: graph {med['build']:.3f} s; 20 robots x 80 tasks {med['first']:.3f} s "
          f"wall, {med['first_cpu']:.3f} s CPU (goal <= 5 s); epoch with 5 new tasks "
          f"{med['epoch']:.3f} s wall, {med['epoch_cpu']:.3f} s CPU (goal <= 0.5 s)")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
