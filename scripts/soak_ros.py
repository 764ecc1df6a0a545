#!/usr/bin/env python3
"""Soak the ROS transport: many consecutive worlds through one long-lived fleet.

One robot process per robot plus the coordinator and the MILP oracle, in a private
network namespace, run ``--worlds`` worlds of the paper's protocol back to back (10
agents: 20-40 tasks each). Prints worlds run, missed results (a world closed without every
robot's result), process restarts, conflict-free allocations, median optimality and each
process's resident memory once warm (after ``--warm`` worlds) and at the end, with the
growth. Exits 1 when a target is missed: a missed result, a restart, a conflict or memory
growth of ``--max-growth`` percent or more.

    .venv/bin/python scripts/soak_ros.py --worlds 1000

The oracle stays on by default: CBC proves these worlds optimal in well under 0.1 s each,
in the background, so it does not hold the robots up (``--no-oracle`` leaves it out).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Sequence

from gaca_ros.core.generate import paper_worlds
from gaca_ros.core.metrics import allocation_problems
from gaca_ros.lab.records import read_records
from gaca_ros.ros.runner.experiment import FleetConfig, run_ros_experiment
from gaca_ros.ros.runner.supervise import FleetProcess
from gaca_ros.service import ORACLE_LABEL, RunSettings

#: Seconds between two looks at the records file (to see how many worlds are done).
LOOK_PERIOD = 1.0


class MemoryWatch:
    """Resident memory of every fleet process: the figure once ``warm`` worlds are done
    (each world writes ``per_world`` records), and the latest; also notices a process
    replaced under the same label."""

    def __init__(self, records: Path, warm: int, per_world: int) -> None:
        self.records, self.warm, self.per_world = records, warm, per_world
        self.warm_mb: dict[str, float] = {}
        self.end_mb: dict[str, float] = {}
        self.pids: dict[str, int] = {}
        self.replaced: set[str] = set()
        self.done = 0
        self._looked = 0.0

    def __call__(self, processes: Sequence[FleetProcess]) -> None:
        for proc in processes:
            label = proc.spec.label
            if self.pids.setdefault(label, proc.popen.pid) != proc.popen.pid:
                self.replaced.add(label)
            if proc.rss_mb is not None:
                self.end_mb[label] = proc.rss_mb
        now = time.monotonic()
        if not self.warm_mb and now - self._looked >= LOOK_PERIOD:
            self._looked = now
            self.done = _lines(self.records) // self.per_world
            if self.done >= self.warm:
                self.warm_mb = dict(self.end_mb)


def _lines(path: Path) -> int:
    try:
        with path.open("rb") as fh:
            return sum(1 for _ in fh)
    except FileNotFoundError:
        return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--worlds", type=int, default=1000, help="worlds to run (default 1000)")
    p.add_argument("--robots", type=int, default=10, help="robots = agents (default 10)")
    p.add_argument("--algorithm", default="gaca", help="record label (default gaca)")
    p.add_argument("--no-oracle", dest="oracle", action="store_false",
                   help="leave the MILP oracle out (no optimality figures)")
    p.add_argument("--time-limit", type=float, default=10.0,
                   help="oracle time limit per world, seconds (default 10)")
    p.add_argument("--warm", type=int, default=20,
                   help="worlds after which memory counts as warm (default 20)")
    p.add_argument("--max-growth", type=float, default=10.0,
                   help="memory growth target, percent (default 10)")
    p.add_argument("--seed", type=int, default=0, help="world seed (default 0)")
    args = p.parse_args(argv)

    worlds = list(paper_worlds(args.worlds, sizes=(args.robots,), seed=args.seed))
    by_name = {w.name: w for w in worlds}
    labels = [args.algorithm, *([ORACLE_LABEL] if args.oracle else [])]
    with tempfile.TemporaryDirectory(prefix="gaca-soak-") as tmp:
        out = Path(tmp) / "soak.jsonl"
        watch = MemoryWatch(out, args.warm, len(labels))
        started = time.monotonic()
        config = FleetConfig(settings=RunSettings(time_limit=args.time_limit),
                             world_timeout=60.0, timeout=24 * 3600.0)
        summary = run_ros_experiment(worlds, labels, out, config, monitor=watch)
        seconds = time.monotonic() - started
        records = [r for r in read_records(out) if r.algorithm != ORACLE_LABEL]

    missed = [r for r in records if r.reason and r.reason.startswith("no result")]
    clean = [r for r in records if r.converged
             and not allocation_problems(by_name[r.world], r.routes)]
    optimality = [r.percent_optimality for r in records if r.percent_optimality is not None]
    restarts = len(summary.restarted) + len(summary.killed) + len(watch.replaced)
    print(f"command: {' '.join(sys.argv)}")
    print(f"fleet: {args.robots} robot processes + coordinator"
          f"{' + oracle' if args.oracle else ' (no oracle)'}, isolation {summary.isolation}")
    print(f"worlds run: {len(records)} of {args.worlds} in {seconds:.1f} s "
          f"({len(records) / seconds:.2f} worlds/s; startup {summary.startup_seconds:.1f} s)")
    print(f"missed results: {len(missed)}")
    print(f"process restarts: {restarts}")
    print(f"conflict-free allocations: {len(clean)} of {len(records)}")
    if args.oracle:
        median = f"{statistics.median(optimality):.2f} %" if optimality else "n/a"
        print(f"median optimality: {median} over {len(optimality)} proven optimum(s)")
    print(f"resident memory (MB) after {args.warm} worlds -> end:")
    growth: dict[str, float] = {}
    for label in sorted(watch.end_mb):
        start, end = watch.warm_mb.get(label), watch.end_mb[label]
        if start:
            growth[label] = 100.0 * (end - start) / start
            print(f"  {label:12s} {start:8.1f} -> {end:8.1f}  ({growth[label]:+.1f} %)")
        else:
            print(f"  {label:12s}      n/a -> {end:8.1f}")
    worst = max(growth.values(), default=0.0)
    print(f"largest growth: {worst:+.1f} %")
    ok = (not missed and restarts == 0 and len(clean) == len(records) == args.worlds
          and worst < args.max_growth)
    print("targets met" if ok else "TARGETS MISSED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
