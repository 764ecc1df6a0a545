"""A client's wiring to the fleet's topics on any node (the ROS side of ``FleetClient``).

It publishes tasks, cancels and robot controls (sealed as the client's task source when
there is a keystore) and folds statuses, states, events and task announcements into a
:class:`~gaca_ros.client.view.FleetView`. Readers take what any reader of the topics sees:
states are sealed for the robots, so their bodies are read unchecked, for display only;
nothing the client decides to send depends on a forged word beyond a wrong answer.
A message that does not decode is counted and dropped.
"""

from __future__ import annotations

from collections import Counter
from threading import Lock
from typing import Callable

from rclpy.node import Node
from std_msgs.msg import String

from gaca_ros.client.view import FleetView
from gaca_ros.ros.nodes import qos
from gaca_ros.ros.nodes.fleet_robot import STATE_FLEET
from gaca_ros.ros.protocol import topics
from gaca_ros.wire import fleet as wire
from gaca_ros.wire.codec import CodecError
from gaca_ros.wire.trust import Trust, body_of

#: The topics a client publishes on.
OUTGOING = (topics.FLEET_TASKS, topics.FLEET_CANCEL, topics.FLEET_ROBOT_CONTROL)


class ClientLink:
    """See the module docstring. ``lock`` guards ``view`` (callbacks may run on another
    thread than the caller's); ``changed`` is called after every message folded in."""

    def __init__(self, node: Node, view: FleetView, trust: Trust, lock: Lock,
                 changed: Callable[[], None]) -> None:
        self.node, self.view, self.trust, self.lock = node, view, trust, lock
        self._changed = changed
        self.dropped: Counter[str] = Counter()
        self._pubs = {name: node.create_publisher(String, name, qos.tasks())
                      for name in OUTGOING}
        self._subs = [
            node.create_subscription(String, topics.TASK_STATUS, self._on_status,
                                     qos.task_status()),
            node.create_subscription(String, topics.FLEET_STATE, self._on_state,
                                     qos.state(fleet_size=STATE_FLEET)),
            node.create_subscription(String, topics.FLEET_EVENTS, self._on_event,
                                     qos.fleet_events()),
            node.create_subscription(String, topics.FLEET_TASKS, self._on_tasks, qos.tasks())]

    def publish(self, topic: str, text: str) -> None:
        """``text`` on ``topic`` (one of :data:`OUTGOING`), sealed as this client."""
        self._pubs[topic].publish(String(data=self.trust.seal(text)))

    def matched(self, topic: str) -> int:
        """Readers matched on ``topic``: a message sent before any is lost."""
        return self._pubs[topic].get_subscription_count()

    def close(self) -> None:
        for pub in self._pubs.values():
            self.node.destroy_publisher(pub)
        for sub in self._subs:
            self.node.destroy_subscription(sub)

    def _fold(self, kind: str, apply: Callable[[], None]) -> None:
        try:
            with self.lock:
                apply()
        except (CodecError, KeyError, TypeError, ValueError):
            self.dropped[kind] += 1
            return
        self._changed()

    def _on_status(self, msg: String) -> None:
        self._fold("status", lambda: self.view.status(wire.decode_status(msg.data)))

    def _on_state(self, msg: String) -> None:
        self._fold("state", lambda: self.view.state(wire.decode_state(body_of(msg.data))))

    def _on_event(self, msg: String) -> None:
        self._fold("event", lambda: self.view.event(*wire.decode_event(msg.data)))

    def _on_tasks(self, msg: String) -> None:
        self._fold("task", lambda: self.view.announced(
            wire.decode_tasks(body_of(msg.data), now=0.0)))
