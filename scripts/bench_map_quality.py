#!/usr/bin/env python3
"""Allocation quality on map worlds (issue 20): GACA + exchange + refine against the proven
optimum under map costs, and what planning on straight lines costs when driven on the map.

For each map and fleet size it draws fresh seeded worlds with ``gaca worlds --map``'s
generator (robots and tasks in free cells of the largest region, 2-4 tasks per robot),
proves the optimum under map distances with the MILP oracle (HiGHS, ``--time-limit`` per
world) and prints, on the proved worlds, GACA's percent optimality (100 * opt / cost) and
the straight-line plan's excess: the straight-line world's proven optimum, its routes
driven on the map, over the map's optimum. Figures depend on the machine's load: the load
is printed with them. A benchmark, never a test: it asserts nothing.

    .venv/bin/python scripts/bench_map_quality.py --per-size 10 --seed 2026
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import numpy as np

from gaca_ros.core.generate import map_world
from gaca_ros.core.metrics import percent_optimality
from gaca_ros.core.world import World, make_world
from gaca_ros.oracle import solve_optimal
from gaca_ros.service import RunSettings, resolve_label, solve_world

MAPS = Path(__file__).resolve().parents[1] / "config" / "maps"
SETTINGS = RunSettings(exchange=True, refine=True)


def straight(world: World) -> World:
    """The same points with straight-line distances (what a map-blind planner sees)."""
    return make_world(world.agents, world.tasks, name=f"{world.name}-straight")


def one(world: World, time_limit: float) -> dict[str, float] | None:
    """Figures of one world, ``None`` if the map optimum was not proved in time."""
    started = time.perf_counter()
    best = solve_optimal(world, solver="highs", time_limit=time_limit)
    seconds = time.perf_counter() - started
    if not best.optimal:
        return None
    gaca = solve_world(world, resolve_label("gaca", SETTINGS), SETTINGS)
    blind = solve_optimal(straight(world), solver="highs", time_limit=time_limit)
    driven = world.allocation_cost(blind.routes)
    return {"gaca": percent_optimality(gaca.cost, best.cost), "milp_s": seconds,
            "blind": driven / best.cost if best.cost > 0 else 1.0,
            "blind_proved": float(blind.optimal), "detour": best.cost / max(
                straight(world).allocation_cost(best.routes), 1e-12)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--maps", nargs="+", default=["warehouse", "hospital"])
    p.add_argument("--sizes", type=int, nargs="+", default=[5, 10])
    p.add_argument("--per-size", type=int, default=10)
    p.add_argument("--inflation-radius", type=float, default=0.3)
    p.add_argument("--seed", type=int, default=2026, help="fresh seeds: not the tests'")
    p.add_argument("--time-limit", type=float, default=60.0)
    args = p.parse_args()
    print(f"load: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; seed {args.seed}, "
          f"inflation {args.inflation_radius} m, MILP limit {args.time_limit:g} s")
    print(f"{'map':<10} {'size':>4} {'proved':>7} {'gaca med':>8} {'min':>6} {'>=98%':>6} "
          f"{'blind med':>9} {'max':>6} {'map/line':>8} {'milp s':>7}")
    everything: list[float] = []
    for name in args.maps:
        for size in args.sizes:
            rows = [one(map_world(MAPS / f"{name}.yaml", size, seed=args.seed, index=k,
                                  inflation_radius=args.inflation_radius), args.time_limit)
                    for k in range(args.per_size)]
            proved = [r for r in rows if r is not None]
            if not proved:
                print(f"{name:<10} {size:>4} {0:>3}/{len(rows):<3}")
                continue
            gaca = [r["gaca"] for r in proved]
            blind = [r["blind"] for r in proved]
            everything += gaca
            print(f"{name:<10} {size:>4} {len(proved):>3}/{len(rows):<3} "
                  f"{statistics.median(gaca):>8.2f} {min(gaca):>6.2f} "
                  f"{sum(g >= 98.0 for g in gaca):>3}/{len(gaca):<2} "
                  f"{statistics.median(blind):>9.4f} {max(blind):>6.4f} "
                  f"{statistics.median(r['detour'] for r in proved):>8.3f} "
                  f"{statistics.median(r['milp_s'] for r in proved):>7.2f}")
    if everything:
        print(f"all proved worlds: GACA + exchange + refine median "
              f"{float(np.median(everything)):.2f} % of the optimum ({len(everything)} worlds)")
    print(f"load at the end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
