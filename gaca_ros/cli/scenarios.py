"""``gaca scenarios``: generate online scenarios (paper robots and side, tasks over time)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from gaca_ros.cli import UsageError
from gaca_ros.core.online.generate import DEFAULT_HORIZON, hetero_scenario, random_scenario
from gaca_ros.core.online.scenario import dump_scenarios
from gaca_ros.core.world import OBJECTIVES


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("scenarios", help="generate online scenarios",
                       description="Generate online scenarios: the paper's side (25-55) and "
                       "uniform robots, tasks per robot uniform in a range, a first batch at "
                       "t = 0 and the rest as a Poisson stream over the horizon, optional "
                       "kills and joins; seeded. --hetero adds a heterogeneous fleet's fields "
                       "(docs/online.md). One file per scenario in --out, or the single "
                       "scenario on stdout.")
    p.add_argument("--robots", type=int, nargs="+", default=[5, 10, 20],
                   help="robot counts, one set of scenarios each (default: 5 10 20)")
    p.add_argument("-n", "--count", type=int, default=1, help="scenarios per robot count")
    p.add_argument("--tasks-per-robot", type=int, nargs=2, default=[3, 4], metavar=("LO", "HI"),
                   help="tasks per robot, uniform integer range (default: 3 4)")
    p.add_argument("--first-share", type=float, default=0.5,
                   help="share of tasks released at t = 0 (default: 0.5)")
    p.add_argument("--horizon", type=float, default=DEFAULT_HORIZON,
                   help=f"seconds over which the rest arrive (default: {DEFAULT_HORIZON})")
    p.add_argument("--faulty", type=int, default=0, metavar="M",
                   help="the first M scenarios per robot count get --kills and --joins "
                   "(default: 0)")
    p.add_argument("--kills", type=int, default=1, help="kills in a faulty scenario (1)")
    p.add_argument("--joins", type=int, default=1, help="joins in a faulty scenario (1)")
    p.add_argument("--speed", type=float, default=1.0, help="robot speed (default: 1)")
    p.add_argument("--hetero", action="store_true",
                   help="heterogeneous fleets: speeds, capabilities, capacities, task "
                   "durations, windows and priorities, named hetero-<objective>-...")
    p.add_argument("--objective", choices=OBJECTIVES, default=None,
                   help="with --hetero: every scenario's objective (default: distance, time, "
                   "makespan in turn by index)")
    p.add_argument("--seed", type=int, default=0, help="base seed (default: 0)")
    p.add_argument("-o", "--out", type=Path, default=None,
                   help="output directory, one NAME.json per scenario (default: stdout, "
                   "one scenario only)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.count < 1:
        raise UsageError("--count must be at least 1")
    if not 0 <= args.faulty <= args.count:
        raise UsageError("--faulty must be between 0 and --count")
    if args.objective is not None and not args.hetero:
        raise UsageError("--objective needs --hetero")
    extra = {"objective": args.objective} if args.hetero else {}
    make = hetero_scenario if args.hetero else random_scenario
    scenarios = [make(n, seed=args.seed, index=k,  # type: ignore[operator]
                      tasks_per_robot=tuple(args.tasks_per_robot),
                      first_share=args.first_share, horizon=args.horizon,
                      kills=args.kills if k < args.faulty else 0,
                      joins=args.joins if k < args.faulty else 0, speed=args.speed, **extra)
                 for n in args.robots for k in range(args.count)]
    if args.out is None:
        if len(scenarios) != 1:
            raise UsageError(f"{len(scenarios)} scenarios need --out DIR (one file each)")
        sys.stdout.write(dump_scenarios(scenarios))
        return 0
    paths = [args.out / f"{s.name}.json" for s in scenarios]
    existing = [p for p in paths if p.exists()]
    if existing:
        raise UsageError(f"{existing[0]} exists; refusing to overwrite "
                         f"({len(existing)} file(s) in all)")
    args.out.mkdir(parents=True, exist_ok=True)
    for scenario, path in zip(scenarios, paths):
        path.write_text(dump_scenarios([scenario]), encoding="utf-8")
    print(f"wrote {len(paths)} scenarios to {args.out}", file=sys.stderr)
    return 0
