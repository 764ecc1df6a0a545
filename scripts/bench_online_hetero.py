#!/usr/bin/env python3
"""Online heterogeneous benchmark: issue 19's online targets, the table for the note.

Per robot count (default 5, 10, 20): ``--scenarios`` generated heterogeneous scenarios
(``core.online.generate.hetero_scenario``: the paper's online positions and releases, the
fleet's speeds, capabilities and capacities, tasks' durations, windows and priorities; the
objective distance, time, makespan in turn; the first ``--faulty`` with one kill and one
join). Each runs the product (``gaca`` online; while GACA's descriptor does not say
``hetero``, its heterogeneous epochs are solved by the schedule allocator, and the table
says so) and the greedy dispatcher. Prints per size: tasks lost (never done, not reported
unassignable), done twice, done by a robot lacking a capability, reported unassignable;
the share of scenarios where the product beats greedy on the scenario's objective (as many
tasks done and a lower value; ties apart), overall and per objective; the median ratio
product / greedy; the epoch CPU. Figures only, no pass/fail.

    .venv/bin/python scripts/bench_online_hetero.py                  # the full protocol
    .venv/bin/python scripts/bench_online_hetero.py --scenarios 6    # a quick look
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gaca_ros.core.online import summarize  # noqa: E402
from gaca_ros.core.online.epoch import hetero_aware  # noqa: E402
from gaca_ros.core.online.generate import hetero_scenario  # noqa: E402
from gaca_ros.core.online.sim import run_online  # noqa: E402
from gaca_ros.core.world import OBJECTIVES  # noqa: E402


def one(job: tuple[int, int, int, int, str]) -> dict[str, Any]:
    """The product and greedy on one scenario: what the table needs."""
    n, k, faulty, seed, algorithm = job
    scenario = hetero_scenario(n, seed=seed, index=k, kills=int(k < faulty),
                               joins=int(k < faulty))
    out: dict[str, Any] = {"size": n, "objective": scenario.objective, "name": scenario.name}
    for label, method in (("product", algorithm), ("greedy", "greedy")):
        figures = summarize(run_online(scenario, method))
        out[label] = {key: figures[key] for key in (
            "done", "duplicated", "lost", "cost", "unassignable", "capability_violations")}
        out[label]["cpu"] = figures["epoch_cpu"]["median"]
    return out


def beats(row: dict[str, Any]) -> str:
    """win, tie or loss of the product against greedy on the scenario's objective."""
    mine, theirs = row["product"], row["greedy"]
    if mine["done"] != theirs["done"]:
        return "win" if mine["done"] > theirs["done"] else "loss"
    if abs(mine["cost"] - theirs["cost"]) <= 1e-9 * max(1.0, abs(theirs["cost"])):
        return "tie"
    return "win" if mine["cost"] < theirs["cost"] else "loss"


def table(rows: list[dict[str, Any]], sizes: list[int], label: str) -> None:
    print(f"| robots | method | runs | lost | dup | capability broken | unassignable | "
          f"beats greedy (ties) | {' | '.join(OBJECTIVES)} | {label} / greedy p50 | "
          "epoch CPU p50 ms |")
    print("|" + " --- |" * (10 + len(OBJECTIVES)))
    for n in sizes:
        mine = [r for r in rows if r["size"] == n]
        for method in ("product", "greedy"):
            runs = [r[method] for r in mine]
            cells = [str(n), label if method == "product" else "greedy", str(len(runs)),
                     str(sum(len(r["lost"]) for r in runs)),
                     str(sum(r["duplicated"] for r in runs)),
                     str(sum(len(r["capability_violations"]) for r in runs)),
                     str(sum(len(r["unassignable"]) for r in runs))]
            if method == "product":
                verdicts = [beats(r) for r in mine]
                cells.append(f"{verdicts.count('win') / len(mine):.0%} "
                             f"({verdicts.count('tie')})")
                for objective in OBJECTIVES:
                    part = [beats(r) for r in mine if r["objective"] == objective]
                    cells.append(f"{part.count('win')}/{len(part)}")
                ratios = [r["product"]["cost"] / r["greedy"]["cost"] for r in mine
                          if r["greedy"]["cost"] > 0]
                cells.append(f"{statistics.median(ratios):.3f}")
                cpu = [r["product"]["cpu"] for r in mine if r["product"]["cpu"] is not None]
                cells.append(f"{1e3 * statistics.median(cpu):.1f}" if cpu else "-")
            else:
                cells += ["-"] * (len(OBJECTIVES) + 3)
            print("| " + " | ".join(cells) + " |")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[5, 10, 20])
    parser.add_argument("--scenarios", type=int, default=50)
    parser.add_argument("--faulty", type=int, default=10,
                        help="scenarios per size with one kill and one join (10)")
    parser.add_argument("--seed", type=int, default=1219,
                        help="base seed (1219: not used by any test)")
    parser.add_argument("--algorithm", default="gaca")
    parser.add_argument("--jobs", type=int, default=1)
    args = parser.parse_args()
    jobs = [(n, k, args.faulty, args.seed, args.algorithm)
            for n in args.sizes for k in range(args.scenarios)]
    started = time.monotonic()
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            rows = list(pool.map(one, jobs))
    else:
        rows = [one(job) for job in jobs]
    aware = hetero_aware(args.algorithm)
    label = args.algorithm if aware else f"{args.algorithm} (schedule allocator)"
    print(f"seed {args.seed}, {args.scenarios} scenarios per size ({args.faulty} with a kill "
          f"and a join), {time.monotonic() - started:.0f} s, load "
          f"{os.getloadavg()[0]:.1f}; {args.algorithm} is "
          f"{'' if aware else 'not '}hetero-aware here\n")
    table(rows, args.sizes, label)
    worst = [r["name"] for r in rows if beats(r) == "loss"]
    print(f"\nscenarios where greedy does better: {len(worst)}"
          + (f" (e.g. {', '.join(worst[:5])})" if worst else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
