#!/usr/bin/env python3
"""Benchmark the MILP oracle on paper-protocol worlds; prints figures, asserts nothing.

For every size, ``--worlds`` worlds from ``random_world(n_agents, n_tasks, seed, index)``
are solved with DFJ (the default pipeline) and, unless ``--no-mtz``, with MTZ under its own
time limit so it cannot hang. The speed-up is total MTZ time over total DFJ time on the same
worlds in the same run; an MTZ run that hit its limit counts at the limit, so a ``>=`` marks
a speed-up that is only a lower bound.

    .venv/bin/python scripts/bench_oracle.py --worlds 10
"""

from __future__ import annotations

import argparse
import statistics
import sys
from dataclasses import dataclass
from typing import Sequence

from gaca_ros.core.generate import random_world
from gaca_ros.oracle import SOLVERS, OracleResult, solve_optimal

SIZES = ((5, 15), (10, 30), (15, 45), (20, 60), (20, 80))


@dataclass
class SizeReport:
    """DFJ and (optional) MTZ results on the same worlds of one size."""

    n_agents: int
    n_tasks: int
    dfj: list[OracleResult]
    mtz: list[OracleResult]

    def row(self) -> str:
        secs = [r.seconds for r in self.dfj]
        arcs_full = self.n_tasks * (self.n_agents + self.n_tasks - 1)
        cells = [f"{self.n_agents}x{self.n_tasks}", f"{statistics.median(secs):.3f}",
                 f"{max(secs):.3f}", f"{sum(r.optimal for r in self.dfj)}/{len(self.dfj)}",
                 f"{statistics.mean(r.cut_rounds for r in self.dfj):.1f}",
                 f"{100 * statistics.mean(r.arcs for r in self.dfj) / arcs_full:.0f}%"]
        if self.mtz:
            cells += self._mtz_cells()
        return "  ".join(f"{c:>9}" for c in cells)

    def _mtz_cells(self) -> list[str]:
        secs = [r.seconds for r in self.mtz]
        timed_out = sum(not r.optimal for r in self.mtz)
        speedup = sum(secs) / sum(r.seconds for r in self.dfj)
        bound = ">=" if timed_out else ""
        disagree = sum(m.optimal and abs(m.cost - d.cost) > 1e-6 * max(1.0, d.cost)
                       for m, d in zip(self.mtz, self.dfj))
        return [f"{statistics.median(secs):.3f}", f"{max(secs):.3f}",
                f"{timed_out}/{len(self.mtz)}", f"{bound}{speedup:.1f}x", str(disagree)]


HEADER = ["size", "median s", "max s", "optimal", "cuts", "arcs"]
MTZ_HEADER = ["MTZ med s", "MTZ max s", "MTZ t/o", "speed-up", "disagree"]


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--worlds", type=int, default=10, help="worlds per size (default: 10)")
    p.add_argument("--seed", type=int, default=0, help="world seed (default: 0)")
    p.add_argument("--solver", choices=SOLVERS, default="cbc", help="default: cbc")
    p.add_argument("--time-limit", type=float, default=60.0,
                   help="DFJ time limit per world in seconds (default: 60)")
    p.add_argument("--mtz-time-limit", type=float, default=20.0,
                   help="MTZ time limit per world in seconds (default: 20)")
    p.add_argument("--no-mtz", action="store_true", help="skip the MTZ comparison")
    args = p.parse_args(argv)
    if args.worlds < 1:
        p.error("--worlds must be at least 1")
    return args


def bench_size(n_agents: int, n_tasks: int, args: argparse.Namespace) -> SizeReport:
    report = SizeReport(n_agents, n_tasks, [], [])
    for index in range(args.worlds):
        world = random_world(n_agents, n_tasks, seed=args.seed, index=index)
        report.dfj.append(solve_optimal(world, solver=args.solver, time_limit=args.time_limit))
        if not args.no_mtz:
            report.mtz.append(solve_optimal(world, solver=args.solver, formulation="mtz",
                                            time_limit=args.mtz_time_limit))
    return report


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    header = HEADER + ([] if args.no_mtz else MTZ_HEADER)
    print(f"# solver={args.solver} worlds/size={args.worlds} seed={args.seed} "
          f"dfj_limit={args.time_limit}s mtz_limit={args.mtz_time_limit}s")
    print("  ".join(f"{h:>9}" for h in header))
    for n_agents, n_tasks in SIZES:
        print(bench_size(n_agents, n_tasks, args).row(), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
