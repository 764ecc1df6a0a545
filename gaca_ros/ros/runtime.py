"""What every node process shares: how it starts, the executor it spins on and spinning until
shutdown.

Nodes spin on rclpy's events executor where available: every robot takes every other
robot's state each round, and measured here it costs a sixth of the CPU per message of
the default executor, which on a loaded machine is most of a round's latency. A small
module of its own, so no node has to import another node to start (ros2/demos keep the same
split between nodes and their shared helpers).
"""

from __future__ import annotations

import gc
from typing import Sequence

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from gaca_ros.ros.nodes import startup
from gaca_ros.ros.runner.memory import configure_process


def start_process(name: str, args: list[str] | None = None) -> None:
    """Start a node process: its start-up line first (before any DDS work, so a process
    that never speaks still left a trace), then the memory settings (before the participant
    exists), then ``rclpy.init``."""
    startup.begin(name)
    configure_process()
    rclpy.init(args=args)


def make_executor(**kwargs) -> Executor:
    """The events executor (see the module docstring), else the single-threaded one."""
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:
        return SingleThreadedExecutor(**kwargs)
    return EventsExecutor(**kwargs)


def spin_until_shutdown(nodes: Sequence[Node]) -> None:
    """Spin ``nodes`` on one executor until Ctrl-C or shutdown, then destroy them and shut
    rclpy down whatever stopped the spin (the Jazzy idiom; every node process uses it)."""
    try:
        executor = make_executor()
        for node in nodes:
            executor.add_node(node)
        startup.announce_heard(nodes)
        # what start-up made (modules, nodes, codecs) lives as long as the process: frozen,
        # the cyclic collector no longer walks it every time a round's garbage triggers
        # a full collection (~30 ms a time in a robot process)
        gc.freeze()
        # spin_once in a loop: the events executor's spin() dispatches nothing in rclpy 7.1.6
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.5)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
