"""``gaca dashboard``: a live web page of a running fleet on 127.0.0.1.

Robots, their routes, tasks coloured by status and the event log, updated live from the
fleet's topics, with forms to submit and cancel tasks (``gaca_ros.dashboard``). Runs until
Ctrl-C or SIGTERM; the fleet is the one on ``--domain`` (else ``$ROS_DOMAIN_ID``), tasks
are signed with ``$GACA_KEYSTORE`` when set.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from gaca_ros.cli import UsageError, require_ros


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("dashboard", help="a live web page of a running fleet",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("--port", type=int, default=None, metavar="P",
                   help="port on 127.0.0.1 (default: 8765)")
    p.add_argument("--domain", type=int, default=None, metavar="N",
                   help="ROS domain id of the fleet (default: $ROS_DOMAIN_ID, else 0)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.port is not None and not 0 < args.port < 65536:
        raise UsageError(f"port: must be 1..65535, got {args.port}")
    if args.domain is not None and not 0 <= args.domain <= 232:
        raise UsageError(f"domain: must be a ROS domain id 0..232, got {args.domain}")
    require_ros("gaca dashboard")
    import os

    from gaca_ros.dashboard.server import DEFAULT_PORT, DashboardServer
    from gaca_ros.ros.runner.netns import localhost_env

    for key, value in localhost_env().items():
        os.environ.setdefault(key, value)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        server = DashboardServer(domain=args.domain,
                                 port=DEFAULT_PORT if args.port is None else args.port)
    except (OSError, ValueError) as exc:
        raise UsageError(f"keystore: {exc}") from None
    try:
        server.start()
    except OSError as exc:
        server.close()
        raise UsageError(f"port: {exc}") from None
    print(f"dashboard on {server.url} (fleet on domain {server.client.domain}); Ctrl-C "
          "stops it", file=sys.stderr, flush=True)
    try:
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
    return 0
