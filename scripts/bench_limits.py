#!/usr/bin/env python3
"""Allocation time and peak memory against world size: where a robot's limits come from.

Each world is allocated in a fresh process (so the memory figure is that world's alone) by
the in-process simulator: every robot's allocator in one process, sharing GACA's per-world
memo. One robot process of a ROS fleet computes the same candidate tables (it has nobody to
share them with) and only its own share of the rest, so the simulator's CPU time bounds
one robot's allocation work from above (GACA: about the same tables; CBBA shares nothing,
so one robot does about ``cpu / agents``); a ROS run adds about ``iterations`` x the round
latency (``scripts/bench_ros.py`` prints it). ``state kB``: the largest state of the first
three rounds on the wire, against ``max_message_bytes``. Prints figures, asserts nothing:

    .venv/bin/python scripts/bench_limits.py --agents 5,20 --tasks 100,500,1000,2000,3000

A size that takes longer than ``--budget`` seconds is stopped and ends its series (larger
worlds only take longer). ``config/robot.yaml``'s ``max_tasks`` and
``max_tasks_per_agent`` are chosen from these figures so a world within them is allocated
well inside the coordinator's default world timeout (60 s) and a few hundred MB per robot.
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import time
from pathlib import Path


def _status_mb(field: str) -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _allocate(algorithm: str, options: dict, n_agents: int, n_tasks: int, seed: int,
              out: multiprocessing.Queue) -> None:
    """Child process: allocate one world and report (cpu s, wall s, iterations, RSS)."""
    from gaca_ros.wire.codec import StateMessage, encode_state
    from gaca_ros.core.generate import random_world
    from gaca_ros.core.simulator import simulate

    world = random_world(n_agents, n_tasks, seed=seed, name="limits")
    largest = [0]

    def observe(round_, agents, states):  # the largest state on the wire (bytes)
        for state in states:
            text = encode_state(StateMessage("limits", round_, state), n_agents=n_agents,
                                n_tasks=n_tasks)
            largest[0] = max(largest[0], len(text))

    first = simulate(world, algorithm, options=options, max_rounds=3, observer=observe)
    del first
    before = _status_mb("VmRSS")
    cpu, wall = time.process_time(), time.perf_counter()
    run = simulate(random_world(n_agents, n_tasks, seed=seed, name="limits"), algorithm,
                   options=options)
    out.put((time.process_time() - cpu, time.perf_counter() - wall, run.iterations,
             run.converged, before, _status_mb("VmHWM"), largest[0]))


def measure(algorithm: str, options: dict, n_agents: int, n_tasks: int, seed: int,
            budget: float) -> tuple | None:
    """The child's figures, or None when it ran past ``budget`` seconds (stopped)."""
    ctx = multiprocessing.get_context("spawn")
    out = ctx.Queue()
    child = ctx.Process(target=_allocate, args=(algorithm, options, n_agents, n_tasks, seed,
                                                out))
    child.start()
    try:
        return out.get(timeout=budget)
    except Exception:  # noqa: BLE001 - queue.Empty: past the budget
        return None
    finally:
        child.kill()
        child.join()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--agents", default="5,20", help="agent counts (default 5,20)")
    p.add_argument("--tasks", default="100,250,500,1000,2000,3000",
                   help="task counts (default 100,250,500,1000,2000,3000)")
    p.add_argument("--algorithms", default="gaca,cbba", help="gaca and/or cbba (minsum)")
    p.add_argument("--budget", type=float, default=120.0,
                   help="seconds per world before it is stopped (default 120)")
    p.add_argument("--seed", type=int, default=0, help="world seed (default 0)")
    args = p.parse_args(argv)
    options = {"gaca": {}, "cbba": {"score": "minsum"}}
    print(f"{'algorithm':<6} {'agents':>6} {'tasks':>6} {'cpu s':>8} {'wall s':>8} "
          f"{'iters':>6} {'conv':>5} {'RSS before MB':>14} {'peak MB':>8} {'state kB':>9}")
    for algorithm in args.algorithms.split(","):
        for n_agents in (int(a) for a in args.agents.split(",")):
            for n_tasks in (int(t) for t in args.tasks.split(",")):
                got = measure(algorithm, options[algorithm], n_agents, n_tasks, args.seed,
                              args.budget)
                if got is None:
                    print(f"{algorithm:<6} {n_agents:>6} {n_tasks:>6}  stopped after "
                          f"{args.budget:.0f} s", flush=True)
                    break
                cpu, wall, iterations, converged, before, peak, state = got
                print(f"{algorithm:<6} {n_agents:>6} {n_tasks:>6} {cpu:>8.2f} {wall:>8.2f} "
                      f"{iterations:>6} {str(converged):>5} {before:>14.0f} {peak:>8.0f} "
                      f"{state / 1000:>9.1f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
