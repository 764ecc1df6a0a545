"""``gaca experiment``: run algorithms and the MILP oracle over many worlds, one record each.

Records go to ``--out`` as JSON lines (a CSV copy beside it); a re-run skips the worlds
already there. Exit codes: 0 done, 1 an algorithm raised (records so far are kept), 2 bad
input (nothing written), 130 interrupted (records so far are kept).

With ``--transport ros``, ``--kill``, ``--restart`` and ``--late`` inject process faults
(``gaca_ros.ros.runner.experiment.FaultPlan``; see ``docs/ros_reliability.md``) and
``--round-timeout`` and ``--dropout-timeout`` set how long robots wait for a silent neighbour.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from gaca_ros.cli import UsageError, require_ros
from gaca_ros.cli.solve import add_run_arguments, settings_from_args
from gaca_ros.core.generate import PROTOCOLS, protocol_worlds
from gaca_ros.core.world import World, load_worlds
from gaca_ros.lab.experiment import EXECUTORS, parse_algorithms, run_experiment
from gaca_ros.lab.records import read_records
from gaca_ros.lab.report import format_summary, summarize
from gaca_ros.ros.runner import experiment as fleet
from gaca_ros.ros.runner.experiment import FaultPlan, parse_fault
from gaca_ros.ros.protocol.rounds import RoundTiming
from gaca_ros.service import RunSettings, preflight

TRANSPORTS = ("inproc", "ros")
DEFAULT_ALGORITHMS = "gaca,cbba-discounted,cbba-minsum"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("experiment", help="run algorithms + MILP oracle over many worlds",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("--transport", choices=TRANSPORTS, default="inproc",
                   help="inproc: simulator in worker processes (default); ros: one rclpy "
                   "node per robot")
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--worlds", type=Path, help="world file (JSON object or list)")
    source.add_argument("--protocol", choices=PROTOCOLS,
                        help="paper: 5/10/15/20 agents x --per-size worlds; variety: agents "
                        "5-20 x tasks 10-50 x --per-cell worlds")
    p.add_argument("--per-size", type=int, default=20,
                   help="worlds per swarm size for --protocol paper (default: 20; the "
                   "paper used 1000)")
    p.add_argument("--per-cell", type=int, default=5,
                   help="worlds per (agents, tasks) cell for --protocol variety (default: 5)")
    p.add_argument("--world-seed", type=int, default=0,
                   help="seed of the generated worlds (default: 0; --seed is for faults)")
    p.add_argument("--algorithms", default=DEFAULT_ALGORITHMS,
                   help="comma-separated labels: gaca, gaca+refine, cbba-minsum, "
                   f"cbba-discounted, milp, ... (default: {DEFAULT_ALGORITHMS}); the MILP "
                   "oracle always runs")
    p.add_argument("--jobs", type=int, default=0,
                   help="worker processes (default 0: one per core)")
    p.add_argument("--executor", choices=EXECUTORS, default="process",
                   help="where worlds run: worker processes here (default) or a Dask "
                   "cluster (a local one on loopback with --jobs workers, or --scheduler)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="address of a running Dask scheduler (implies --executor dask); "
                   "its workers need gaca_ros installed")
    p.add_argument("--out", type=Path, required=True,
                   help="results file (JSONL, appended to; CSV written beside it)")
    add_run_arguments(p)
    ros = p.add_argument_group("ROS transport: timing and fault injection")
    timing = RoundTiming()
    ros.add_argument("--round-timeout", type=float, default=timing.round_timeout,
                     metavar="S", help="seconds a round waits for a neighbour before it "
                     f"proceeds without it (default: {timing.round_timeout})")
    ros.add_argument("--dropout-timeout", type=float, default=timing.dropout_timeout,
                     metavar="S", help="seconds of silence after which a neighbour is lost "
                     f"and its tasks are released (default: {timing.dropout_timeout})")
    ros.add_argument("--kill", action="append", default=[], metavar="ROBOT@ROUND",
                     help="SIGKILL robot ROBOT's process instead of publishing its state "
                     "of round ROUND of a world (repeatable)")
    ros.add_argument("--restart", action="append", default=[], metavar="ROBOT@SECONDS",
                     help="start a fresh process for a --kill'ed robot SECONDS after its "
                     "death (repeatable)")
    ros.add_argument("--late", action="append", default=[], metavar="ROBOT@SECONDS",
                     help="start robot ROBOT's process SECONDS after the first world "
                     "was sent (repeatable)")
    p.set_defaults(run=run)


def ros_options(args: argparse.Namespace) -> tuple[RoundTiming, FaultPlan]:
    """The round timing and fault plan of the ROS options; faults need ``--transport ros``."""
    try:
        timing = RoundTiming(round_timeout=args.round_timeout,
                             dropout_timeout=args.dropout_timeout)
        faults = FaultPlan(kill=dict(parse_fault(k, int) for k in args.kill),
                           restart=dict(parse_fault(r) for r in args.restart),
                           late=dict(parse_fault(t) for t in args.late))
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if (args.executor != "process" or args.scheduler) and args.transport == "ros":
        raise UsageError("--executor and --scheduler are for --transport inproc")
    if faults.robots and args.transport != "ros":
        raise UsageError("--kill, --restart and --late need --transport ros")
    return timing, faults


def selected_worlds(args: argparse.Namespace) -> list[World]:
    """The worlds of ``--worlds`` or ``--protocol``, validated before anything is written."""
    if args.per_size < 1 or args.per_cell < 1:
        raise UsageError("--per-size and --per-cell must be at least 1")
    if args.worlds is None:
        return protocol_worlds(args.protocol, per_size=args.per_size, per_cell=args.per_cell,
                               seed=args.world_seed)
    worlds = load_worlds(args.worlds)
    if not worlds:
        raise UsageError(f"{args.worlds} holds no worlds")
    return worlds


def _check_out(path: Path) -> None:
    if path.is_dir():
        raise UsageError(f"--out {path} is a directory")
    if path.exists():
        read_records(path)  # a file that is not a results file is an error, not appended to


def run(args: argparse.Namespace) -> int:
    if args.jobs < 0:
        raise UsageError("--jobs must be 0 (all cores) or more")
    settings = settings_from_args(args)
    labels = parse_algorithms(args.algorithms, settings)
    timing, faults = ros_options(args)
    if args.transport == "ros":
        require_ros("gaca experiment --transport ros", "; or use --transport inproc")
    worlds = selected_worlds(args)
    _check_out(args.out)
    try:
        preflight(labels, settings)
        if args.transport == "ros":
            run_ros(worlds, labels, args.out, settings, timing=timing, faults=faults)
        else:
            executor = "dask" if args.scheduler else args.executor
            run_experiment(worlds, labels, args.out, settings=settings,
                           jobs=args.jobs or None, executor=executor,
                           scheduler=args.scheduler)
    except RuntimeError as exc:  # an algorithm raised, or the ROS fleet failed
        kept = f"; records so far kept in {args.out}" if args.out.exists() else ""
        print(f"gaca experiment: error: {exc}{kept}", file=sys.stderr)
        return 1
    sys.stdout.write(format_summary(summarize(read_records(args.out))))
    return 0


def run_ros(worlds: list[World], labels: tuple[str, ...], out: Path,
            settings: RunSettings, *, timing: RoundTiming = RoundTiming(),
            faults: FaultPlan = FaultPlan()) -> None:
    """``--transport ros``: ``gaca_ros.ros.runner.experiment`` (pure Python; the nodes it
    starts need rclpy) runs one node per robot and writes the same records (its coordinator uses
    ``records.record_from_run``)."""
    robots = max(w.n_agents for w in worlds)
    try:
        faults.check(robots)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    config = fleet.FleetConfig(settings=settings, timing=timing, faults=faults)
    fleet.run_ros_experiment(worlds, labels, out, config, progress=sys.stderr)
