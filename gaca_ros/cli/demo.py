"""``gaca demo``: the default experiment, over ROS, with nothing to configure.

Starts one rclpy robot process per robot (10 by default), the coordinator and the MILP
oracle in a private network namespace with a ROS domain of their own, runs GACA and CBBA
(both scores) on a few generated paper-protocol worlds, then prints the results table, one
world's routes, and where the records, figures and report went. ``--transport inproc``
runs the same worlds in the in-process simulator instead (no ROS needed).

Each run first removes the files an earlier demo wrote under the same names (records,
report, figures), so they describe this run only; nothing else in the directory is touched.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from gaca_ros.cli import UsageError, require_ros
from gaca_ros.core.generate import paper_worlds
from gaca_ros.core.world import World
from gaca_ros.lab.experiment import parse_algorithms, run_experiment
from gaca_ros.lab.records import Record, csv_path, read_records
from gaca_ros.lab.report import format_summary, summarize
from gaca_ros.service import ORACLE_LABEL, RunSettings, preflight

DEMO_ALGORITHMS = "gaca,cbba-minsum,cbba-discounted"
#: Records file of a demo, inside ``--out-dir``.
RECORDS = "records.jsonl"
#: Figures a demo can write (paper-protocol worlds only: no variety heatmaps) and its report.
FIGURES = ("fig1_allocation.png", "fig2_optimality.png", "fig3_iterations.png")
REPORT = "report.md"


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
                   help="records, figures and report (default: %(default)s; a previous "
                   "demo's files there are replaced, nothing else is touched)")
    p.set_defaults(run=run)


def demo_worlds(robots: int, count: int, seed: int) -> list[World]:
    """``count`` paper-protocol worlds of ``robots`` agents, named as ``--protocol paper``
    names them so ``gaca plot`` can redraw them from the records."""
    if robots < 1 or count < 1:
        raise UsageError("--robots and --worlds must be at least 1")
    return list(paper_worlds(count, sizes=(robots,), seed=seed))


def demo_outputs(out_dir: Path) -> list[Path]:
    """Every file a demo writes into ``out_dir`` (records and their CSV copy, the oracle's
    log beside them, the report, the figures): the only files it ever removes."""
    records = out_dir / RECORDS
    return [records, csv_path(records), records.with_suffix(".oracle.jsonl"),
            out_dir / REPORT, *(out_dir / name for name in FIGURES)]


def _number(value: float | None) -> str:
    return "none" if value is None else f"{value:.2f}"


def describe_routes(world: World, records: list[Record], label: str) -> str:
    """One world's routes under ``label`` next to the proven optimum, for the terminal."""
    record = next((r for r in records if r.world == world.name and r.algorithm == label), None)
    if record is None:
        return ""
    outcome = (f"cost {_number(record.cost)}" if record.converged
               else f"did not converge ({record.reason})")
    lines = [f"{world.name} ({world.n_agents} robots, {world.n_tasks} tasks), {label}: "
             f"{outcome}, optimum {_number(record.optimum)}, {record.iterations} iterations"]
    for robot, route in enumerate(record.routes):
        lines.append(f"  robot {robot:>2}: " + (" -> ".join(map(str, route)) or "idle"))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    settings = RunSettings()
    labels = parse_algorithms(args.algorithms, settings)
    worlds = demo_worlds(args.robots, args.worlds, args.world_seed)
    preflight(labels, settings)
    if args.transport == "ros":
        require_ros("gaca demo", "; or use --transport inproc")
    if args.out_dir.exists() and not args.out_dir.is_dir():
        raise UsageError(f"--out-dir {args.out_dir} is not a directory")
    args.out_dir.mkdir(parents=True, exist_ok=True)
    for path in demo_outputs(args.out_dir):
        path.unlink(missing_ok=True)
    out = args.out_dir / RECORDS
    if args.transport == "ros":
        from gaca_ros.ros.runner.experiment import FleetConfig, run_ros_experiment

        fleet = run_ros_experiment(worlds, labels, out, FleetConfig(settings=settings),
                                   progress=sys.stderr)
        where = (f"over ROS: {args.robots} robot processes + coordinator + oracle, "
                 f"DDS isolation '{fleet.isolation}', ROS_DOMAIN_ID {fleet.domain_id}, "
                 f"{fleet.seconds:.1f} s")
    else:
        run_experiment(worlds, labels, out, settings=settings, progress=sys.stderr)
        where = "in-process simulator"
    records = read_records(out)
    from gaca_ros.viz.plotting import plot_all  # matplotlib loads only here
    from gaca_ros.lab.report import write_report

    figures = plot_all(records, args.out_dir, world_seed=args.world_seed)
    report = write_report(records, figures, args.out_dir / REPORT, source=out)
    print(f"\n{len(worlds)} worlds, {where}\n")
    print(format_summary(summarize(records)))
    print(describe_routes(worlds[0], records, labels[0]) + "\n")
    print(f"records: {out} (CSV beside it)")
    print(f"report:  {report}")
    for figure in figures:
        print(f"figure:  {figure}")
    failed = [r for r in records if r.algorithm != ORACLE_LABEL and not r.converged]
    return 1 if failed else 0
