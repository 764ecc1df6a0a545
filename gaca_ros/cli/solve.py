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

from gaca_ros.cli import UsageError
from gaca_ros.core.algorithms import ALGORITHMS
from gaca_ros.core.topology import TOPOLOGIES
from gaca_ros.core.world import load_worlds
from gaca_ros.service import (CBBA_SCORES, CENTRALIZED, SOLVERS, RunSettings, preflight,
                              resolve_label, solve_world)

_DEFAULTS = RunSettings()


def add_run_arguments(p: argparse.ArgumentParser) -> None:
    """Options shared by ``solve`` and ``experiment``: the fields of ``RunSettings``."""
    p.add_argument("--cbba-score", choices=CBBA_SCORES, default=_DEFAULTS.cbba_score,
                   help="CBBA scoring: marginal path length (minsum, default) or Choi et "
                   "al.'s time-discounted reward (discounted)")
    p.add_argument("--refine", action="store_true",
                   help="after convergence each robot reorders its own route (2-opt, or-opt)")
    p.add_argument("--exchange", action="store_true",
                   help="after the auction the robots run a decentralized task exchange "
                   "phase (label suffix +exchange; only allocators that have one)")
    p.add_argument("--topology", default=_DEFAULTS.topology, metavar="|".join(TOPOLOGIES),
                   help="communication graph when a world has no 'comm' (default: full)")
    p.add_argument("--loss", type=float, default=_DEFAULTS.loss, metavar="P",
                   help="per-message drop probability in [0, 1) (default: 0)")
    p.add_argument("--delay", type=float, default=_DEFAULTS.delay, metavar="P",
                   help="probability in [0, 1) that a message arrives one round late, out of "
                   "order (default: 0; over ROS: held back inject_delay_seconds)")
    p.add_argument("--seed", type=int, default=_DEFAULTS.seed,
                   help="seed for injected faults (default: 0)")
    p.add_argument("--max-rounds", type=int, default=_DEFAULTS.max_rounds,
                   help="round cap before a run is reported as not converged")
    p.add_argument("--time-limit", type=float, default=_DEFAULTS.time_limit,
                   help="time limit per world of a centralized solver in seconds (default: "
                   f"{_DEFAULTS.time_limit:g})")
    p.add_argument("--solver", choices=SOLVERS, default=_DEFAULTS.solver,
                   help="MILP solver (default: cbc, bundled with PuLP)")


def settings_from_args(args: argparse.Namespace) -> RunSettings:
    """The one conversion from the options of :func:`add_run_arguments` to settings."""
    return RunSettings(topology=args.topology, loss=args.loss, delay=args.delay,
                       seed=args.seed, max_rounds=args.max_rounds, refine=args.refine,
                       exchange=args.exchange, cbba_score=args.cbba_score,
                       solver=args.solver, time_limit=args.time_limit)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("solve", help="allocate the worlds of a file, one JSON line each",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("worlds", type=Path, help="world file (JSON object or list)")
    p.add_argument("--algorithm", choices=(*ALGORITHMS, *CENTRALIZED), default="gaca",
                   help="allocation algorithm (default: gaca)")
    add_run_arguments(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    settings = settings_from_args(args)
    if args.algorithm in CENTRALIZED and (args.exchange or args.refine):
        raise UsageError(f"--exchange and --refine are for decentralized allocators; "
                         f"{args.algorithm} is a centralized solver")
    label = resolve_label(args.algorithm, settings)
    worlds = load_worlds(args.worlds)  # all or nothing: nothing printed on bad input
    preflight([label], settings)
    failed = 0
    for world in worlds:
        result = solve_world(world, label, settings)
        failed += not result.converged
        sys.stdout.write(json.dumps(result.to_json()) + "\n")
        sys.stdout.flush()
    return 1 if failed else 0
