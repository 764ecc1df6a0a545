"""``gaca plot``: the paper's figures and a short report.md from an experiment's records.

Writes PNGs (Figs. 1-5, each only when the records hold its data) and ``report.md`` into
``--out-dir``, and prints the files written. Exit codes: 0 done, 2 bad or empty input.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from gaca_ros.cli import UsageError
from gaca_ros.core.world import load_worlds
from gaca_ros.lab.records import read_records


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plot", help="figures and report.md from experiment records",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("results", type=Path, help="results file written by gaca experiment")
    p.add_argument("--out-dir", type=Path, default=None,
                   help="where figures and report.md go (default: RESULTS stem + '-figures')")
    p.add_argument("--worlds", type=Path, default=None,
                   help="world file the results came from, for the allocation figure "
                   "(default: rebuild generated worlds from their names)")
    p.add_argument("--world-seed", type=int, default=0,
                   help="--world-seed the experiment used (default: 0)")
    p.add_argument("--example", default=None, metavar="WORLD",
                   help="world to draw in the allocation figure (default: the one nearest "
                   "10 robots and 25 tasks)")
    p.set_defaults(run=run)


def default_out_dir(results: Path) -> Path:
    return results.with_name(results.stem + "-figures")


def run(args: argparse.Namespace) -> int:
    records = read_records(args.results)
    if not records:
        raise UsageError(f"{args.results} holds no records")
    worlds = {w.name: w for w in load_worlds(args.worlds)} if args.worlds else None
    if args.example is not None and args.example not in {r.world for r in records}:
        raise UsageError(f"--example: no records for world '{args.example}'")
    from gaca_ros.viz.plotting import plot_all  # matplotlib only loads for this subcommand
    from gaca_ros.lab.report import write_report

    out_dir = args.out_dir or default_out_dir(args.results)
    out_dir.mkdir(parents=True, exist_ok=True)
    figures = plot_all(records, out_dir, worlds=worlds, world_seed=args.world_seed,
                       example=args.example)
    report = write_report(records, figures, out_dir / "report.md", source=args.results)
    if not any(f.name.startswith("fig1_") for f in figures):
        print("gaca plot: no allocation figure: no world with an oracle record could be "
              "rebuilt (pass --worlds or --world-seed)", file=sys.stderr)
    for path in (*figures, report):
        print(path)
    return 0
