"""The ``oracle`` node: solves every world the coordinator asks for with the exact MILP.

Requests arrive on ``gaca/oracle_request`` (world messages with ``oracle`` set; a deep
transient-local history, so an oracle that starts late still gets them). Answers
(``oracle.v1``: optimum, whether it is proven, gap, routes) are published for the
coordinator and appended to a JSONL log. With a keystore (``keystore`` parameter or
``$GACA_KEYSTORE``) answers are signed as ``oracle`` and a request not signed by the
coordinator is dropped, counted (:attr:`OracleNode.dropped`) and logged. Solving runs in a
worker thread, one world at a time in arrival order, so the node keeps taking requests
while CBC works; the process lowers its own priority (``nice``) so solving yields the CPU
to the robots it shares the machine with. A world whose model is too large to build within
the limits is answered at once, ``optimal: false`` with the reason (``oracle.milp``).

More (design notes, measurements): docs/modules.md, ``gaca_ros.ros.nodes.oracle``.
"""

from __future__ import annotations

import hashlib
import json
import os
import queue
import threading
from collections import Counter, OrderedDict
from dataclasses import replace
from datetime import datetime, timezone
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_msgs.msg import String

from gaca_ros.wire import codec
from gaca_ros.wire.codec import CodecError, OracleMessage, WorldMessage
from gaca_ros.core.world import World
from gaca_ros.ros.nodes import startup
from gaca_ros.ros.protocol import params, topics
from gaca_ros.ros.nodes import qos
from gaca_ros.ros.nodes.diagnostics import publish_status
from gaca_ros.ros.protocol.status import NodeStatus
from gaca_ros.ros.protocol.rejects import log_rejected
from gaca_ros.wire.trust import ORACLE_IDENTITY, UNAUTHENTICATED, Trust, TrustError
from gaca_ros.ros.runtime import start_process

#: World ids remembered as answered or queued, so a re-delivered request is not answered twice.
REQUEST_MEMORY = 1024


def world_digest(world: World) -> str:
    """What the optimum depends on, hashed: the world without its name."""
    content = {k: v for k, v in world.to_dict().items() if k != "name"}
    return hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()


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
        super().__init__(topics.ORACLE_NODE, **kwargs)
        self.params = params.declare(self, params.ORACLE_NODE)
        self._trust = Trust.from_parameter(self.params.keystore, ORACLE_IDENTITY)
        if self.params.nice > 0:
            os.nice(self.params.nice)
        self.dropped: Counter[str] = Counter()
        self._pub = self.create_publisher(String, topics.OPTIMUM, qos.oracle())
        self._sub = self.create_subscription(String, topics.ORACLE_REQUEST, self._on_world,
                                             qos.oracle())
        self._lock = threading.Lock()  # the maps below: callback and worker thread
        #: digest -> answer, least recently used first, at most ``answer_memory``.
        self._answers: OrderedDict[str, OracleMessage] = OrderedDict()
        #: digest -> requests waiting for the solve under way or queued.
        self._waiting: dict[str, list[WorldMessage]] = {}
        self._requests: OrderedDict[str, None] = OrderedDict()
        self._queue: queue.Queue[tuple[str, WorldMessage] | None] = queue.Queue()
        self._stopping = threading.Event()
        self._worker = threading.Thread(target=self._work, name="oracle-solver", daemon=True)
        self._worker.start()
        self.solved = 0
        self.received = 0  # requests heard (before any check)
        self.sent = 0  # answers published
        self._solving: str | None = None  # the world name the worker is solving
        publish_status(self, self.status)

    def status(self) -> NodeStatus:
        """The oracle's public status (also on ``/diagnostics``): ``solving`` a world (its
        name) or ``idle``; dropped requests by reason."""
        solving = self._solving
        return NodeStatus(self.get_name(), phase="idle" if solving is None else "solving",
                          world=solving, received=self.received, sent=self.sent,
                          dropped=dict(self.dropped))

    def _on_world(self, msg: String) -> None:
        self.received += 1
        try:
            signer, body = self._trust.open(msg.data)
            world_msg = codec.decode_world_within(body, self.params)
            self._trust.admit(signer, "world", {})
        except TrustError as exc:
            self.dropped[UNAUTHENTICATED] += 1
            log_rejected("world", exc, node=self)
            return
        except CodecError as exc:
            self.dropped[exc.reason] += 1
            log_rejected("world", exc, node=self)
            return
        if not world_msg.oracle or world_msg.world_id in self._requests:
            return
        self._requests[world_msg.world_id] = None
        while len(self._requests) > REQUEST_MEMORY:
            self._requests.popitem(last=False)
        digest = world_digest(world_msg.world)
        with self._lock:
            known = self._answers.get(digest)
            if known is not None:
                self._answers.move_to_end(digest)
            elif digest in self._waiting:
                self._waiting[digest].append(world_msg)
                return
            else:
                self._waiting[digest] = [world_msg]
                self._queue.put((digest, world_msg))
                return
        self._answer(known, world_msg)

    def _work(self) -> None:
        while (job := self._queue.get()) is not None:
            digest, msg = job
            self._solving = msg.world.name
            answer = solve(msg, solver=self.params.solver, time_limit=self.params.time_limit)
            self._solving = None
            if self._stopping.is_set():
                break  # the node is being destroyed: its publisher may be gone
            self.solved += 1
            with self._lock:
                if answer.error is None:  # a failure is reported, not remembered
                    self._answers[digest] = answer
                    while len(self._answers) > self.params.answer_memory:
                        self._answers.popitem(last=False)
                requests = self._waiting.pop(digest)
            for request in requests:
                self._answer(answer, request)

    def _answer(self, answer: OracleMessage, request: WorldMessage) -> None:
        """Publish and log ``answer`` as the answer to ``request`` (its world id and name)."""
        mine = replace(answer, world_id=request.world_id, world=request.world.name)
        self._log(mine)  # logged first: whoever hears the answer finds it in the log
        self._pub.publish(String(data=self._trust.seal(codec.encode_oracle(mine))))
        self.sent += 1
        status = "optimal" if mine.optimal else f"gap {mine.gap}"
        self.get_logger().info(
            f"world {mine.world}: cost {mine.cost} ({status}, {mine.seconds:.2f} s)"
            if mine.error is None else f"world {mine.world}: {mine.error}")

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
    start_process("oracle", args)
    node = OracleNode()
    try:
        startup.announce_heard([node])
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
