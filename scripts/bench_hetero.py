"""The heterogeneous protocol against its proven optimum: oracle limits and allocator quality.

For each fleet size and objective of ``gaca worlds --protocol hetero`` it runs the MILP
oracle (HiGHS, ``--time-limit`` per world) and reports how many it proved and the median and
largest seconds, then, on the proved worlds, each allocator as percent of the optimum (the
paper's 100 * opt / cost, median / p10): greedy insertion, greedy polished by
``core.objective_moves.improve``, CBBA, GACA and GACA + exchange + refine. A world where an
allocator places fewer tasks than the optimum is left out of its percentages and counted
(``fewer``, per allocator). ``--best-known`` scores every world, proved or not, against
the oracle's answer (when unproven, its best allocation within the limit: worse than or
equal to the optimum, so those percentages can only overstate; an allocator placing more
tasks than it is counted ``+more``). ``--cache`` keeps oracle answers (JSON lines keyed by
world name and seed), so a second run, or one with ``--oracle-only`` filling the cache in the
background, costs only the allocators. Figures depend on the machine's load: it is printed.

    .venv/bin/python scripts/bench_hetero.py --per-size 200 --sizes 3 5 8 --seed 1 \\
        --cache /tmp/hetero-oracle-seed1.jsonl
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
from pathlib import Path
from typing import Callable, Iterator

from gaca_ros.core.generate import hetero_world
from gaca_ros.core.metrics import percent_optimality
from gaca_ros.core.objective_moves import improve
from gaca_ros.core.schedule import allocation_problems, greedy_routes, objective_value
from gaca_ros.core.world import OBJECTIVES, World
from gaca_ros.oracle import solve_optimal
from gaca_ros.service import RunSettings, solve

Routes = list[list[int]]


def _decentralized(algorithm: str, settings: RunSettings) -> Callable[[World], Routes | None]:
    def run(world: World) -> Routes | None:
        result = solve(world, algorithm, settings)
        return result.routes if result.converged else None
    return run


ALLOCATORS: dict[str, Callable[[World], Routes | None]] = {
    "greedy": greedy_routes,
    "greedy+improve": lambda world: improve(world, greedy_routes(world)),
    "cbba": _decentralized("cbba", RunSettings()),
    "gaca": _decentralized("gaca", RunSettings()),
    "gaca+exchange+refine": _decentralized("gaca", RunSettings(exchange=True, refine=True)),
}


def worlds(per_size: int, sizes: list[int], objectives: list[str],
           seed: int) -> Iterator[tuple[int, str, World]]:
    """Round-robin over the cells (k first), so a run cut short covers every cell alike."""
    for k in range(per_size):
        for size in sizes:
            for objective in objectives:
                yield size, objective, hetero_world(size, objective, seed=seed, index=k,
                                                    name=f"hetero-{objective}-a{size}-{k:04d}")


def oracle(world: World, seed: int, time_limit: float, cache: dict[str, dict],
           path: Path | None) -> dict:
    key = f"{seed}:{world.name}"
    if key not in cache:
        exact = solve_optimal(world, time_limit=time_limit)
        cache[key] = {"key": key, "cost": exact.cost, "routes": exact.routes,
                      "optimal": exact.optimal, "seconds": exact.seconds,
                      "load": os.getloadavg()[0]}
        if path is not None:
            with path.open("a") as out:
                out.write(json.dumps(cache[key]) + "\n")
    return cache[key]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--per-size", type=int, default=10)
    p.add_argument("--sizes", type=int, nargs="+", default=[3, 5])
    p.add_argument("--objectives", nargs="+", default=list(OBJECTIVES), choices=OBJECTIVES)
    p.add_argument("--time-limit", type=float, default=60.0)
    p.add_argument("--seed", type=int, default=0, help="generator seed (default: 0)")
    p.add_argument("--cache", type=Path, help="oracle answers, read and appended")
    p.add_argument("--oracle-only", action="store_true", help="fill the cache, print nothing")
    p.add_argument("--cached-only", action="store_true",
                   help="score only the worlds the cache already holds")
    p.add_argument("--allocators", nargs="+", default=list(ALLOCATORS), choices=ALLOCATORS)
    p.add_argument("--best-known", action="store_true",
                   help="score unproved worlds too, against the oracle's best allocation")
    args = p.parse_args()
    cache: dict[str, dict] = {}
    if args.cache is not None and args.cache.exists():
        for line in args.cache.read_text().splitlines():
            item = json.loads(line)
            cache[item["key"]] = item
    cells: dict[tuple[int, str], dict] = {}
    loads = []
    for size, objective, world in worlds(args.per_size, args.sizes, args.objectives,
                                         args.seed):
        if args.cached_only and f"{args.seed}:{world.name}" not in cache:
            continue
        exact = oracle(world, args.seed, args.time_limit, cache, args.cache)
        if args.oracle_only:
            continue
        loads.append(os.getloadavg()[0])
        cell = cells.setdefault((size, objective), {
            "n": 0, "proved": 0, "seconds": [], **{name: [] for name in args.allocators}})
        cell["n"] += 1
        cell["seconds"].append(exact["seconds"])
        cell["proved"] += int(exact["optimal"])
        if not (exact["optimal"] or args.best_known):
            continue
        placed = sum(map(len, exact["routes"]))
        for name in args.allocators:
            found = ALLOCATORS[name](world)
            if found is None or allocation_problems(world, found):
                raise SystemExit(f"{name} broke a rule on {world.name}")
            count = sum(map(len, found))
            score = ("fewer" if count < placed else "more" if count > placed
                     else percent_optimality(objective_value(world, found), exact["cost"]))
            cell[name].append((exact["optimal"], score))
    if args.oracle_only:
        return
    print(f"seed {args.seed}; load (1-min average) while scoring: "
          f"{min(loads, default=0):.1f}-{max(loads, default=0):.1f} on {os.cpu_count()} "
          "cores; oracle loads are in the cache")
    _table(cells, args.allocators, "proved optima", proved_only=True)
    if args.best_known:
        _table(cells, args.allocators, "the oracle's answer, proved or not", proved_only=False)


def _table(cells: dict[tuple[int, str], dict], allocators: list[str], against: str, *,
           proved_only: bool) -> None:
    print(f"\npercent of {against}")
    print("| robots | objective | proved | oracle median s | max s | "
          + " | ".join(f"{name} med / p10 (fewer)" for name in allocators) + " |")
    print("|---" * (5 + len(allocators)) + "|")
    for (size, objective), cell in cells.items():
        figures = []
        for name in allocators:
            scores = [score for proved, score in cell[name] if proved or not proved_only]
            fewer, more = scores.count("fewer"), scores.count("more")
            figures.append(f"{_quality([x for x in scores if isinstance(x, float)])} "
                           f"({fewer}" + (f", +{more})" if more else ")"))
        print(f"| {size} | {objective} | {cell['proved']}/{cell['n']} | "
              f"{statistics.median(cell['seconds']):.1f} | {max(cell['seconds']):.1f} | "
              + " | ".join(figures) + " |")


def _quality(values: list[float]) -> str:
    if not values:
        return "-"
    ordered = sorted(values)
    return f"{statistics.median(ordered):.1f} / {ordered[len(ordered) // 10]:.1f}"


if __name__ == "__main__":
    main()
