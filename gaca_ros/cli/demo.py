"""``gaca demo``: the default experiment, over ROS, with nothing to configure.

Starts one rclpy robot process per robot (10 by default), the coordinator and the MILP
oracle in a private network namespace with a ROS domain of their own, runs GACA and CBBA
(both scores) on a few generated paper-protocol worlds, then prints the results table, one
world's routes, and where the records, figures and report went. ``--transport inproc``
runs the same worlds in the in-process simulator instead (no ROS needed).

Each run starts from an empty output directory, so the figures describe this run only.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from gaca_ros.cli import UsageError
from gaca_ros.core.generate import paper_worlds
from gaca_ros.core.world import World
from gaca_ros.experiment import parse_algorithms, preflight, run_experiment, run_settings
from gaca_ros.records import ORACLE, Record, read_records
from gaca_ros.report import format_summary, summarize

DEMO_ALGORITHMS = "gaca,cbba-minsum,cbba-discounted"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="default experiment: 10 robot nodes over ROS, a few worlds",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("--robots", type=int, default=10,
                   help="robots per world, one process each (default: 10)")
    p.add_argument("--worlds", type=int, default=4,
                   help="generated paper-protocol worlds (default: 4)")
    p.add_argument("--world-seed", type=int, default=0, help="seed of the worlds (default: 0)")
    p.add_argument("--algorithms", default=DEMO_ALGORITHMS,
                   help=f"labels to compare (default: {DEMO_ALGORITHMS}); the oracle always runs")
    p.add_argument("--transport", choices=("ros", "inproc"), default="ros",
                   help="ros: one rclpy node per robot (default); inproc: the simulator")
    p.add_argument("--out-dir", type=Path, default=Path("results/demo"),
                   help="records, figures and report (default: %(default)s; emptied first)")
    p.set_defaults(run=run)


def demo_worlds(robots: int, count: int, seed: int) -> list[World]:
    """``count`` paper-protocol worlds of ``robots`` agents, named as ``--protocol paper``
    names them so ``gaca plot`` can redraw them from the records."""
    if robots < 1 or count < 1:
        raise UsageError("--robots and --worlds must be at least 1")
    return list(paper_worlds(count, sizes=(robots,), seed=seed))


def describe_routes(world: World, records: list[Record], label: str) -> str:
    """One world's routes under ``label`` next to the proven optimum, for the terminal."""
    record = next((r for r in records if r.world == world.name and r.algorithm == label), None)
    if record is None:
        return ""
    lines = [f"{world.name} ({world.n_agents} robots, {world.n_tasks} tasks), {label}: "
             f"cost {record.cost:.2f}, optimum {record.optimum:.2f}, "
             f"{record.iterations} iterations"]
    for robot, route in enumerate(record.routes):
        lines.append(f"  robot {robot:>2}: " + (" -> ".join(map(str, route)) or "idle"))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    settings = run_settings()
    labels = parse_algorithms(args.algorithms, settings)
    worlds = demo_worlds(args.robots, args.worlds, args.world_seed)
    preflight(labels, settings)
    shutil.rmtree(args.out_dir, ignore_errors=True)
    args.out_dir.mkdir(parents=True)
    out = args.out_dir / "records.jsonl"
    if args.transport == "ros":
        from gaca_ros.ros.fleet import run_ros_experiment

        fleet = run_ros_experiment(worlds, labels, out, settings=settings, progress=sys.stderr)
        where = (f"over ROS: {args.robots} robot processes + coordinator + oracle, "
                 f"DDS isolation '{fleet.isolation}', ROS_DOMAIN_ID {fleet.domain_id}, "
                 f"{fleet.seconds:.1f} s")
    else:
        run_experiment(worlds, labels, out, settings=settings, progress=sys.stderr)
        where = "in-process simulator"
    records = read_records(out)
    from gaca_ros.plotting import plot_all  # matplotlib loads only here
    from gaca_ros.report import write_report

    figures = plot_all(records, args.out_dir, world_seed=args.world_seed)
    report = write_report(records, figures, args.out_dir / "report.md", source=out)
    print(f"\n{len(worlds)} worlds, {where}\n")
    print(format_summary(summarize(records)))
    print(describe_routes(worlds[0], records, labels[0]) + "\n")
    print(f"records: {out} (CSV beside it)")
    print(f"report:  {report}")
    for figure in figures:
        print(f"figure:  {figure}")
    failed = [r for r in records if r.algorithm != ORACLE and not r.converged]
    return 1 if failed else 0
