"""Faults of the in-process online network: partitions, loss and delay between robots.

The online simulator delivers every state to every live robot at once unless it is given a
:class:`Network`; with one, each (sender, receiver) link can be cut for a while, one way or
both ways, for a single robot or a group (:class:`Cut`), and every message can be lost or
delayed at random (seeded, so a run is reproducible). What the delivery semantics promise
under these faults is in docs/delivery.md and tested in test/test_delivery.py.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

#: How a cut isolates its robots: ``both`` ways, ``out`` (the rest does not hear them:
#: they talk but are not heard) or ``in`` (they hear nobody else; they are heard).
DIRECTIONS = ("both", "out", "in")


@dataclass(frozen=True)
class Cut:
    """Between ``start`` and ``end``, the links between ``robots`` and the others fail in
    ``direction``; links inside the group still work."""

    start: float
    end: float
    robots: frozenset[int]
    direction: str = "both"

    def __post_init__(self) -> None:
        if self.direction not in DIRECTIONS:
            raise ValueError(f"direction must be one of {DIRECTIONS}, got {self.direction!r}")
        if not (0 <= self.start <= self.end and math.isfinite(self.start)):
            raise ValueError(f"start, end: expected 0 <= start <= end, got {self.start}, "
                             f"{self.end}")
        if not self.robots:
            raise ValueError("robots: a cut needs at least one robot")

    def blocks(self, sender: int, receiver: int, now: float) -> bool:
        if not self.start <= now < self.end:
            return False
        inside, outside = sender in self.robots, receiver in self.robots
        if inside == outside:
            return False
        return self.direction == "both" or (self.direction == "out") == inside


@dataclass
class Network:
    """Link faults of one run: ``cuts``, and until ``calm`` each message lost with
    probability ``loss`` and delayed by up to ``delay`` seconds (uniform)."""

    cuts: tuple[Cut, ...] = ()
    loss: float = 0.0
    delay: float = 0.0
    calm: float = math.inf
    seed: int = 0
    _rng: random.Random = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss < 1.0:
            raise ValueError(f"loss must be in [0, 1), got {self.loss!r}")
        if not (self.delay >= 0.0 and math.isfinite(self.delay)):
            raise ValueError(f"delay must be a finite non-negative number, got {self.delay!r}")
        self._rng = random.Random(self.seed)

    def fate(self, sender: int, receiver: int, now: float) -> float | None:
        """Seconds until the message arrives, or None if it is lost."""
        if any(cut.blocks(sender, receiver, now) for cut in self.cuts):
            return None
        if now >= self.calm:
            return 0.0
        if self.loss and self._rng.random() < self.loss:
            return None
        return self._rng.uniform(0.0, self.delay) if self.delay else 0.0

    @property
    def healed(self) -> float:
        """When the last fault ends."""
        ends = [cut.end for cut in self.cuts]
        if self.loss or self.delay:
            ends.append(self.calm)
        return max(ends, default=0.0)
