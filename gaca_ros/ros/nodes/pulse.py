"""A fleet robot stays heard while its allocator computes.

An epoch's long computations (building a heterogeneous world and its allocator, a GACA
step pricing a hundred tasks: measured up to 1 s of CPU per step, several wall seconds on
a shared machine) run inside an executor callback, so the robot's node sends nothing and,
on ``use_sim_time``, even its clock stands still: its peers, on the sim's clock, dropped it
after the dropout and it gave its own route up on waking (a 200-task burst never finished).
:class:`Pulse` is the robot's :data:`~gaca_ros.core.online.robot.Compute`: while a
computation runs on the executor thread, its own thread reads the ROS time (from a clock
node of its own, on sim time) and publishes the robot's ``announce`` every heartbeat, as
the executor would between rounds. A lock keeps the two threads apart: the pulse touches
the robot only while the executor thread is inside the computation, which reads and writes
nothing but the epoch's allocator and world.
"""

from __future__ import annotations

import threading
from typing import Any, Callable

from rclpy.clock import Clock
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.parameter import Parameter

from gaca_ros.ros.runtime import make_executor

#: Wall seconds between two looks at the clock while a computation runs.
PERIOD = 0.02


class Pulse:
    """Runs ``work`` on the calling thread and ``beat(now)`` from its own meanwhile, every
    ``heartbeat`` seconds of ROS time since ``last_sent()``."""

    def __init__(self, node: Node, heartbeat: float, last_sent: Callable[[], float],
                 beat: Callable[[float], None]) -> None:
        self._heartbeat, self._last_sent, self._beat = heartbeat, last_sent, beat
        self._lock = threading.Lock()
        self._busy = threading.Event()  # set while a computation runs
        self._stop = threading.Event()
        self._clock_node: Node | None = None
        self._executor: Executor | None = None
        self._clock: Clock = node.get_clock()
        if node.get_parameter("use_sim_time").value:  # the node's clock waits for its thread
            self._clock_node = Node(f"{node.get_name()}_pulse", namespace=node.get_namespace(),
                                    context=node.context, enable_rosout=False,
                                    start_parameter_services=False,
                                    parameter_overrides=[Parameter("use_sim_time", value=True)])
            self._clock = self._clock_node.get_clock()
            self._executor = make_executor(context=node.context)
            self._executor.add_node(self._clock_node)
        self._thread = threading.Thread(target=self._run, name=f"{node.get_name()}-pulse",
                                        daemon=True)
        self._thread.start()

    def now(self) -> float:
        return self._clock.now().nanoseconds * 1e-9

    def __call__(self, work: Callable[[], Any], now: float) -> tuple[Any, float]:
        """:data:`~gaca_ros.core.online.robot.Compute`: ``work()``, then the time after."""
        with self._lock:
            self._busy.set()
        try:
            value = work()
        finally:
            with self._lock:
                self._busy.clear()
        return value, max(now, self.now())

    def _run(self) -> None:
        """Idle until a computation starts; then follow the clock and beat until it ends
        (the clock node spins only then: /clock comes 100 times a wall second)."""
        while self._busy.wait() and not self._stop.is_set():
            if self._executor is not None:
                try:
                    self._executor.spin_once(timeout_sec=PERIOD)
                except Exception:  # noqa: BLE001 - the context was shut down under it
                    return
            else:
                self._stop.wait(PERIOD)
            with self._lock:
                now = self.now()
                if self._busy.is_set() and now - self._last_sent() >= self._heartbeat:
                    self._beat(now)

    def close(self) -> None:
        """Stop the thread, then its clock node."""
        self._stop.set()
        self._busy.set()  # wake it to see the stop
        self._thread.join()
        if self._executor is not None and self._clock_node is not None:
            self._executor.remove_node(self._clock_node)
            self._clock_node.destroy_node()
            self._executor.shutdown()
