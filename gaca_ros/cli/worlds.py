"""``gaca worlds``: write generated worlds (paper protocol, variety grid, heterogeneous
fleets) to a file."""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

from gaca_ros.cli import UsageError
from gaca_ros.core.generate import (HETERO_SIZES, PAPER_SIZES, map_world, protocol_worlds,
                                    random_world)
from gaca_ros.core.maps import MapError
from gaca_ros.core.world import World, dump_worlds


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("worlds", help="generate worlds with the paper's protocol",
                       description="Generate worlds with the paper's protocol (side uniform "
                       "in 25-55, agents and tasks uniform, tasks uniform in [2Na, 4Na]).")
    p.add_argument("--protocol", choices=("paper", "variety", "hetero", "custom"),
                   default="paper",
                   help="paper: per-size worlds for 5/10/15/20 agents; variety: the agents "
                   "5-20 x tasks 10-50 grid; hetero: heterogeneous fleets, per size and "
                   "objective (docs/heterogeneous.md); custom: --agents/--tasks "
                   "(default: paper)")
    p.add_argument("-n", "--count", type=int, default=10,
                   help="worlds per size (paper; hetero: per size and objective), per cell "
                   "(variety) or in all (custom)")
    p.add_argument("--sizes", type=int, nargs="+", default=None,
                   help="swarm sizes for --protocol paper (default: "
                   f"{' '.join(map(str, PAPER_SIZES))}) or hetero (default: "
                   f"{' '.join(map(str, HETERO_SIZES))})")
    p.add_argument("--agents", type=int, default=10, help="agents per world (custom)")
    p.add_argument("--tasks", type=int, default=None,
                   help="tasks per world (custom; default: uniform in [2Na, 4Na])")
    p.add_argument("--seed", type=int, default=0, help="base seed (default: 0)")
    p.add_argument("--map", type=Path, default=None, metavar="M.yaml",
                   help="place robots and tasks in free space of this Nav2 map_server map "
                   "(--sizes or --agents robots, --tasks or 2-4 per robot, --count per size); "
                   "the worlds name the map, relative to the output file")
    p.add_argument("--inflation-radius", type=float, default=0.0, metavar="R",
                   help="with --map: free cells within R m of an obstacle block (default: 0)")
    p.add_argument("-o", "--out", type=Path, default=None, help="output file (default: stdout)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.count < 1 or args.agents < 1 or (args.tasks is not None and args.tasks < 0) \
            or args.seed < 0 or min(args.sizes or [1]) < 1:
        raise UsageError("--count, --agents and --sizes must be at least 1; --tasks and "
                         "--seed at least 0")
    if args.map is not None:
        worlds = _map_worlds(args)
    elif args.inflation_radius:
        raise UsageError("--inflation-radius needs --map")
    elif args.protocol != "custom":
        worlds = protocol_worlds(args.protocol, per_size=args.count, per_cell=args.count,
                                 sizes=tuple(args.sizes) if args.sizes else None,
                                 seed=args.seed)
    else:
        worlds = [random_world(args.agents, args.tasks, seed=args.seed, index=k)
                  for k in itertools.islice(itertools.count(), args.count)]
    base = Path.cwd() if args.out is None else args.out.resolve().parent
    text = dump_worlds(worlds, map_base=base)
    if args.out is None:
        sys.stdout.write(text)
    else:
        args.out.write_text(text, encoding="utf-8")
        print(f"wrote {len(worlds)} worlds to {args.out}", file=sys.stderr)
    return 0


def _map_worlds(args: argparse.Namespace) -> list[World]:
    if args.protocol not in ("paper", "custom"):
        raise UsageError(f"--map places worlds by --sizes or --agents; --protocol "
                         f"{args.protocol} has its own workspace")
    sizes = args.sizes or [args.agents]
    try:
        return [map_world(args.map, n, args.tasks, inflation_radius=args.inflation_radius,
                          seed=args.seed, index=k)
                for n in sizes for k in range(args.count)]
    except MapError as exc:
        raise UsageError(str(exc)) from None
