"""``FleetClient``: submit, cancel, watch and steer a running fleet from Python.

Two ways to use it, as an rclpy ``ActionClient`` is used. From a script,
``FleetClient(domain=N)`` makes its own context and node and spins them on a thread of its
own; the plain methods (``submit``, ``wait``, ``drain``...) then block, with a timeout. From
inside a running node, ``FleetClient(node)`` wires the fleet's topics onto that node and
never blocks its executor: the ``*_async`` methods return an ``rclpy.task.Future`` that a
timer of the node resolves. Every request is re-sent until the fleet confirms it (a status
for a submitted id, a cancelled status, the robot's mode in its state), so a request made
before discovery has matched the robots is not lost, and each is idempotent.
"""

from __future__ import annotations

import itertools
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Sequence

from gaca_ros.client.requests import TaskRequest, control, task_id
from gaca_ros.client.view import FleetView, RobotInfo, TaskInfo
from gaca_ros.ros.protocol import topics
from gaca_ros.wire import fleet as wire
from gaca_ros.wire.trust import Keystore, Trust, task_source_identity

if TYPE_CHECKING:
    from rclpy.node import Node
    from rclpy.task import Future

#: Seconds between two sendings of a request the fleet has not confirmed yet.
RESEND = 1.0
#: Default seconds a blocking call waits.
TIMEOUT = 10.0
_names = itertools.count()
#: A fleet robot's node name and namespace (``fleet_robot``).
ROBOT_NODE = "gaca_robot"


class NoFleetError(TimeoutError):
    """Nothing answered: no robot state was heard on the domain within the timeout."""


@dataclass
class _Request:
    """One request waiting for the fleet's answer: ``answer(view)`` is the result once the
    fleet confirms it (None before); ``topic``/``text`` what is (re)sent meanwhile."""

    future: Future
    answer: Callable[[FleetView], Any]
    topic: str | None = None
    text: str | None = None
    sent: float = -RESEND


class TaskHandle:
    """A submitted task: its ``id``, and its status, wait and cancel."""

    def __init__(self, client: FleetClient, task_id: str) -> None:
        self.client, self.id = client, task_id

    def status(self) -> TaskInfo | None:
        return self.client.task(self.id)

    def wait(self, timeout: float | None = TIMEOUT) -> TaskInfo:
        return self.client.wait(self.id, timeout=timeout)

    def wait_async(self) -> Future:
        return self.client.wait_async(self.id)

    def cancel(self, timeout: float | None = TIMEOUT) -> TaskInfo:
        return self.client.cancel(self.id, timeout=timeout)

    def __repr__(self) -> str:
        return f"TaskHandle({self.id!r})"


