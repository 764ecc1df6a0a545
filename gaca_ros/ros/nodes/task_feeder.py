"""The task feeder: plays a scenario's timeline onto the fleet's topics.

Each batch of tasks with one release time goes out as one ``task.v1`` message on
``/fleet/tasks`` at that scenario time (with the tasks' fields; windows, scenario times in
the file, become the fleet's ROS time), cancellations (``cancel`` parameter) on
``/fleet/cancel``, kills and joins on ``/fleet/sim/control`` for the simulated fleet.
Scenario time counts from the sim's start (``/fleet/sim/start``) on the ROS clock. With a
keystore (``keystore`` parameter or ``$GACA_KEYSTORE``) tasks and cancels are signed as
``task_source/0``, as the robots then require; the sim's kills and joins stay plain.

Everything it publishes is idempotent (a task id is learnt once, a dead robot cannot die
again), which keeps it simple and robust: whenever a topic gains a subscriber (a robot
that started late, or every robot right after this feeder was restarted mid-run) it
publishes everything already due on that topic again, so nothing is lost on a publisher
that DDS had not matched yet, and nothing happens twice.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from typing import Any, Sequence

from rclpy.node import Node
from std_msgs.msg import String

from gaca_ros.core.online.scenario import NO_WINDOW, Scenario, Task, load_scenario
from gaca_ros.ros.protocol import params, topics
from gaca_ros.ros.nodes import qos
from gaca_ros.ros.nodes.diagnostics import publish_status
from gaca_ros.ros.protocol.status import NodeStatus
from gaca_ros.wire import fleet as wire
from gaca_ros.ros.protocol.fleet_params import FEEDER, parse_cancels
from gaca_ros.ros.runtime import spin_until_shutdown as spin
from gaca_ros.ros.runtime import start_process
from gaca_ros.ros.nodes.fleet_sim import parse_start
from gaca_ros.ros.protocol.rejects import warn_if_insecure
from gaca_ros.wire.trust import Trust, task_source_identity


@dataclass(frozen=True)
class Entry:
    """One thing to publish at scenario time ``time``: topic and text."""

    time: float
    topic: str
    text: str


def timeline(scenario: Scenario, cancels: Sequence[tuple[str, float]] = (),
             start: float = 0.0) -> list[Entry]:
    """What the feeder publishes, in time order: task batches per release time, cancels,
    kills and joins (the latter two for the simulated fleet); ``start`` is the scenario's
    start in ROS time, which task windows are shifted by."""
    batches: dict[float, list[Task]] = {}
    for task in scenario.tasks:
        batches.setdefault(task.release, []).append(_in_ros_time(task, start))
    entries = [Entry(t, topics.FLEET_TASKS, wire.encode_tasks(batch))
               for t, batch in batches.items()]
    entries += [Entry(t, topics.FLEET_CANCEL, wire.encode_cancel([task]))
                for task, t in cancels]
    entries += [Entry(k.time, topics.SIM_CONTROL, json.dumps({"kill": k.robot}))
                for k in scenario.kills]
    entries += [Entry(j.time, topics.SIM_CONTROL,
                      json.dumps({"join": {"id": j.robot, "start": list(j.start)}}))
                for j in scenario.joins]
    order = {topics.SIM_CONTROL: 0, topics.FLEET_TASKS: 1, topics.FLEET_CANCEL: 2}
    return sorted(entries, key=lambda e: (e.time, order[e.topic]))


def _in_ros_time(task: Task, start: float) -> Task:
    """``task`` with its window (scenario times) on the ROS clock of a run from ``start``."""
    if task.window == NO_WINDOW:
        return task
    return replace(task, window=(task.window[0] + start, task.window[1] + start))


class FeederNode(Node):
    """Publishes the timeline on the ROS clock (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("task_feeder", **kwargs)
        self.params = params.declare(self, FEEDER)
        self.scenario = load_scenario(self.params.scenario_file)
        self.trust = Trust.from_parameter(self.params.keystore, task_source_identity(0))
        warn_if_insecure(self.trust, "task feeder", node=self)
        self.cancels = parse_cancels(self.params.cancel)
        self.entries: list[Entry] = []  # made at the start, whose time the windows need
        self.published = 0
        self.start: float | None = None
        self._matched = {topic: 0 for topic in self._topics()}
        self._pubs = {topic: self.create_publisher(String, topic, qos.tasks())
                      for topic in self._topics()}
        self.create_subscription(String, topics.SIM_START, self._on_start, qos.latched())
        self.create_timer(0.02, self._on_timer)
        publish_status(self, self.status)

    def status(self) -> NodeStatus:
        """The feeder's public status (also on ``/diagnostics``): ``waiting`` for the sim's
        start, ``feeding`` the scenario's timeline, ``done`` once all of it is out."""
        phase = ("waiting" if self.start is None else
                 "done" if self.published == len(self.entries) else "feeding")
        return NodeStatus(self.get_name(), phase=phase, world=self.scenario.name,
                          sent=self.published)

    @staticmethod
    def _topics() -> tuple[str, ...]:
        return (topics.FLEET_TASKS, topics.FLEET_CANCEL, topics.SIM_CONTROL)

    def _on_start(self, msg: String) -> None:
        start = parse_start(msg.data)
        if start is not None and self.start is None:
            self.start = start
            self.entries = [e if e.topic == topics.SIM_CONTROL
                            else replace(e, text=self.trust.seal(e.text))
                            for e in timeline(self.scenario, self.cancels, start)]
            self.get_logger().info(f"scenario {self.scenario.name!r}: {len(self.entries)} "
                                   f"publications from ROS time {start:.3f}")

    def _on_timer(self) -> None:
        if self.start is None:
            return
        now = self.get_clock().now().nanoseconds * 1e-9 - self.start
        for topic, pub in self._pubs.items():
            count = pub.get_subscription_count()
            if count > self._matched[topic]:
                for entry in self.entries[:self.published]:
                    if entry.topic == topic:
                        pub.publish(String(data=entry.text))
            self._matched[topic] = count
        while self.published < len(self.entries) and self.entries[self.published].time <= now:
            entry = self.entries[self.published]
            self._pubs[entry.topic].publish(String(data=entry.text))
            self.published += 1


def main(args: list[str] | None = None) -> None:
    start_process("task_feeder", args)
    spin([FeederNode()])


if __name__ == "__main__":
    main()
