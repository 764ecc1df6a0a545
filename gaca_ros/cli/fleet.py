"""``gaca fleet``: run a scenario on a simulated ROS 2 fleet in fleet mode.

One robot process per robot (or ``--robots-per-process N``), the simulated fleet and a task
feeder, in the fleet's private network namespace; ends when every task is done or the
deadline passes, and writes the same ``events.jsonl``, ``summary.json`` and figures as
``gaca online`` from what was observed on the topics (``docs/fleet_mode.md``). Exit code 1
when a task was lost or done twice, or the deadline passed. ``--serve``: the fleet runs in
the caller's network namespace and domain, prints ``{"ready": true, "domain": N}`` once
every robot is heard, takes tasks from ``gaca task`` and :mod:`gaca_ros.client` until
SIGINT or SIGTERM, then writes the outputs and exits 0 (docs/operating.md).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from gaca_ros.cli import UsageError, require_ros
from gaca_ros.cli.online import DEFAULTS, check_out_dir
from gaca_ros.core.online.delivery import DELIVERIES
from gaca_ros.core.online.robot import OnlineSettings
from gaca_ros.core.online.scenario import load_scenario
from gaca_ros.lab.online_eval import OUTPUT_FILES
from gaca_ros.ros.protocol.fleet_params import parse_cancels

if TYPE_CHECKING:
    from gaca_ros.dashboard.server import DashboardServer


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fleet", help="run a scenario on a simulated ROS 2 fleet (fleet mode)",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("scenario", type=Path, help="scenario file (or a file with one world)")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--algorithm", choices=("gaca", "cbba"), default="gaca",
                   help="allocator of each epoch (default: gaca)")
    p.add_argument("--exchange", action="store_true",
                   help="every robot runs the exchange phase after each epoch's auction")
    p.add_argument("--time-scale", type=float, default=10.0, metavar="K",
                   help="simulated seconds per wall second (default: 10)")
    p.add_argument("--robots-per-process", type=int, default=1, metavar="N",
                   help="initial robots sharing one process (default: 1)")
    p.add_argument("--record", action="store_true",
                   help="write every fleet topic to DIR/bag (rosbag2, MCAP storage)")
    p.add_argument("--round-time", type=float, default=DEFAULTS.round_time, metavar="S",
                   help=f"robots' round pace in simulated seconds (default: "
                   f"{DEFAULTS.round_time})")
    p.add_argument("--tolerance", type=float, default=DEFAULTS.tolerance, metavar="M",
                   help="a task is done within this distance of the pose (default: "
                   f"{DEFAULTS.tolerance}, as gaca online: the sim publishes exact arrivals)")
    p.add_argument("--delivery", choices=DELIVERIES, default="at_most_once",
                   help="at_most_once (default: never a task done twice; under a partition "
                   "a task may wait) or at_least_once (no task waits on a silent robot; "
                   "duplicates possible, counted); docs/delivery.md")
    p.add_argument("--cancel", action="append", default=[], metavar="TASK@TIME",
                   help="cancel TASK at scenario time TIME (repeatable)")
    p.add_argument("--deadline", type=float, default=None, metavar="S",
                   help="scenario seconds after which the run ends undone (default: "
                   "derived from the scenario)")
    p.add_argument("--timeout", type=float, default=None, metavar="S",
                   help="wall seconds for the whole run (default: none)")
    p.add_argument("--isolation", choices=("auto", "netns", "localhost", "none"),
                   default=None, help="DDS isolation (default: auto, a private network "
                   "namespace; with --serve: none, the caller's, discovery on loopback)")
    p.add_argument("--serve", action="store_true",
                   help="keep running after the scenario and take tasks from outside until "
                   "SIGINT/SIGTERM; prints {\"ready\": true, \"domain\": N} when every robot "
                   "is heard")
    p.add_argument("--domain", type=int, default=None, metavar="N",
                   help="ROS domain id (default: $ROS_DOMAIN_ID with --serve, else a leased "
                   "one)")
    p.add_argument("--dashboard", action="store_true",
                   help="with --serve: a live web page of the fleet on 127.0.0.1")
    p.add_argument("--port", type=int, default=None, metavar="P",
                   help="the dashboard's port (default: 8765)")
    p.add_argument("--keep-logs", type=Path, default=None, metavar="DIR",
                   help="keep parameter files and one log per process in DIR")
    trust = p.add_mutually_exclusive_group()
    trust.add_argument("--keystore", type=Path, default=None, metavar="DIR",
                       help="the fleet's keystore (gaca keystore create); default: a new one "
                       "for this run, in its run directory")
    trust.add_argument("--insecure", action="store_true",
                       help="seal and check nothing: any process on the domain can forge "
                       "states and tasks (RViz goal poses need it)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from gaca_ros.ros.protocol.fleet_params import fleet_options
    from gaca_ros.ros.runner.fleet_report import write_fleet_outputs
    from gaca_ros.ros.runner.fleet_mode import FleetModeConfig, run_fleet
    from gaca_ros.ros.runner.spec import FleetError

    scenario = load_scenario(args.scenario)  # bad input: refused before anything runs
    require_ros("gaca fleet")
    check_out_dir(args.out)
    if args.dashboard and not args.serve:
        raise UsageError("--dashboard needs --serve (or run gaca dashboard beside a fleet)")
    serve = serve_options(args)
    try:
        cancels = tuple(parse_cancels(",".join(args.cancel)))
        settings = OnlineSettings(round_time=args.round_time, tolerance=args.tolerance,
                                  delivery=args.delivery)
        config = FleetModeConfig(algorithm=args.algorithm, exchange=args.exchange,
                                 time_scale=args.time_scale,
                                 robots_per_process=args.robots_per_process,
                                 record=args.record, deadline=args.deadline,
                                 timeout=args.timeout, settings=settings, cancels=cancels,
                                 run_dir=args.keep_logs, **serve)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    dashboard = Dashboards(args) if args.dashboard else None
    try:
        fleet = run_fleet(args.scenario, args.out, config, progress=sys.stderr,
                          on_ready=lambda domain: ready(domain, dashboard))
    except FleetError as exc:
        print(f"gaca fleet: the fleet failed: {exc}", file=sys.stderr)
        return 1
    finally:
        if dashboard is not None:
            dashboard.close()
    ros = {"isolation": fleet.isolation, "domain_id": fleet.domain_id,
           "wall_seconds": round(fleet.seconds, 3), "time_scale": args.time_scale,
           "robots_per_process": args.robots_per_process, "exit": fleet.exit_code,
           "statuses": fleet.observed.get("statuses"),
           "unheard": fleet.observed.get("unheard", [])}
    _, summary = write_fleet_outputs(args.out, scenario, fleet.observed,
                                     algorithm=args.algorithm, settings=config.rules, ros=ros,
                                     options=fleet_options(args.exchange))
    online = summary["online"]
    # a serving fleet's stdout is its ready line, for scripts; the figures go to stderr
    report = sys.stderr if args.serve else sys.stdout
    print(f"{'run':<8} {'done':>5} {'lost':>5} {'dup':>4} {'distance':>10} {'epochs':>6} "
          f"{'makespan':>9}", file=report)
    for name, figures in (("ros", summary), ("online", online)):
        print(f"{name:<8} {figures['done']:>5} {len(figures['lost']):>5} "
              f"{figures['duplicated']:>4} {figures['distance']['total']:>10.2f} "
              f"{figures['epochs']:>6} {figures['makespan'] or 0:>9.2f}", file=report)
    if ros["unheard"]:
        print(f"started without robot(s) {ros['unheard']}: their processes started but were "
              "never heard within the sim's wait_timeout (see the fleet logs)", file=report)
    extra = ", bag" if args.record else ""
    print(f"wrote {', '.join(OUTPUT_FILES)}{extra} to {args.out} "
          f"({fleet.seconds:.1f} s wall, isolation {fleet.isolation})", file=report)
    if args.serve:  # stopped from outside: tasks still open then are not a failure
        return 1 if summary["duplicated"] else 0
    failed = summary["lost"] or summary["duplicated"] or fleet.exit_code != 0
    return 1 if failed else 0


def serve_options(args: argparse.Namespace) -> dict[str, Any]:
    """Isolation, domain and keys of the run: a serving fleet lives in the caller's
    namespace (isolation none) and domain (--domain, else $ROS_DOMAIN_ID), and is signed
    as the caller's shell is: --keystore, else $GACA_KEYSTORE, else insecure, so that the
    clients started there are heard."""
    if not args.serve:
        return {"isolation": args.isolation or "auto", "keystore": args.keystore,
                "insecure": args.insecure, "domain": args.domain}
    domain = args.domain
    if domain is None and os.environ.get("ROS_DOMAIN_ID", "").strip():
        try:
            domain = int(os.environ["ROS_DOMAIN_ID"])
        except ValueError:
            raise UsageError(f"ROS_DOMAIN_ID must be an integer, got "
                             f"{os.environ['ROS_DOMAIN_ID']!r}") from None
    keys: dict[str, Any] = {"keystore": args.keystore, "insecure": args.insecure}
    if args.keystore is None and not args.insecure:
        from gaca_ros.wire.trust import keystore_directory

        shell = keystore_directory("")
        keys = {"keystore": Path(shell), "insecure": False} if shell else \
            {"keystore": None, "insecure": True}
    return {"isolation": args.isolation or "none", "serve": True, "domain": domain, **keys}


def ready(domain: int, dashboard: Dashboards | None) -> None:
    """The serving fleet's one stdout line, once every robot is heard."""
    if dashboard is not None:
        dashboard.start(domain)
    print(json.dumps({"ready": True, "domain": domain}), flush=True)


class Dashboards:
    """``--dashboard``: the live page of :mod:`gaca_ros.dashboard`, started in this
    process on the fleet's domain once it is ready."""

    def __init__(self, args: argparse.Namespace) -> None:
        from gaca_ros.dashboard.server import DEFAULT_PORT

        self.port = DEFAULT_PORT if args.port is None else args.port
        self.server: DashboardServer | None = None

    def start(self, domain: int) -> None:
        from gaca_ros.dashboard.server import DashboardServer

        server = self.server = DashboardServer(domain=domain, port=self.port)
        server.start()
        print(f"dashboard on {server.url}", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.server is not None:
            self.server.close()