class FleetClient:
    """See the module docstring. ``node``: a running node to live on (else its own, on
    ``domain``: default ``$ROS_DOMAIN_ID``, else 0); ``keystore``: the keystore whose task
    source signs what it sends (default ``$GACA_KEYSTORE``; none: unsigned)."""

    def __init__(self, node: Node | None = None, *, domain: int | None = None,
                 keystore: str | Path | None = None) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from gaca_ros.ros.nodes.client_link import ClientLink

        self.domain = domain if domain is not None else int(os.environ.get("ROS_DOMAIN_ID",
                                                                           "0") or 0)
        self.trust = Trust(Keystore.load(keystore), task_source_identity(0)) if keystore \
            else Trust.from_parameter("", task_source_identity(0))
        self.lock = threading.Lock()
        self._requests: list[_Request] = []
        self.view = FleetView()
        self._own = node is None
        self._context = None
        self._executor = None
        self._thread: threading.Thread | None = None
        if node is None:
            self._context = rclpy.Context()
            rclpy.init(context=self._context, domain_id=self.domain)
            node = rclpy.create_node(f"gaca_client_{os.getpid()}_{next(_names)}",
                                     context=self._context)
        self.node = node
        self.link = ClientLink(node, self.view, self.trust, self.lock, self._pump)
        self._timer = node.create_timer(0.1, self._pump)
        if self._own:
            self._executor = SingleThreadedExecutor(context=self._context)
            self._executor.add_node(node)
            self._thread = threading.Thread(target=self._spin, name="gaca-client",
                                            daemon=True)
            self._thread.start()

    # ------------------------------------------------------------ futures
    def submit_async(self, position: Sequence[float], **fields: Any) -> Future:
        """Submit a task (fields of :class:`~gaca_ros.client.requests.TaskRequest`); the
        future's result is its :class:`TaskHandle` once a robot has taken it in."""
        request = TaskRequest(position, **fields)
        assert request.id is not None
        handle = TaskHandle(self, request.id)
        return self._ask(lambda view: handle if view.task(handle.id) else None,
                         topics.FLEET_TASKS, request.encode())

    def cancel_async(self, task: str) -> Future:
        """Cancel a task; the result is its status once a robot says it is cancelled (or
        done: a robot that was already there)."""
        task_id(task)
        return self._ask(lambda view: _final(view, task), topics.FLEET_CANCEL,
                         wire.encode_cancel([task]))

    def wait_async(self, task: str) -> Future:
        """The task's final status (done or cancelled), whenever it comes."""
        task_id(task)
        return self._ask(lambda view: _final(view, task))

    def drain_async(self, robot: int, policy: str = "reassign") -> Future:
        return self._control(robot, "drain", policy)

    def pause_async(self, robot: int) -> Future:
        return self._control(robot, "pause")

    def resume_async(self, robot: int) -> Future:
        return self._control(robot, "resume")

    def heard_async(self) -> Future:
        """Resolved once any robot's state has been heard (the fleet is there)."""
        return self._ask(lambda view: view.robots() or None)

    # ----------------------------------------------------------- blocking
    def submit(self, position: Sequence[float], *, timeout: float | None = TIMEOUT,
               **fields: Any) -> TaskHandle:
        """:meth:`submit_async`, waited for; :class:`NoFleetError` when no robot answers."""
        return self._result(self.submit_async(position, **fields), timeout)

    def cancel(self, task: str, *, timeout: float | None = TIMEOUT) -> TaskInfo:
        return self._result(self.cancel_async(task), timeout)

    def wait(self, task: str, *, timeout: float | None = TIMEOUT) -> TaskInfo:
        """The task's final status; ``TimeoutError`` if it is not final in time."""
        return self._result(self.wait_async(task), timeout)

    def drain(self, robot: int, policy: str = "reassign", *,
              timeout: float | None = TIMEOUT) -> RobotInfo:
        """The robot takes no new work; ``policy`` ``reassign`` gives all its tasks back,
        ``finish`` all but the one in progress. The robot's line once it says so."""
        return self._result(self.drain_async(robot, policy), timeout)

    def pause(self, robot: int, *, timeout: float | None = TIMEOUT) -> RobotInfo:
        return self._result(self.pause_async(robot), timeout)

    def resume(self, robot: int, *, timeout: float | None = TIMEOUT) -> RobotInfo:
        return self._result(self.resume_async(robot), timeout)

    def wait_for_fleet(self, timeout: float | None = TIMEOUT) -> None:
        """Until a robot is heard; :class:`NoFleetError` after ``timeout``."""
        self._result(self.heard_async(), timeout)

    def settle(self, timeout: float | None = TIMEOUT, quiet: float = 1.0) -> None:
        """Until the fleet is heard, every robot on the ROS graph and in its epochs'
        rosters has been heard and no new robot came for ``quiet`` seconds (states come at
        the heartbeat; discovering each robot takes its time): what ``robots()`` then says
        is the whole fleet, as far as ``timeout`` allows."""
        started = time.monotonic()
        self.wait_for_fleet(timeout)
        seen: set[int] = set()
        changed = time.monotonic()
        while timeout is None or time.monotonic() - started < timeout:
            on_graph = self._graph_robots()
            with self.lock:
                heard = {info.id for info in self.view.robots()}
                missing = (self.view.named() | on_graph) - heard
            if heard != seen:
                seen, changed = heard, time.monotonic()
            elif not missing and time.monotonic() - changed >= quiet:
                return
            time.sleep(0.05)

    # ---------------------------------------------------------- snapshots
    def task(self, task: str) -> TaskInfo | None:
        """The task's status as heard so far (None: no robot spoke of it yet)."""
        with self.lock:
            return self.view.task(task)

    def status(self) -> list[TaskInfo]:
        """Every task heard of so far."""
        with self.lock:
            return self.view.tasks()

    def robots(self) -> list[RobotInfo]:
        """Every robot heard so far (states come at the heartbeat: listen a moment)."""
        with self.lock:
            return self.view.robots()

    def close(self) -> None:
        """Leave the fleet's topics; an own node and context are shut down."""
        self.node.destroy_timer(self._timer)
        self.link.close()
        if self._own:
            assert self._executor is not None
            self._executor.shutdown()
            self.node.destroy_node()
            import rclpy

            rclpy.try_shutdown(context=self._context)
            if self._thread is not None:
                self._thread.join(timeout=5.0)

    def __enter__(self) -> FleetClient:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # ----------------------------------------------------------- internals
    def _control(self, robot: int, action: str, policy: str = "reassign") -> Future:
        request = control(robot, action, policy)

        def answer(view: FleetView) -> RobotInfo | None:
            info = view.robot(request.robot)
            return info if info is not None and info.state == request.mode else None

        return self._ask(answer, topics.FLEET_ROBOT_CONTROL, wire.encode_control(request))

    def _ask(self, answer: Callable[[FleetView], Any], topic: str | None = None,
             text: str | None = None) -> Future:
        from rclpy.task import Future

        request = _Request(Future(), answer, topic, text)
        with self.lock:
            self._requests.append(request)
        self._pump()
        return request.future

    def _pump(self) -> None:
        """Resolve what the fleet confirmed; (re)send the rest once the topic has readers."""
        now = time.monotonic()
        with self.lock:
            ready = [(r, r.answer(self.view)) for r in self._requests]
            self._requests = [r for r, result in ready if result is None
                              and not r.future.cancelled()]
            due = [r for r in self._requests if r.topic is not None and r.text is not None
                   and now - r.sent >= RESEND and self.link.matched(r.topic) > 0]
            for request in due:
                request.sent = now
        for request in due:
            assert request.topic is not None and request.text is not None
            self.link.publish(request.topic, request.text)
        for request, result in ready:
            if result is not None and not request.future.done():
                request.future.set_result(result)

    def _result(self, future: Future, timeout: float | None) -> Any:
        """Wait for ``future`` (resolved by the node's executor, on whatever thread)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while not future.done():
            if deadline is not None and time.monotonic() > deadline:
                future.cancel()
                with self.lock:
                    heard = bool(self.view.robots())
                if not heard:
                    raise NoFleetError(f"no fleet heard on domain {self.domain}")
                raise TimeoutError(f"no answer from the fleet on domain {self.domain} "
                                   f"within {timeout} s")
            time.sleep(0.02)
        return future.result()

    def _graph_robots(self) -> set[int]:
        """Fleet robots whose nodes are on the ROS graph (``/robot_<id>/gaca_robot``)."""
        out = set()
        for name, namespace in self.node.get_node_names_and_namespaces():
            robot = topics.robot_id_of(namespace)
            if name == ROBOT_NODE and robot is not None:
                out.add(robot)
        return out

    def _spin(self) -> None:
        assert self._executor is not None
        try:
            self._executor.spin()
        except Exception:  # noqa: BLE001 - the context was shut down under it
            pass


def _final(view: FleetView, task: str) -> TaskInfo | None:
    info = view.task(task)
    return info if info is not None and info.final else None

