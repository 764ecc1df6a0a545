"""What every node process says at start-up, so that a silent one can be told apart.

:func:`begin` runs first in every node's ``main``, before rclpy or DDS does anything: it
prints one line (:data:`START_MARK`, the executable and its pid) and makes SIGUSR1 dump
every thread's stack to stderr (``faulthandler``), so a process that hangs before it is
heard can be looked into (``kill -USR1 PID``; ``scripts/stress_startup.py`` does it).
:func:`announce_heard` logs one line once the process's nodes see another process's node
on the graph: DDS discovery is mutual, so from then on the others see this one too.
Both lines are in every fleet log; see ``docs/ros_reliability.md``.

:func:`process_parameters` reads what the command line sets for every node of the process,
so a node whose name depends on a parameter (``robot_<id>``) is built without a probe node.
"""

from __future__ import annotations

import faulthandler
import os
import signal
import sys
import time
from typing import Any, Sequence

import yaml
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import get_parameter_value, parameter_value_to_python

from gaca_ros.ros.protocol import topics

#: The start line's marker, for tools that read a node's log.
START_MARK = "node process started"
#: Seconds between two looks at the graph until another process's node is seen.
LOOK_PERIOD = 0.25

_began = time.monotonic()


def begin(executable: str) -> None:
    """Say this process started (before any DDS work) and arm the SIGUSR1 stack dump."""
    global _began
    _began = time.monotonic()
    faulthandler.register(signal.SIGUSR1, file=sys.stderr, all_threads=True)
    print(f"[{executable}] {START_MARK}: pid {os.getpid()}", file=sys.stderr, flush=True)


def announce_heard(nodes: Sequence[Node]) -> None:
    """Log once, from the first of ``nodes``, when a node of another process is on the
    graph (a wall-clock timer, also for nodes on sim time, that cancels itself; the
    executor spinning ``nodes`` runs it)."""
    if not nodes:
        return
    first = nodes[0]
    own = {(n.get_name(), n.get_namespace()) for n in nodes}

    def look() -> None:
        others = set(first.get_node_names_and_namespaces()) - own
        if others:
            timer.cancel()
            first.get_logger().info(f"heard on the graph {time.monotonic() - _began:.2f} s "
                                    f"after start: {len(others)} other node(s) seen")

    timer = first.create_timer(LOOK_PERIOD, look, clock=Clock(clock_type=ClockType.STEADY_TIME))


def robots_heard(node: Node) -> set[int]:
    """Ids of the robot nodes (``robot_<id>`` in ``node``'s namespace) whose state writer and
    reader are both on ``node``'s graph: a robot node that is listed but whose endpoints
    are not is not heard (seen at start-up: a robot alive and spinning whose state
    endpoints the others never discovered)."""
    state = node.resolve_topic_name(topics.STATE)

    def owners(infos) -> set[str]:
        return {i.node_name for i in infos if i.node_namespace == node.get_namespace()}

    both = owners(node.get_publishers_info_by_topic(state)) & \
        owners(node.get_subscriptions_info_by_topic(state))
    return {i for i in map(topics.robot_id_of, both) if i is not None}


def process_parameters(args: Sequence[str] | None = None) -> dict[str, Any]:
    """The parameters ``args`` (default ``sys.argv``, what ``rclpy.init`` parses) set for
    every node of the process: ``-p NAME:=VALUE`` and the ``/**`` section of each
    ``--params-file`` inside ``--ros-args``, a later one winning as in rcl.

    Why not a probe node: creating and destroying a node of its own in the process before
    the real ones (a publisher of ``/parameter_events`` at least) was what left robots
    unheard at start-up (``docs/ros_reliability.md``). A section for one node by name, or
    ``-p NODE:NAME:=VALUE``, is for that node, which reads it itself when it is built.
    """
    argv = list(sys.argv if args is None else args)
    out: dict[str, Any] = {}
    inside = False
    for arg, value in zip(argv, [*argv[1:], None]):
        if arg == "--ros-args":
            inside = True
        elif arg == "--":
            inside = False
        elif inside and arg in ("-p", "--param") and value is not None:
            name, sep, text = value.partition(":=")
            if sep and ":" not in name:
                out[name] = parameter_value_to_python(get_parameter_value(text))
        elif inside and arg == "--params-file" and value is not None:
            with open(value, encoding="utf-8") as fh:
                section = (yaml.safe_load(fh) or {}).get("/**", {})
            out.update(_flatten(section.get("ros__parameters", {})))
    return out


def _flatten(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested YAML parameters as rcl names them (``a: {b: 1}`` is ``a.b``)."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out
