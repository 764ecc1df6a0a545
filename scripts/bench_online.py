#!/usr/bin/env python3
"""Online allocation benchmark: the issue's 50-scenario protocol, the table for the note.

Per robot count (default 5, 10, 20): ``--scenarios`` generated scenarios (3-4 tasks per
robot, half released at 0, the rest a Poisson stream over the horizon; the first
``--faulty`` of them with one kill and one join). Every scenario runs GACA online, GACA with
re-allocation off, CBBA online and the greedy dispatcher; hindsight is the MILP optimum of
all tasks at t = 0 (the best allocation found where the MILP does not prove within its
time limit). Prints, per size and method: lost / duplicated tasks, distance ratio to
hindsight (median, p95), share of scenarios beating greedy, task wait (median of the
scenario medians, p95 of all waits), epochs, iterations per epoch, what re-allocation
buys; then the CPU of an epoch at 20 robots x 80 open tasks against a static allocation of
the same size. Figures only, no pass/fail: the machine's speed swings.

    .venv/bin/python scripts/bench_online.py                 # the full protocol
    .venv/bin/python scripts/bench_online.py --scenarios 10  # a quick look
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gaca_ros.core.online import (OnlineSettings, Scenario, Task, hindsight_world,  # noqa: E402
                                  random_scenario, run_online, summarize)
from gaca_ros.core.online.sim import RobotFleet, simulate_online  # noqa: E402
from gaca_ros.core.simulator import simulate  # noqa: E402
from gaca_ros.lab.online_eval import hindsight  # noqa: E402

METHODS = ("gaca", "gaca-off", "cbba", "greedy")


def one(job: tuple[int, int, int, int, float]) -> dict[str, Any]:
    """Every method on one scenario; the figures the table needs."""
    n, k, faulty, seed, time_limit = job
    scenario = random_scenario(n, seed=seed, index=k, kills=int(k < faulty),
                               joins=int(k < faulty))
    out: dict[str, Any] = {"size": n, "index": k}
    reference = hindsight(scenario, "gaca", time_limit=time_limit)
    out["hindsight"] = reference["distance"]
    out["proved"] = reference["proved"]
    for method in METHODS:
        algorithm, _, off = method.partition("-")
        run = run_online(scenario, algorithm, settings=OnlineSettings(reallocate=not off))
        figures = summarize(run)
        waits = [e["time"] - scenario.task_by_id[e["task"]].release
                 for e in run.events if e["event"] == "done"]
        out[method] = {"lost": len(figures["lost"]), "dup": figures["duplicated"],
                       "distance": figures["distance"]["total"],
                       "wait_median": figures["wait"]["median"], "waits": waits,
                       "epochs": figures["epochs"],
                       "iterations": [e["iterations"] for e in run.events
                                      if e["event"] == "epoch"]}
    return out


def _q(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def table(results: list[dict[str, Any]]) -> None:
    print(f"{'robots':>6} {'method':<9} {'lost':>4} {'dup':>4} {'/hind p50':>9} "
          f"{'/hind p95':>9} {'<greedy':>7} {'wait p50':>8} {'wait p95':>8} "
          f"{'epochs':>6} {'it/ep p50':>9} {'it/ep max':>9} {'realloc buys':>12}")
    for n in sorted({r["size"] for r in results}):
        rows = [r for r in results if r["size"] == n]
        for method in METHODS:
            figs = [r[method] for r in rows]
            ratios = [f["distance"] / r["hindsight"] for f, r in zip(figs, rows)
                      if r["hindsight"]]
            beats = [f["distance"] < r["greedy"]["distance"] - 1e-9 for f, r in zip(figs, rows)]
            iterations = [i for f in figs for i in f["iterations"]]
            buys = ""
            if f"{method}-off" in METHODS:
                saved = [1.0 - r[method]["distance"] / r[f"{method}-off"]["distance"]
                         for r in rows if r[f"{method}-off"]["distance"] > 0]
                buys = f"{100 * statistics.median(saved):+.1f}% dist"
            print(f"{n:>6} {method:<9} {sum(f['lost'] for f in figs):>4} "
                  f"{sum(f['dup'] for f in figs):>4} {_q(ratios, 50):>9.3f} "
                  f"{_q(ratios, 95):>9.3f} "
                  f"{'-' if method == 'greedy' else f'{100 * np.mean(beats):.0f}%':>7} "
                  f"{statistics.median(f['wait_median'] for f in figs):>8.2f} "
                  f"{_q([w for f in figs for w in f['waits']], 95):>8.2f} "
                  f"{statistics.median(f['epochs'] for f in figs):>6.0f} "
                  f"{_q(iterations, 50) if iterations else float('nan'):>9.1f} "
                  f"{max(iterations) if iterations else 0:>9} {buys:>12}")
        proved = sum(r["proved"] for r in rows)
        print(f"{'':>6} hindsight proved optimal by the MILP in {proved}/{len(rows)} scenarios")


class _TimedFleet(RobotFleet):
    """Counts the CPU of whole rounds (messages included) while an epoch is in progress."""

    epoch_cpu = 0.0

    def round(self, now: float) -> None:
        busy = any(r.phase in ("gather", "alloc") for r in self.robots.values())
        started = time.process_time()
        super().round(now)
        if busy or any(r.phase in ("gather", "alloc") for r in self.robots.values()):
            self.epoch_cpu += time.process_time() - started


def epoch_cpu(repeats: int, seed: int) -> None:
    """20 robots, 80 tasks at t = 0 (epoch 1 allocates 20 x 80) and one task at t = 3 (epoch 2
    re-plans every open task but the 20 in progress), against ``simulate`` on each epoch's
    world: the allocator's CPU summed over robots, and whole rounds with the message
    handling."""
    rows = []
    for k in range(-1, repeats):  # k = -1 warms caches and imports up, unrecorded
        base = random_scenario(20, seed=seed, index=max(k, 0), tasks_per_robot=(4, 4),
                               first_share=1.0)
        extra = Task("late", base.tasks[0].position, 3.0)
        scenario = Scenario(base.name, base.speed, base.robots, (*base.tasks, extra),
                            side=base.side)
        static_world = hindsight_world(base)
        started = time.process_time()
        simulate(static_world, "gaca")
        static = time.process_time() - started
        fleet = _TimedFleet("gaca", OnlineSettings())
        run = simulate_online(scenario, fleet)
        epochs = [e for e in run.events if e["event"] == "epoch"]
        second = epochs[1]
        if k < 0:
            continue
        rows.append((epochs[0]["cpu"], second["cpu"], second["allocated"], static,
                     fleet.epoch_cpu / len(epochs)))
    first, second, allocated, static, whole = (statistics.median(c) for c in zip(*rows))
    print(f"\nepoch CPU at 20 robots x 80 open tasks (GACA, median of {repeats}):")
    print(f"  static simulate() of 20 x 80:            {1000 * static:8.1f} ms")
    print(f"  online epoch 1 (20 x 80, allocator):     {1000 * first:8.1f} ms")
    print(f"  online re-plan epoch (80 open, {allocated:.0f} free): {1000 * second:8.1f} ms")
    print(f"  online epoch, whole rounds incl. msgs:   {1000 * whole:8.1f} ms")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenarios", type=int, default=50, help="scenarios per size")
    parser.add_argument("--sizes", type=int, nargs="+", default=[5, 10, 20])
    parser.add_argument("--faulty", type=int, default=10,
                        help="scenarios per size with one kill and one join (default 10)")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--time-limit", type=float, default=10.0,
                        help="MILP time limit per hindsight problem (default 10 s)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cpu-repeats", type=int, default=5)
    parser.add_argument("--cpu-only", action="store_true",
                        help="only the epoch CPU comparison")
    args = parser.parse_args()
    if args.cpu_only:
        epoch_cpu(args.cpu_repeats, args.seed)
        return 0
    faulty = min(args.faulty, args.scenarios)
    jobs = [(n, k, faulty, args.seed, args.time_limit)
            for n in args.sizes for k in range(args.scenarios)]
    started = time.perf_counter()
    results = []
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for result in pool.map(one, jobs, chunksize=2):
            results.append(result)
            print(f"\r{len(results)}/{len(jobs)} scenarios", end="", file=sys.stderr,
                  flush=True)
    print(file=sys.stderr)
    print(f"{args.scenarios} scenarios per size ({faulty} with a kill and a join), "
          f"seed {args.seed}; -off = re-allocation off; ratios to hindsight; "
          f"'<greedy' = share of scenarios with less distance than greedy; wait in s")
    table(results)
    epoch_cpu(args.cpu_repeats, args.seed)
    print(f"\n({time.perf_counter() - started:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
