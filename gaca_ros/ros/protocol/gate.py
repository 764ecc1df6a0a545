"""Synchronous allocation rounds over an asynchronous bus (pure, no rclpy).

In the in-process simulator every robot ticks, then every robot receives every state of
that round. Over ROS states arrive one by one, so :class:`RoundGate` restores the rounds
where they matter, inside an epoch's allocation: the allocator's step-k states of the
whole roster are handed over together, a faster peer's step-k+1 state is held back until
this robot has itself moved to step k+1, and the next tick comes as soon as the round is
complete. A peer is waited for only while it is heard (it may be slow, or waiting for
someone else itself); one silent for ``round_timeout`` is not waited for, and a peer that
moved to another epoch ends the wait at once (its state is delivered, and the robot
adopts that epoch). Outside allocation states are delivered as they come: knowledge,
proposals and epoch reports are merges that do not depend on batching. This is what makes
a static scenario over ROS allocate exactly as ``gaca online`` does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from gaca_ros.core.online.robot import OnlineRobot, RobotState


@dataclass
class RoundGate:
    """Holds received states of one robot until its round may consume them."""

    round_timeout: float
    inbox: list[RobotState] = field(default_factory=list)
    step: int | None = None  # allocator step of the last state sent, None outside allocation
    sent_at: float = -math.inf
    #: sender -> (epoch key, highest allocator step, epoch it drives) of what it sent; a
    #: state counts for a round also when it was delivered early (before this robot's
    #: own step, the online robot keeps it for that step)
    seen: dict[int, tuple[Any, int, Any]] = field(default_factory=dict)
    heard: dict[int, float] = field(default_factory=dict)  # sender -> when last heard

    def offer(self, state: RobotState, now: float) -> None:
        self.inbox.append(state)
        key = state.epoch.key if state.epoch is not None else None
        before = self.seen.get(state.sender)
        step = state.alloc.step if state.alloc is not None else -1
        if before is not None and before[0] == key:
            step = max(step, before[1])
        self.seen[state.sender] = (key, step, state.effective)
        self.heard[state.sender] = now

    def sent(self, state: RobotState, now: float) -> None:
        """Note the state just published (its allocator step decides what is held)."""
        self.step = state.alloc.step if state.alloc is not None else None
        self.sent_at = now

    def _ours(self, robot: OnlineRobot, state: RobotState) -> bool:
        return robot.spec is not None and state.epoch is not None \
            and state.epoch.key == robot.spec.key

    def allocating(self, robot: OnlineRobot) -> bool:
        return robot.phase == "alloc" and self.step is not None

    def complete(self, robot: OnlineRobot, now: float) -> bool:
        """Inside allocation: every other roster member still heard has sent its state of
        this step (or finished the epoch), or one has moved to another epoch. Outside:
        always."""
        if not self.allocating(robot):
            return True
        assert robot.spec is not None and self.step is not None
        key = robot.spec.key
        if any(s.epoch is not None and s.epoch.key != key for s in self.inbox):
            return True  # news of another epoch: deliver it, the robot decides
        for peer in robot.spec.roster:
            if peer == robot.robot_id:
                continue
            epoch, step, effective = self.seen.get(peer, (None, -1, None))
            if effective == key or (epoch == key and step >= self.step):
                continue
            if now - max(self.heard.get(peer, -math.inf), self.sent_at) < self.round_timeout:
                return False
        return True

    def take(self, robot: OnlineRobot) -> list[RobotState]:
        """The states to deliver now; states of a later allocation step stay held."""
        if not self.allocating(robot):
            everything, self.inbox = self.inbox, []
            return everything
        out: list[RobotState] = []
        held: list[RobotState] = []
        for state in self.inbox:
            later = self._ours(robot, state) and state.alloc is not None \
                and self.step is not None and state.alloc.step > self.step
            (held if later else out).append(state)
        self.inbox = held
        return out
