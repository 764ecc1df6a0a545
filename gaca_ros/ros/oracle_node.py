"""The ``oracle`` node: solves every world the coordinator asks for with the exact MILP.

Answers (``oracle.v1``: optimum, whether it is proven, gap, routes) are published for the
coordinator and appended to a JSONL log. Solving runs in a worker thread, one world at a
time in arrival order, so the node keeps taking world messages while CBC works; the process
lowers its own priority (``nice``) so solving yields the CPU to the robots it shares the
machine with. Each world name is solved once, however many algorithms are run on it.
"""

from __future__ import annotations

import json
import os
import queue
import threading
from datetime import datetime, timezone
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_msgs.msg import String

from gaca_ros import codec
from gaca_ros.codec import CodecError, OracleMessage, WorldMessage
from gaca_ros.ros import params, qos, topics

#: Seconds between two log lines about the same kind of dropped message.
LOG_THROTTLE = 5.0


def solve(msg: WorldMessage, *, solver: str, time_limit: float) -> OracleMessage:
    """The oracle's answer for one world; a solver failure is an answer too (``error``)."""
    from gaca_ros.oracle import solve_optimal

    try:
        result = solve_optimal(msg.world, solver=solver, time_limit=time_limit)
    except Exception as exc:  # noqa: BLE001 - reported to the coordinator, not fatal
        return OracleMessage(msg.world_id, msg.world.name, None, False, None, (), 0.0, solver,
                             error=f"{type(exc).__name__}: {exc}")
    return OracleMessage(msg.world_id, msg.world.name, result.cost, result.optimal,
                         result.gap, tuple(tuple(r) for r in result.routes), result.seconds,
                         result.solver)


class OracleNode(Node):
    """Solves published worlds (see the module docstring)."""

    def __init__(self, **kwargs) -> None:
        super().__init__("gaca_oracle", **kwargs)
        self.params = params.declare(self, params.ORACLE)
        if self.params.nice > 0:
            os.nice(self.params.nice)
        self._pub = self.create_publisher(String, topics.ORACLE, qos.oracle())
        self._sub = self.create_subscription(String, topics.WORLD, self._on_world,
                                             qos.world_reader())
        self._seen: set[str] = set()
        self._queue: queue.Queue[WorldMessage | None] = queue.Queue()
        self._stopping = threading.Event()
        self._worker = threading.Thread(target=self._work, name="oracle-solver", daemon=True)
        self._worker.start()
        self.solved = 0

    def _on_world(self, msg: String) -> None:
        try:
            world_msg = codec.decode_world_within(msg.data, self.params)
        except CodecError as exc:
            self.get_logger().warning(f"dropped a world message ({exc})",
                                      throttle_duration_sec=LOG_THROTTLE)
            return
        if not world_msg.oracle or world_msg.world.name in self._seen:
            return
        self._seen.add(world_msg.world.name)
        self._queue.put(world_msg)

    def _work(self) -> None:
        while (msg := self._queue.get()) is not None:
            answer = solve(msg, solver=self.params.solver, time_limit=self.params.time_limit)
            if self._stopping.is_set():
                break  # the node is being destroyed: its publisher may be gone
            self._pub.publish(String(data=codec.encode_oracle(answer)))
            self._log(answer)
            self.solved += 1
            status = "optimal" if answer.optimal else f"gap {answer.gap}"
            self.get_logger().info(
                f"world {answer.world}: cost {answer.cost} ({status}, {answer.seconds:.2f} s)"
                if answer.error is None else f"world {answer.world}: {answer.error}")

    def _log(self, answer: OracleMessage) -> None:
        if not self.params.log_path:
            return
        line = {"time": datetime.now(timezone.utc).isoformat(timespec="seconds"),
                "world_id": answer.world_id, "world": answer.world, "cost": answer.cost,
                "optimal": answer.optimal, "gap": answer.gap, "seconds": answer.seconds,
                "solver": answer.solver, "error": answer.error,
                "routes": [list(r) for r in answer.routes]}
        path = Path(self.params.log_path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("a", encoding="utf-8") as fh:
            fh.write(json.dumps(line) + "\n")

    def destroy_node(self) -> None:
        """Stop the worker; a solve still running is abandoned (its thread is a daemon)."""
        self._stopping.set()
        self._queue.put(None)
        self._worker.join(timeout=1.0)
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    rclpy.init(args=args)
    node = OracleNode()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
