"""QoS profiles by role, so every node of a topic uses compatible settings.

Why each profile:

* ``world``: reliable + transient local; the writer keeps depth 1, so a robot or oracle
  that starts late gets the current world and only that one (an old world is never worth
  running). Readers keep more, so a reader busy for a moment (the oracle) loses none.
* ``state``: reliable, volatile, depth sized to the fleet. A round is a burst of one state
  per robot (plus resends), all of which must fit in each reader's history; late joiners
  have no use for old rounds.
* ``result`` / ``oracle``: reliable + transient local with room for many worlds, so a
  coordinator that (re)connects mid-run still collects what was already published; the
  oracle's requests use the same profile, so a late oracle still gets the worlds it missed.
* ``latched``: the last route or marker array for tools that connect later (RViz, Nav2).
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Results and answers kept per publisher for late subscribers.
RESULT_DEPTH = 100
#: Smallest state history, for tiny fleets.
MIN_STATE_DEPTH = 16
#: Worlds a reader may hold before it takes them.
WORLD_READER_DEPTH = 16
#: Fleet mode: task announcements, statuses and events kept per publisher.
TASK_STATUS_DEPTH = 1000


def _profile(depth: int, durability: DurabilityPolicy) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE, durability=durability)


def world() -> QoSProfile:
    return _profile(1, DurabilityPolicy.TRANSIENT_LOCAL)


def world_reader() -> QoSProfile:
    return _profile(WORLD_READER_DEPTH, DurabilityPolicy.TRANSIENT_LOCAL)


def state(fleet_size: int) -> QoSProfile:
    """Room for four messages per robot: its current and previous round, each resent."""
    return _profile(max(MIN_STATE_DEPTH, 4 * fleet_size), DurabilityPolicy.VOLATILE)


def result() -> QoSProfile:
    return _profile(RESULT_DEPTH, DurabilityPolicy.TRANSIENT_LOCAL)


def oracle() -> QoSProfile:
    return _profile(RESULT_DEPTH, DurabilityPolicy.TRANSIENT_LOCAL)


def latched() -> QoSProfile:
    return _profile(1, DurabilityPolicy.TRANSIENT_LOCAL)


def task_status() -> QoSProfile:
    """Fleet mode: every status change kept for late subscribers (a dashboard, a bag)."""
    return _profile(TASK_STATUS_DEPTH, DurabilityPolicy.TRANSIENT_LOCAL)


def fleet_events() -> QoSProfile:
    """Fleet mode: robots' events, kept so an observer that matches late loses none."""
    return _profile(TASK_STATUS_DEPTH, DurabilityPolicy.TRANSIENT_LOCAL)


def tasks() -> QoSProfile:
    """Fleet mode: task and cancel announcements, reliable, a burst of them fits."""
    return _profile(TASK_STATUS_DEPTH, DurabilityPolicy.VOLATILE)


def sensor(depth: int = 10) -> QoSProfile:
    """Poses and the clock as published by the simulated fleet: reliable, so the exact
    arrival at a task that the sim publishes between two samples is never skipped."""
    return _profile(depth, DurabilityPolicy.VOLATILE)


def sensor_reader(depth: int = 50) -> QoSProfile:
    """A pose reader: best effort, which matches both reliable publishers (the sim, AMCL)
    and the best-effort ones odometry drivers use."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)
