#!/usr/bin/env python3
"""Core benchmark: GACA and CBBA (both scores), each with and without ``--refine``.

Runs every label on paper-protocol worlds (5/10/15/20 agents, tasks in [2N, 4N]) with the
MILP oracle in worker processes, then prints per swarm size the median and IQR of percent
optimality, iterations (median and max) and milliseconds per world, followed by a timing
section on 20-agent x 80-task worlds (the largest the protocol draws), each world solved
once per algorithm in this process so the figure is per-world latency, not throughput.

Records go to ``--out`` (JSONL) and are reused: a second run with more worlds only computes
the new ones, and ``gaca plot`` draws the same records. A benchmark, never a test: it prints
figures and asserts nothing.

    .venv/bin/python scripts/bench_core.py --per-size 200
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

from gaca_ros.core.generate import protocol_worlds, random_world
from gaca_ros.core.simulator import simulate
from gaca_ros.lab.experiment import parse_algorithms, run_experiment
from gaca_ros.lab.report import format_summary, summarize
from gaca_ros.service import RunSettings

LABELS = ("gaca,gaca+refine,cbba-minsum,cbba-minsum+refine,"
          "cbba-discounted,cbba-discounted+refine")
#: (algorithm, options) timed on the 20x80 worlds.
TIMED = (("gaca", {}), ("cbba", {"score": "minsum"}), ("cbba", {"score": "discounted"}))


def time_largest(worlds: int, seed: int) -> list[str]:
    """Median and max wall time per world of each algorithm on 20-agent, 80-task worlds."""
    lines = [f"20 agents x 80 tasks, {worlds} worlds, one process:",
             f"{'algorithm':<16} {'median ms':>10} {'max ms':>8} {'iters med':>10}"]
    sample = [random_world(20, 80, seed=seed, index=i, name=f"big-{i}") for i in range(worlds)]
    for algorithm, options in TIMED:
        seconds, iterations = [], []
        for world in sample:
            start = time.perf_counter()
            run = simulate(world, algorithm, options=options)
            seconds.append(time.perf_counter() - start)
            iterations.append(run.iterations)
        name = algorithm + (f"-{options['score']}" if options else "")
        lines.append(f"{name:<16} {1000 * statistics.median(seconds):>10.1f} "
                     f"{1000 * max(seconds):>8.1f} {statistics.median(iterations):>10.1f}")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--per-size", type=int, default=200,
                        help="worlds per swarm size (default 200; the paper used 1000)")
    parser.add_argument("--seed", type=int, default=0, help="world seed (default 0)")
    parser.add_argument("--labels", default=LABELS, help=f"labels (default {LABELS})")
    parser.add_argument("--jobs", type=int, default=None, help="worker processes (all cores)")
    parser.add_argument("--large", type=int, default=20,
                        help="20x80 worlds to time (default 20; 0 skips the section)")
    parser.add_argument("--out", type=Path, default=Path("results/bench_core.jsonl"),
                        help="records file, reused across runs (default %(default)s)")
    args = parser.parse_args(argv)
    settings = RunSettings()
    labels = parse_algorithms(args.labels, settings)
    worlds = protocol_worlds("paper", per_size=args.per_size, seed=args.seed)
    started = time.perf_counter()
    outcome = run_experiment(worlds, labels, args.out, settings=settings, jobs=args.jobs,
                             progress=sys.stderr)
    names = {w.name for w in worlds}
    records = [r for r in outcome.records if r.world in names]
    print(f"{len(worlds)} paper-protocol worlds (seed {args.seed}), {outcome.ran} computed now, "
          f"{outcome.skipped} reused from {args.out}, {time.perf_counter() - started:.0f} s")
    print(format_summary(summarize(records)))
    if args.large:
        print("\n".join(time_largest(args.large, args.seed)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
