#!/usr/bin/env python3
"""Large-team benchmark: decentralized modes side by side with centralized references.

Per size (robots x tasks; the paper sizes draw their task counts as the paper does) and
world: GACA (+refine, +exchange, +exchange +refine), CBBA min-sum, cluster first route
second (k-means, Hungarian matching, refined routes), PyVRP for 1 s, 10 s and for the CPU
time GACA + exchange + refine took on that world (and 60 s, a best known that holds up
on a loaded machine, where wall-clock limits shrink), and the MILP oracle with
``--oracle-limit``. The best known cost of a world is the oracle's when it proves
optimality within its limit, else the cheapest centralized run (PyVRP, the oracle's unproven
incumbent). Printed per size and method: percent of the best known (median, IQR, 5th
percentile, minimum), seconds per world and per
robot, iterations, messages per robot per round and bytes per state (the JSON the ROS codec
sends). Centralized methods are marked as such. Every finished (world, method) is appended
to ``--out`` (JSON lines), so an interrupted run resumes; ``--report`` only prints.

    .venv/bin/python scripts/bench_scale.py --sizes 50x150 100x300 200x600 --worlds 3 \
        --out results/bench_scale.jsonl
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from gaca_ros.wire import codec
from gaca_ros.wire.codec import StateMessage
from gaca_ros.core.generate import random_world
from gaca_ros.core.simulator import simulate
from gaca_ros.core.world import World

#: label -> (centralized?, runner); a runner sees the world's finished rows by method
Method = Callable[[World, argparse.Namespace, dict[str, dict[str, Any]]], dict[str, Any]]
#: The mode whose CPU time PyVRP gets in the ``pyvrp @ gaca cpu`` row.
MATCHED = "gaca +exchange +refine"


def _decentralized(algorithm: str, options: dict[str, Any], refine: bool) -> Method:
    def run(world: World, args: argparse.Namespace,
            rows: dict[str, dict[str, Any]]) -> dict[str, Any]:
        sizes: list[int] = []
        counts: list[int] = []
        spent = [0.0, 0.0]  # wall and CPU seconds spent measuring bytes, not allocating

        def observe(round_: int, agents: Any, states: Any) -> None:
            wall, cpu = time.perf_counter(), time.process_time()
            counts.append(len(states))
            if round_ % args.bytes_every == 1:  # a sample of rounds: encoding costs time
                sizes.extend(len(codec.encode_state(StateMessage("w", round_, s),
                                                    n_agents=world.n_agents,
                                                    n_tasks=world.n_tasks))
                             for s in states)
            spent[0] += time.perf_counter() - wall
            spent[1] += time.process_time() - cpu

        started = time.process_time()
        result = simulate(world, algorithm, options=options, refine=refine, observer=observe)
        return {"cost": result.cost, "converged": result.converged,
                "seconds": result.seconds - spent[0],
                "cpu": time.process_time() - started - spent[1],
                "iterations": result.iterations,
                "messages_per_robot_round": float(np.mean(counts)) / world.n_agents,
                "bytes_per_state": float(np.mean(sizes)) if sizes else None}
    return run


def _pyvrp(limit: float | None) -> Method:
    """PyVRP for ``limit`` seconds; ``None``: for the CPU time :data:`MATCHED` took on the
    same world (run it first: ``--methods`` keeps the table's order)."""
    def run(world: World, args: argparse.Namespace,
            rows: dict[str, dict[str, Any]]) -> dict[str, Any]:
        from gaca_ros.oracle.pyvrp_solver import solve_pyvrp

        if limit is None and MATCHED not in rows:
            raise SystemExit(f"'pyvrp @ gaca cpu' needs '{MATCHED}' run on {world.name}")
        seconds = rows[MATCHED]["cpu"] if limit is None else limit
        result = solve_pyvrp(world, time_limit=seconds, seed=0)
        return {"cost": result.cost, "converged": True, "seconds": result.seconds,
                "limit": seconds}
    return run


def _cluster(world: World, args: argparse.Namespace,
             rows: dict[str, dict[str, Any]]) -> dict[str, Any]:
    from gaca_ros.oracle.cluster import solve_cluster

    started = time.process_time()
    result = solve_cluster(world, seed=0)
    return {"cost": result.cost, "converged": True, "seconds": result.seconds,
            "cpu": time.process_time() - started}


def _oracle(world: World, args: argparse.Namespace,
            rows: dict[str, dict[str, Any]]) -> dict[str, Any]:
    from gaca_ros.oracle import solve_optimal

    result = solve_optimal(world, time_limit=args.oracle_limit)
    return {"cost": result.cost, "converged": True, "seconds": result.seconds,
            "proven": result.optimal, "gap": result.gap}


METHODS: dict[str, tuple[bool, Method]] = {
    "gaca": (False, _decentralized("gaca", {}, False)),
    "gaca +refine": (False, _decentralized("gaca", {}, True)),
    "gaca +exchange": (False, _decentralized("gaca", {"exchange": True}, False)),
    "gaca +exchange +refine": (False, _decentralized("gaca", {"exchange": True}, True)),
    "cbba-minsum": (False, _decentralized("cbba", {"score": "minsum"}, False)),
    "cluster": (True, _cluster),
    "pyvrp 1 s": (True, _pyvrp(1.0)),
    "pyvrp 10 s": (True, _pyvrp(10.0)),
    "pyvrp 60 s": (True, _pyvrp(60.0)),  # a reference that holds up on a loaded machine
    "pyvrp @ gaca cpu": (True, _pyvrp(None)),
    "milp": (True, _oracle),
}


def parse_size(text: str) -> tuple[int, int | None]:
    """``"100x300"`` or a paper size ``"20"`` (task count drawn per world)."""
    agents, _, tasks = text.partition("x")
    return int(agents), int(tasks) if tasks else None


def best_known(rows: dict[str, dict[str, Any]]) -> tuple[float | None, str]:
    """The proven optimum, else the cheapest centralized allocation found (PyVRP runs and
    the oracle's unproven incumbent), never a decentralized one."""
    oracle = rows.get("milp")
    if oracle and oracle.get("proven"):
        return oracle["cost"], "milp (proven)"
    runs = [r["cost"] for m, r in rows.items() if METHODS[m][0] and r["cost"]]
    return (min(runs), "best centralized run") if runs else (None, "-")


def report(records: list[dict[str, Any]], sizes: list[str], methods: list[str]) -> None:
    by_world: dict[str, dict[str, dict[str, Any]]] = {}
    for rec in records:
        by_world.setdefault(rec["world"], {})[rec["method"]] = rec
    print("| size | method | kind | % of best known: median | IQR | p5 | min | s/world | "
          "ms CPU/robot | iterations med (max) | msgs/robot/round | bytes/state | worlds |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for size in sizes:
        worlds = {w: rows for w, rows in by_world.items()
                  if next(iter(rows.values()))["size"] == size}
        sources = {best_known(rows)[1] for rows in worlds.values()}
        for method in methods:
            mine = [(rows[method], best_known(rows)[0]) for rows in worlds.values()
                    if method in rows]
            ok = [(r, b) for r, b in mine if r["converged"] and r["cost"] and b]
            if not ok:
                continue
            pct = np.array([100.0 * b / r["cost"] for r, b in ok])
            q1, med, q3 = np.percentile(pct, [25, 50, 75])
            secs = np.mean([r["seconds"] for r, _ in ok])
            agents = ok[0][0]["agents"]
            cpu = [r["cpu"] for r, _ in ok if "cpu" in r]
            iters = [r["iterations"] for r, _ in ok if r.get("iterations") is not None]
            msgs = [r["messages_per_robot_round"] for r, _ in ok
                    if r.get("messages_per_robot_round") is not None]
            size_b = [r["bytes_per_state"] for r, _ in ok if r.get("bytes_per_state")]
            kind = "centralized" if METHODS[method][0] else "decentralized"
            if method == "milp":
                proven = sum(bool(r.get("proven")) for r, _ in ok)
                kind += f", proven {proven}/{len(ok)}"
            print(f"| {size} | {method} | {kind} | {med:.2f} | {q1:.2f}-{q3:.2f} | "
                  f"{np.percentile(pct, 5):.2f} | {pct.min():.2f} | {secs:.2f} | "
                  + (f"{1000 * np.mean(cpu) / agents:.1f}" if cpu else "-") + " | "
                  + (f"{np.median(iters):.0f} ({max(iters)})" if iters else "-") + " | "
                  + (f"{np.mean(msgs):.2f}" if msgs else "-") + " | "
                  + (f"{np.mean(size_b):.0f}" if size_b else "-") + f" | {len(ok)} |")
        print(f"| {size} | best known from: {', '.join(sorted(sources))} |"
              + " |" * 11)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", nargs="+", default=["50x150", "100x300", "200x600"])
    parser.add_argument("--worlds", type=int, default=3, help="worlds per size")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    parser.add_argument("--oracle-limit", type=float, default=60.0)
    parser.add_argument("--bytes-every", type=int, default=5,
                        help="measure bytes on every n-th round")
    parser.add_argument("--out", type=Path, default=Path("results/bench_scale.jsonl"))
    parser.add_argument("--report", action="store_true", help="only print the table")
    args = parser.parse_args()

    records = ([json.loads(line) for line in args.out.read_text().splitlines() if line]
               if args.out.exists() else [])
    done = {(r["world"], r["method"]) for r in records}
    if not args.report:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with args.out.open("a") as out:
            for size in args.sizes:
                agents, tasks = parse_size(size)
                for index in range(args.worlds):
                    world = random_world(agents, tasks, seed=args.seed, index=index)
                    rows = {r["method"]: r for r in records if r["world"] == world.name}
                    for method in args.methods:
                        if (world.name, method) in done:
                            continue
                        row = METHODS[method][1](world, args, rows)
                        rec = {"world": world.name, "size": size, "agents": agents,
                               "tasks": world.n_tasks, "method": method, **row}
                        records.append(rec)
                        rows[method] = rec
                        out.write(json.dumps(rec) + "\n")
                        out.flush()
                        print(f"{world.name} {method}: {row['cost']:.3f} "
                              f"{row['seconds']:.1f} s", file=sys.stderr, flush=True)
    report(records, args.sizes, args.methods)
    return 0


if __name__ == "__main__":
    sys.exit(main())
