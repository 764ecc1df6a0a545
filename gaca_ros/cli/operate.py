"""``gaca task``, ``gaca robots``, ``gaca robot``: operate a running fleet from a shell.

Each command is one :class:`~gaca_ros.client.FleetClient` call on the domain
(``--domain``, else ``$ROS_DOMAIN_ID``), signed with ``$GACA_KEYSTORE`` when set, and
prints JSON lines. Exit codes: 0 done, 1 nothing answered in time ("no fleet heard on
domain N", or the awaited answer did not come), 2 bad input (the field named, nothing sent).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Any, Callable

from gaca_ros.cli import UsageError, require_ros
from gaca_ros.client.requests import TaskRequest, control, task_id

#: Seconds without a new robot after which ``gaca robots`` and ``gaca task status`` take the
#: fleet as heard: more than a heartbeat, so every state and the status history are in.
LISTEN = 1.5


def _common(p: argparse.ArgumentParser, timeout: float = 10.0) -> None:
    p.add_argument("--domain", type=int, default=None, metavar="N",
                   help="ROS domain id of the fleet (default: $ROS_DOMAIN_ID, else 0)")
    p.add_argument("--timeout", type=float, default=timeout, metavar="S",
                   help=f"seconds to wait for the fleet's answer (default: {timeout:g})")


def register(sub: argparse._SubParsersAction) -> None:
    task = sub.add_parser("task", help="submit, cancel, watch tasks of a running fleet",
                          description=__doc__.split("\n\n")[0])
    verbs = task.add_subparsers(dest="verb", required=True, metavar="VERB")
    submit = verbs.add_parser("submit", help="submit a task; prints {\"id\": ...}")
    submit.add_argument("--position", type=float, nargs="+", required=True,
                        metavar="X", help="X Y [Z] in frame map")
    submit.add_argument("--requires", nargs="+", default=[], metavar="CAP",
                        help="capabilities the robot must have")
    submit.add_argument("--duration", type=float, default=None, metavar="S",
                        help="seconds of work at the task")
    submit.add_argument("--window", type=float, nargs=2, default=None, metavar=("A", "B"),
                        help="earliest and latest start")
    submit.add_argument("--priority", type=float, default=None, metavar="P")
    submit.add_argument("--robot", type=int, default=None, metavar="K",
                        help="pin the task to robot K (direct assignment)")
    submit.add_argument("--id", default=None, help="task id (default: a fresh one)")
    cancel = verbs.add_parser("cancel", help="cancel a task; prints its final status")
    cancel.add_argument("id")
    status = verbs.add_parser("status", help="one JSON line per task (or for ID)")
    status.add_argument("id", nargs="?", default=None)
    wait = verbs.add_parser("wait", help="wait until the task is done or cancelled")
    wait.add_argument("id")
    for verb, timeout in ((submit, 10.0), (cancel, 10.0), (status, 10.0), (wait, 60.0)):
        _common(verb, timeout)
    task.set_defaults(run=run_task)

    robots = sub.add_parser("robots", help="one JSON line per robot of a running fleet")
    _common(robots)
    robots.set_defaults(run=run_robots)

    robot = sub.add_parser("robot", help="drain, pause or resume one robot")
    actions = robot.add_subparsers(dest="action", required=True, metavar="ACTION")
    drain = actions.add_parser("drain", help="the robot takes no new work")
    drain.add_argument("robot", type=int, metavar="K")
    drain.add_argument("--policy", choices=("reassign", "finish"), default="reassign",
                       help="give every task back (reassign, default) or finish the one in "
                       "progress")
    for name, text in (("pause", "hold still, keep the route, take no new work"),
                       ("resume", "take work again")):
        actions.add_parser(name, help=text).add_argument("robot", type=int, metavar="K")
    for parser in actions.choices.values():
        _common(parser)
    robot.set_defaults(run=run_robot)


def _client(args: argparse.Namespace) -> Any:
    """The fleet client of one command, discovery pinned to this machine's loopback."""
    require_ros(f"gaca {args.command}")
    from gaca_ros.client import FleetClient
    from gaca_ros.ros.runner.netns import localhost_env

    for key, value in localhost_env().items():
        os.environ.setdefault(key, value)
    if args.domain is not None and not 0 <= args.domain <= 232:
        raise UsageError(f"domain: must be a ROS domain id 0..232, got {args.domain}")
    if args.timeout is not None and not args.timeout > 0:
        raise UsageError(f"timeout: must be positive, got {args.timeout}")
    try:
        return FleetClient(domain=args.domain)
    except (OSError, ValueError) as exc:  # a $GACA_KEYSTORE that cannot be loaded
        raise UsageError(f"keystore: {exc}") from None


def _answer(args: argparse.Namespace, call: Callable[[Any], int]) -> int:
    """Run ``call(client)``; a timeout is exit 1 with its message."""
    client = _client(args)
    try:
        return call(client)
    except TimeoutError as exc:
        print(f"gaca {args.command}: {exc}", file=sys.stderr)
        return 1
    finally:
        client.close()


def _print(line: dict[str, Any]) -> None:
    print(json.dumps(line), flush=True)


def _listen(client: Any, timeout: float) -> None:
    """Until the whole fleet is heard (``FleetClient.settle``)."""
    client.settle(timeout, quiet=LISTEN)


def run_task(args: argparse.Namespace) -> int:
    try:
        if args.verb == "submit":
            request = TaskRequest(args.position, requires=args.requires,
                                  duration=args.duration, window=args.window,
                                  priority=args.priority, robot=args.robot, id=args.id)
        else:
            request = None
            if args.id is not None:
                task_id(args.id)
    except ValueError as exc:
        raise UsageError(str(exc)) from None

    def call(client: Any) -> int:
        if request is not None:
            handle = client.submit(request.position, timeout=args.timeout,
                                   **{k: getattr(request, k) for k in (
                                       "requires", "duration", "window", "priority",
                                       "robot", "id")})
            _print({"id": handle.id})
        elif args.verb == "cancel":
            _print(client.cancel(args.id, timeout=args.timeout).line())
        elif args.verb == "wait":
            client.wait_for_fleet(args.timeout)
            _print(client.wait(args.id, timeout=args.timeout).line())
        else:
            _listen(client, args.timeout)
            infos = client.status() if args.id is None else [client.task(args.id)]
            if infos == [None]:
                print(f"gaca task: no robot on domain {client.domain} knows task "
                      f"{args.id!r}", file=sys.stderr)
                return 1
            for info in infos:
                _print(info.line())
        return 0

    return _answer(args, call)


def run_robots(args: argparse.Namespace) -> int:
    def call(client: Any) -> int:
        _listen(client, args.timeout)
        for info in client.robots():
            _print(info.line())
        return 0

    return _answer(args, call)


def run_robot(args: argparse.Namespace) -> int:
    try:
        request = control(args.robot, args.action, getattr(args, "policy", "reassign"))
    except ValueError as exc:
        raise UsageError(str(exc)) from None

    def call(client: Any) -> int:
        client.wait_for_fleet(args.timeout)
        method = {"drain": lambda: client.drain(request.robot, request.policy,
                                                timeout=args.timeout),
                  "pause": lambda: client.pause(request.robot, timeout=args.timeout),
                  "resume": lambda: client.resume(request.robot, timeout=args.timeout)}
        _print(method[args.action]().line())
        return 0

    return _answer(args, call)
