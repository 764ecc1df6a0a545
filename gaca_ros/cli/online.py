"""``gaca online``: run a scenario in the online simulator beside its baselines.

Writes ``DIR/events.jsonl`` (one event per line, in time order), ``DIR/summary.json`` (the
product's figures and, under ``baselines``, greedy, re-allocation off, central re-planning
with ``--central`` and hindsight) and the figures ``DIR/trajectories.png`` and
``DIR/timeline.png``; prints a short comparison.
Exit code 1 when a task was lost or done twice.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from gaca_ros.cli import UsageError
from gaca_ros.core.algorithms import ALGORITHMS
from gaca_ros.core.online.delivery import DELIVERIES
from gaca_ros.core.online.robot import OnlineSettings
from gaca_ros.core.online.scenario import load_scenario
from gaca_ros.lab.online_central import CENTRAL
from gaca_ros.lab.online_eval import OUTPUT_FILES, evaluate, write_outputs

DEFAULTS = OnlineSettings()


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("online", help="run a scenario of tasks arriving over time",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("scenario", type=Path, help="scenario file (or a file with one world)")
    p.add_argument("--algorithm", choices=(*ALGORITHMS, "greedy", *CENTRAL), default="gaca",
                   help="online allocator (default: gaca); greedy is the dispatcher baseline, "
                   "pyvrp and milp re-plan centrally at every epoch")
    p.add_argument("--exchange", action="store_true",
                   help="a decentralized exchange phase after every epoch's auction")
    p.add_argument("--central", nargs="+", choices=CENTRAL, default=[], metavar="SOLVER",
                   help="central re-planning baselines to run beside (pyvrp, milp)")
    p.add_argument("--central-time-limit", type=float, default=2.0, metavar="S",
                   help="time limit of each epoch's central solve (default: 2)")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--round-time", type=float, default=DEFAULTS.round_time, metavar="S",
                   help="seconds per communication round: an epoch of k rounds takes effect "
                   f"k x S after it starts (default: {DEFAULTS.round_time})")
    p.add_argument("--dropout", type=float, default=DEFAULTS.dropout, metavar="S",
                   help="silence after which a robot is lost and its tasks released "
                   f"(default: {DEFAULTS.dropout})")
    p.add_argument("--delivery", choices=DELIVERIES, default=DEFAULTS.delivery,
                   help="at_least_once (default: no task waits on a silent robot) or "
                   "at_most_once (never a task done twice; a quorum of the scenario's robots "
                   "decides); docs/delivery.md")
    p.add_argument("--no-refine", action="store_true",
                   help="robots keep the allocator's order of their new tasks (default: each "
                   "reorders its own route, 2-opt / or-opt, when an epoch takes effect)")
    p.add_argument("--no-milp", action="store_true",
                   help="hindsight by the allocator only (skip the MILP oracle)")
    p.add_argument("--time-limit", type=float, default=10.0,
                   help="MILP time limit for the hindsight optimum in seconds (default: 10)")
    p.add_argument("--solver", choices=("cbc", "highs"), default="cbc",
                   help="MILP solver (default: cbc)")
    p.add_argument("--cbba-score", choices=("minsum", "discounted"), default="minsum",
                   help="CBBA scoring (default: minsum)")
    p.set_defaults(run=run)


def check_out_dir(out: Path) -> None:
    """Only files this command writes may be replaced; anything else there is refused."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} exists and is not a directory")
    if out.is_dir():
        foreign = sorted(p.name for p in out.iterdir() if p.name not in OUTPUT_FILES)
        if foreign:
            raise UsageError(f"--out {out} holds files gaca online did not write "
                             f"({', '.join(foreign[:3])}); choose an empty directory")


def _row(name: str, figures: dict[str, Any]) -> str:
    wait = figures["wait"]["median"]
    ratio = figures.get("ratio_to_hindsight")
    return (f"{name:<16} {figures['distance']['total']:>10.2f} "
            f"{'-' if ratio is None else f'{ratio:.3f}':>7} "
            f"{'-' if wait is None else f'{wait:.2f}':>8} {len(figures['lost']):>5} "
            f"{figures['duplicated']:>4} {figures['epochs']:>6}")


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)  # bad input: refused before anything is written
    check_out_dir(args.out)
    settings = OnlineSettings(round_time=args.round_time, dropout=args.dropout,
                              heartbeat=min(DEFAULTS.heartbeat, args.dropout / 4),
                              refine=not args.no_refine, delivery=args.delivery)
    options: dict[str, Any] = {"score": args.cbba_score} if args.algorithm == "cbba" else {}
    if args.exchange:
        if args.algorithm not in ALGORITHMS:
            raise UsageError(f"--exchange is for decentralized allocators, not {args.algorithm}")
        options["exchange"] = True
    for name in ("time_limit", "central_time_limit"):
        if not getattr(args, name) > 0:
            raise UsageError(f"--{name.replace('_', '-')} must be positive")
    product, summary = evaluate(scenario, args.algorithm, settings=settings, options=options,
                                milp=not args.no_milp, time_limit=args.time_limit,
                                solver=args.solver, central=args.central,
                                central_time_limit=args.central_time_limit)
    write_outputs(args.out, product, summary)
    hindsight = summary["baselines"]["hindsight"]
    print(f"{'method':<16} {'distance':>10} {'/hind':>7} {'wait p50':>8} {'lost':>5} "
          f"{'dup':>4} {'epochs':>6}")
    print(_row(summary["method"], summary))
    for name in ("no_reallocation", "greedy", *(f"central_{c}" for c in CENTRAL)):
        if name in summary["baselines"] and name != summary["method"]:
            print(_row(name, summary["baselines"][name]))
    if hindsight["distance"] is not None:
        proof = ("proved optimal" if hindsight["proved"] else
                 f"{hindsight['algorithm']} allocation, MILP skipped" if args.no_milp else
                 "MILP not proved optimal within its time limit: best allocation found")
        print(f"{'hindsight':<16} {hindsight['distance']:>10.2f}   ({proof})")
    print(f"wrote {', '.join(OUTPUT_FILES)} to {args.out}")
    return 1 if summary["lost"] or summary["duplicated"] else 0
