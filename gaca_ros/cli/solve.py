"""``gaca solve``: allocate every world of a file, one JSON line per world on stdout.

The line is a contract other tools parse::

    {"name", "algorithm", "cost", "routes", "iterations", "converged", "seconds", ...}

``cost`` is the summed Euclidean length of ``routes``. The MILP oracle adds ``optimal`` and
``gap`` and reports ``iterations: null``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from gaca_ros.core.algorithms import ALGORITHMS
from gaca_ros.core.simulator import RunResult, simulate
from gaca_ros.core.topology import TOPOLOGIES
from gaca_ros.core.world import World, load_worlds


def add_run_arguments(p: argparse.ArgumentParser) -> None:
    """Options shared by ``solve`` and ``experiment`` (how one world is allocated)."""
    p.add_argument("--cbba-score", choices=("minsum", "discounted"), default="minsum",
                   help="CBBA scoring: marginal path length (minsum, default) or Choi et "
                   "al.'s time-discounted reward (discounted)")
    p.add_argument("--refine", action="store_true",
                   help="after convergence each robot reorders its own route (2-opt, or-opt)")
    p.add_argument("--topology", default="full", metavar="|".join(TOPOLOGIES),
                   help="communication graph when a world has no 'comm' (default: full)")
    p.add_argument("--loss", type=float, default=0.0, metavar="P",
                   help="per-message drop probability in [0, 1) (default: 0)")
    p.add_argument("--delay", type=float, default=0.0, metavar="P",
                   help="probability in [0, 1) that a message arrives one round late, out of "
                   "order (default: 0; over ROS: held back inject_delay_seconds)")
    p.add_argument("--seed", type=int, default=0, help="seed for injected faults (default: 0)")
    p.add_argument("--max-rounds", type=int, default=None,
                   help="round cap before a run is reported as not converged")
    p.add_argument("--time-limit", type=float, default=60.0,
                   help="MILP time limit per world in seconds (default: 60)")
    p.add_argument("--solver", choices=("cbc", "highs"), default="cbc",
                   help="MILP solver (default: cbc, bundled with PuLP)")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("solve", help="allocate the worlds of a file, one JSON line each",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("worlds", type=Path, help="world file (JSON object or list)")
    p.add_argument("--algorithm", choices=(*ALGORITHMS, "milp"), default="gaca",
                   help="allocation algorithm (default: gaca)")
    add_run_arguments(p)
    p.set_defaults(run=run)


def algorithm_options(algorithm: str, args: argparse.Namespace) -> dict[str, Any]:
    """Keyword options for ``make_allocator`` from the command line."""
    if algorithm == "cbba":
        return {"score": args.cbba_score}
    return {}


def solve_world(world: World, algorithm: str, args: argparse.Namespace) -> RunResult:
    """Allocate one world with the options of ``add_run_arguments``."""
    if algorithm == "milp":
        from gaca_ros.oracle import solve_optimal

        return solve_optimal(world, solver=args.solver, time_limit=args.time_limit).as_run()
    check_probabilities(args)
    result = simulate(world, algorithm, options=algorithm_options(algorithm, args),
                      topology=args.topology, loss=args.loss, seed=args.seed,
                      max_rounds=args.max_rounds, refine=args.refine, delay=args.delay)
    if algorithm == "cbba":
        result.extra["cbba_score"] = args.cbba_score
    if args.delay > 0.0:
        result.extra["delay"] = args.delay
    return result


def check_probabilities(args: argparse.Namespace) -> None:
    """``--loss`` and ``--delay`` are probabilities in [0, 1): at 1 nothing would arrive."""
    for name in ("loss", "delay"):
        if not 0.0 <= getattr(args, name) < 1.0:
            raise ValueError(f"--{name} must be in [0, 1)")


def run(args: argparse.Namespace) -> int:
    worlds = load_worlds(args.worlds)  # all or nothing: nothing printed on bad input
    check_probabilities(args)
    failed = 0
    for world in worlds:
        result = solve_world(world, args.algorithm, args)
        failed += not result.converged
        sys.stdout.write(json.dumps(result.to_json()) + "\n")
        sys.stdout.flush()
    return 1 if failed else 0
