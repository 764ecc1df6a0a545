"""The ``floor`` node: the transport floor of a robot fleet, for ``scripts/bench_ros.py``.

The allocator's rounds with the allocation taken out: every robot of the fleet publishes
one ``std_msgs/String`` of ``payload_bytes`` per round on one topic with the robots' state
QoS and waits for every other robot's message of that round before the next, on the same
executor as the robots. Like the robots it publishes its last two rounds again when
nothing arrives for a while (a reader that DDS matched late misses earlier messages),
and counts those resends. What a round costs here is what ROS, DDS and rclpy cost; whatever a
robot round costs beyond it is the allocator's and the round protocol's.

``robot_ids`` runs several robots in one process (as ``robot`` does). Each process writes
its figures as JSON to ``out_path`` once its robots have run ``rounds`` rounds: wall time
and CPU (user + system of the whole process, ``getrusage``) between the start of round 1
and the end of the last round, so start-up and DDS discovery are not in it.
"""

from __future__ import annotations

import json
import resource
import time
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_msgs.msg import String

from gaca_ros.ros.nodes import startup
from gaca_ros.ros.nodes import qos
from gaca_ros.ros.runtime import make_executor, start_process

#: Topic of the floor's messages, apart from the robots' states.
FLOOR_TOPIC = "gaca/floor"
#: Seconds a process keeps serving after its last round, so laggards get its messages.
LINGER = 2.0
#: Seconds without any message after which a waiting robot publishes its last two rounds
#: again: a volatile reader that matched a writer late misses what it published before.
QUIET = 0.5
#: Seconds a process serves at most after its last measured round (the others may be gone).
MAX_LINGER = 30.0
#: Rounds run after the measured ones, so that a robot still in the last measured round
#: gets everyone's messages of it (a robot that is done only answers with resends).
EXTRA_ROUNDS = 2


def _cpu_seconds() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


class FloorRobot(Node):
    """One robot of the floor: publish round ``k``, wait for everyone's round ``k``."""

    def __init__(self, robot_id: int, *, fleet_size: int, rounds: int, payload_bytes: int,
                 **kwargs) -> None:
        super().__init__(f"floor_{robot_id}", **kwargs)
        self.robot_id, self.fleet_size, self.rounds = robot_id, fleet_size, rounds
        self._padding = "x" * payload_bytes
        profile = qos.state(fleet_size)
        self._pub = self.create_publisher(String, FLOOR_TOPIC, profile)
        self._sub = self.create_subscription(String, FLOOR_TOPIC, self._on_message, profile)
        self._heard: dict[int, set[int]] = {}
        self.round = 0
        self.resends = 0
        self.started: float | None = None
        self.finished: float | None = None
        self.done = False
        self._sent: list[str] = []
        self._quiet_since = time.monotonic()
        self._timer = self.create_timer(0.1, self._on_tick)

    def matched(self) -> bool:
        return self._pub.get_subscription_count() >= self.fleet_size and \
            self._sub.get_publisher_count() >= self.fleet_size

    def begin(self) -> None:
        self.started = time.monotonic()
        self._next()

    def _next(self) -> None:
        self.round += 1
        # the header is what a robot reads of a state before deciding it is one it needs;
        # it is sent whole even when the payload size is smaller
        header = f"{self.round} {self.robot_id} "
        text = (header + self._padding)[:max(len(self._padding), len(header))]
        self._sent = [*self._sent[-1:], text]
        self._pub.publish(String(data=text))
        self._advance()

    def _on_tick(self) -> None:
        now = time.monotonic()
        if self.round and now - self._quiet_since > QUIET:
            self._quiet_since = now
            self.resends += 1
            for text in self._sent:
                self._pub.publish(String(data=text))

    def _on_message(self, msg: String) -> None:
        round_, sender = (int(v) for v in msg.data.split(" ", 2)[:2])
        if sender == self.robot_id or round_ < self.round or \
                sender in self._heard.get(round_, ()):
            return  # an echo, or old news: resends must not silence our own
        self._quiet_since = time.monotonic()
        self._heard.setdefault(round_, set()).add(sender)
        self._advance()

    def _advance(self) -> None:
        while self.round and len(self._heard.get(self.round, ())) >= self.fleet_size - 1:
            self._heard.pop(self.round)
            if self.round == self.rounds:
                self.finished = time.monotonic()
            if self.round == self.rounds + EXTRA_ROUNDS:
                self.done = True
                return
            self._next()


def _round_seconds(robot: FloorRobot, rounds: int) -> float:
    """Mean seconds per round of one robot that has finished its rounds."""
    assert robot.started is not None and robot.finished is not None
    return (robot.finished - robot.started) / rounds


#: The floor's parameters (``-p`` or a parameter file) and their defaults: robots of this
#: process, robots of the whole floor fleet, rounds to run, characters per message, where
#: the figures go.
PARAMETERS = {"robot_ids": [0], "fleet_size": 20, "rounds": 50, "payload_bytes": 2000,
              "out_path": "floor.json"}


def main(args: list[str] | None = None) -> None:
    """Run this process's floor robots, write the figures, exit."""
    start_process("floor", args)
    nodes: list[FloorRobot] = []
    try:
        # read without a probe node (see nodes.robot.requested_parameter)
        given = {**PARAMETERS, **startup.process_parameters(args)}
        ids, fleet_size, rounds, payload, out_path = (given[name] for name in PARAMETERS)
        nodes = [FloorRobot(i, fleet_size=fleet_size, rounds=rounds, payload_bytes=payload)
                 for i in ids]
        executor = make_executor()
        for node in nodes:
            executor.add_node(node)
        startup.announce_heard(nodes)
        while not all(node.matched() for node in nodes):
            executor.spin_once(timeout_sec=0.05)
        cpu, wall = _cpu_seconds(), time.monotonic()
        for node in nodes:
            node.begin()
        while any(node.finished is None for node in nodes):
            executor.spin_once(timeout_sec=0.5)
        cpu, wall = _cpu_seconds() - cpu, time.monotonic() - wall
        report = {"robots": ids, "rounds": rounds, "payload_bytes": payload,
                  "cpu_seconds": cpu, "wall_seconds": wall,
                  "resends": sum(n.resends for n in nodes),
                  "round_seconds": [_round_seconds(n, rounds) for n in nodes]}
        lingered = time.monotonic()
        while time.monotonic() - lingered < LINGER or \
                not all(n.done for n in nodes) and time.monotonic() - lingered < MAX_LINGER:
            executor.spin_once(timeout_sec=0.1)
        Path(out_path).write_text(json.dumps(report), encoding="utf-8")
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
