"""Logging a dropped message, throttled: one helper for every node that decodes input.

A node never crashes on a message; it drops it, counts it where it keeps counters, and
says so in its log. A flood of bad messages must not flood the log too, so the line is
throttled, per node and per message kind: one line per ``LOG_THROTTLE`` seconds for each
kind, so that a flood of bad worlds does not hide the one forged state that follows.
"""

from __future__ import annotations

import weakref
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rclpy.node import Node

#: Seconds between two log lines about dropped messages of one kind at one node.
LOG_THROTTLE = 5.0

# rclpy throttles per logger object and call site: one child logger per (node, kind) keeps
# a throttle per kind (a child made anew on every call would never throttle)
_LOGGERS: weakref.WeakKeyDictionary[Any, dict[str, Any]] = weakref.WeakKeyDictionary()


def log_rejected(kind: str, exc: Exception, *, node: Node) -> None:
    """Log that a ``kind`` message (``world``, ``state``, ...) was dropped, and why."""
    loggers = _LOGGERS.setdefault(node, {})
    logger = loggers.get(kind)
    if logger is None:
        logger = loggers[kind] = node.get_logger().get_child(f"dropped_{kind}")
    logger.warning(f"dropped a {kind} message ({exc})", throttle_duration_sec=LOG_THROTTLE)
