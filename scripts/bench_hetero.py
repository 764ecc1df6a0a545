"""The heterogeneous protocol against its proven optimum: oracle limits and heuristic quality.

For each fleet size and objective of ``gaca worlds --protocol hetero`` it runs the MILP
oracle (HiGHS, ``--time-limit`` per world) and reports how many it proved and the median and
largest seconds, then, on the proved worlds, greedy insertion and greedy polished by
``core.objective_moves.improve`` as percent of the optimum (the paper's 100 * opt / cost;
worlds where a heuristic places fewer tasks than the optimum are counted apart). Figures
depend on the machine's load: print ``uptime`` with them.

    .venv/bin/python scripts/bench_hetero.py --per-size 10 --sizes 3 5 --time-limit 60
"""

from __future__ import annotations

import argparse
import os
import statistics

from gaca_ros.core.generate import hetero_worlds
from gaca_ros.core.metrics import percent_optimality
from gaca_ros.core.objective_moves import improve
from gaca_ros.core.schedule import greedy_routes, objective_value
from gaca_ros.core.world import OBJECTIVES
from gaca_ros.oracle import solve_optimal


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--per-size", type=int, default=10)
    p.add_argument("--sizes", type=int, nargs="+", default=[3, 5])
    p.add_argument("--objectives", nargs="+", default=list(OBJECTIVES), choices=OBJECTIVES)
    p.add_argument("--time-limit", type=float, default=60.0)
    args = p.parse_args()
    print(f"load: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"{'size':>4} {'objective':>9} {'proved':>7} {'med s':>6} {'max s':>6} "
          f"{'greedy med/p10':>15} {'improve med/p10':>16} {'fewer':>5}")
    for size in args.sizes:
        for objective in args.objectives:
            worlds = list(hetero_worlds(args.per_size, sizes=(size,), objectives=(objective,)))
            seconds, scores, fewer = [], {"greedy": [], "improve": []}, 0
            proved = 0
            for world in worlds:
                exact = solve_optimal(world, time_limit=args.time_limit)
                seconds.append(exact.seconds)
                if not exact.optimal:
                    continue
                proved += 1
                placed = sum(map(len, exact.routes))
                routes = greedy_routes(world)
                for name, found in (("greedy", routes), ("improve", improve(world, routes))):
                    if sum(map(len, found)) < placed:
                        fewer += 1
                        continue
                    scores[name].append(percent_optimality(objective_value(world, found),
                                                           exact.cost))
            cells = [_quality(scores[name]) for name in ("greedy", "improve")]
            print(f"{size:>4} {objective:>9} {proved:>3}/{len(worlds):<3} "
                  f"{statistics.median(seconds):>6.1f} {max(seconds):>6.1f} "
                  f"{cells[0]:>15} {cells[1]:>16} {fewer:>5}")


def _quality(values: list[float]) -> str:
    if not values:
        return "-"
    ordered = sorted(values)
    return f"{statistics.median(ordered):.1f}/{ordered[len(ordered) // 10]:.1f}"


if __name__ == "__main__":
    main()
