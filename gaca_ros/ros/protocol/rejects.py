"""Logging a dropped message, throttled: one helper for every node that decodes input.

A node never crashes on a message; it drops it, counts it where it keeps counters, and
says so in its log. A flood of bad messages must not flood the log too, so the line is
throttled, per node and per message kind: one line per ``LOG_THROTTLE`` seconds for each
kind, so that a flood of bad worlds does not hide the one forged state that follows. The
line goes to the node's own logger, so it carries the node's name. A node that will take
any message because it has no keystore says so once, at start (:func:`warn_if_insecure`);
one that drops messages by the hundred says it is flooded (:class:`FloodMeter`), and one
that takes states faster than any honest robot sends them drops the excess
(:class:`SenderBudget`), which a fleet without a keystore cannot otherwise notice.
"""

from __future__ import annotations

import math
import time
import weakref
from collections import Counter
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rclpy.node import Node

    from gaca_ros.wire.trust import Trust

#: Seconds between two log lines about dropped messages of one kind at one node.
LOG_THROTTLE = 5.0
#: Messages dropped within one :data:`LOG_THROTTLE` window from which a node is flooded:
#: honest traffic drops a few (a late state of another world, a resend seen twice).
FLOOD_DROPS = 100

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


def warn_if_insecure(trust: Trust, who: str, *, node: Node) -> None:
    """Log the one start-up warning of a node without a keystore (none with one)."""
    warning = trust.insecure_warning(who)
    if warning is not None:
        node.get_logger().warning(warning)


class FloodMeter:
    """Counts a node's dropped messages per window of :data:`LOG_THROTTLE` seconds and
    returns the one warning of a window in which they reach :data:`FLOOD_DROPS`: a flood
    of forged or garbage messages can push honest ones out of the readers' history (the
    state topic is one unkeyed instance, every writer shares its history), and an operator
    must hear of it even when each drop looks routine. :meth:`flooded` says whether drops
    of one reason are at that rate now, for a robot that must not take drowned states for
    silence (``RoundSync.tick``)."""

    def __init__(self, window: float = LOG_THROTTLE, threshold: int = FLOOD_DROPS) -> None:
        self.window, self.threshold = window, threshold
        self._since = -window
        self._count: Counter[str] = Counter()
        self._until: dict[str, float] = {}  # reason -> flooded until (monotonic seconds)

    def dropped(self, reason: str, now: float) -> str | None:
        """Note one drop for ``reason`` at ``now`` (monotonic seconds)."""
        if now - self._since >= self.window:
            self._since, self._count = now, Counter()
        self._count[reason] += 1
        if self._count[reason] >= self.threshold:
            self._until[reason] = now + self.window
        total = sum(self._count.values())
        if total != self.threshold:
            return None
        causes = ", ".join(f"{n} {r}" for r, n in self._count.most_common())
        return (f"flooded: {total} messages dropped in {now - self._since:.1f} s ({causes}); "
                "honest states may be lost with them (docs/trust.md, floods)")

    def flooded(self, reason: str, now: float) -> bool:
        """Whether ``reason``'s drops reached the threshold within one window, the latest
        of them less than a window before ``now``: the flood is on, or just ended."""
        return now < self._until.get(reason, -math.inf)


class SenderBudget:
    """States a fleet robot takes per claimed sender: at most ``per_second`` in each second
    of ROS time. An honest robot sends one state a round and one per task done, so a budget
    of a few states a round is never reached by one; a forger writing under a robot's id is
    (without a keystore nothing else tells its states from that robot's), and its excess
    is dropped before the online robot spends time on it."""

    def __init__(self, per_second: float) -> None:
        if not per_second > 0:
            raise ValueError(f"per_second must be positive, got {per_second!r}")
        self.per_second = per_second
        self._window: dict[int, tuple[float, int]] = {}  # sender -> (window start, taken)

    def admit(self, sender: int, now: float) -> bool:
        start, taken = self._window.get(sender, (-math.inf, 0))
        if not now - 1.0 < start <= now:  # a new second (or the clock went back)
            start, taken = now, 0
        self._window[sender] = (start, taken + 1)
        return taken < self.per_second
