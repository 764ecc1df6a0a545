"""Logging a dropped message, throttled: one helper for every node that decodes input.

A node never crashes on a message; it drops it, counts it where it keeps counters, and
says so in its log. A flood of bad messages must not flood the log too, so the line is
throttled, per node and per message kind: one line per ``LOG_THROTTLE`` seconds for each
kind, so that a flood of bad worlds does not hide the one forged state that follows. The
line goes to the node's own logger, so it carries the node's name.
"""

from __future__ import annotations

import time
import weakref
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rclpy.node import Node

#: Seconds between two log lines about dropped messages of one kind at one node.
LOG_THROTTLE = 5.0

# node -> kind -> monotonic time of its last line (rclpy's own throttle is per call site,
# which is this one line for every kind)
_LAST: weakref.WeakKeyDictionary[Any, dict[str, float]] = weakref.WeakKeyDictionary()


def log_rejected(kind: str, exc: Exception, *, node: Node) -> None:
    """Log that a ``kind`` message (``world``, ``state``, ...) was dropped, and why."""
    last = _LAST.setdefault(node, {})
    now = time.monotonic()
    if now - last.get(kind, -LOG_THROTTLE) < LOG_THROTTLE:
        return
    last[kind] = now
    node.get_logger().warning(f"dropped a {kind} message ({exc})")
