"""Fault injection for test and experiment fleets: what a faulty robot does to its traffic.

A production robot (``robot``) has none of this. The ``fault_robot`` executable
(:mod:`gaca_ros.ros.nodes.fault_robot`) runs every received state through
:meth:`FaultInjector.receive` and every state it is about to publish through
:meth:`FaultInjector.publishing`, and it draws the simulator's loss that a world message
asks for (``loss``/``seed``), so a lossy ROS run drops the very messages the in-process
simulator drops. Pure Python, so the hooks are tested without ROS.

More (design notes, measurements): docs/modules.md, ``gaca_ros.ros.protocol.faults``.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Callable

import numpy as np


@dataclass(frozen=True)
class FaultSettings:
    """The fault parameters of one robot (see the module docstring); zero disables each."""

    loss: float = 0.0
    delay: float = 0.0
    delay_seconds: float = 0.5
    seed: int = 0
    kill_at_round: int = 0

    def __post_init__(self) -> None:
        for name in ("loss", "delay"):
            value = getattr(self, name)
            if not 0.0 <= value < 1.0:
                raise ValueError(f"{name} must be in [0, 1), got {value!r}")
        if self.delay_seconds < 0.0 or self.kill_at_round < 0:
            raise ValueError("delay_seconds and kill_at_round must not be negative")


class FaultInjector:
    """Receive and publish hooks of one faulty robot.

    Draws come from one generator seeded with ``(seed, robot_id)``: a loss draw per
    received state when ``loss`` is on, then a delay draw when ``delay`` is on, so a run
    is repeatable robot by robot.
    """

    def __init__(self, settings: FaultSettings, robot_id: int, *,
                 kill: Callable[[], None]) -> None:
        self.settings = settings
        self._rng = np.random.default_rng([settings.seed, robot_id])
        self._kill = kill
        #: States held back by ``delay``: (due time, text), in arrival order.
        self._held: deque[tuple[float, str]] = deque()

    def receive(self, text: str, now: float) -> str:
        """What happens to a received state: ``take`` (now), ``drop`` or ``hold`` (it comes
        back from :meth:`due` once its delay is over)."""
        s = self.settings
        if s.loss > 0.0 and self._rng.random() < s.loss:
            return "drop"
        if s.delay > 0.0 and self._rng.random() < s.delay:
            self._held.append((now + s.delay_seconds, text))
            return "hold"
        return "take"

    def due(self, now: float) -> list[str]:
        """Held-back states whose delay is over, in arrival order."""
        out = []
        while self._held and self._held[0][0] <= now:
            out.append(self._held.popleft()[1])
        return out

    def publishing(self, round_: int) -> None:
        """Called before a state of round ``round_`` is published: the planned crash."""
        if 0 < self.settings.kill_at_round <= round_:
            self._kill()
