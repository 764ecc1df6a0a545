"""How large a world a robot takes on: refused at once with a reason, never half-run.

A world the codec accepts can still be far beyond what a robot allocates within a world
timeout (measured: 5 robots x 3000 tasks ran 260 GACA rounds and 1.6 GB in one robot). A
robot checks the world against its ``max_agents``, ``max_tasks`` and
``max_tasks_per_agent`` parameters before it builds an allocator; above any of them it
publishes a result that says why, so the coordinator records the refusal at once instead
of waiting out its world timeout. The defaults in ``config/robot.yaml`` come from
``scripts/bench_limits.py`` (allocation time and peak memory against world size).

Pure Python, so the rule is tested without ROS.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class WorkLimits:
    """The largest world a robot allocates."""

    max_agents: int
    max_tasks: int
    max_tasks_per_agent: int

    @classmethod
    def of(cls, parameters: Any) -> WorkLimits:
        """From a node's parameters (attributes of the same names)."""
        return cls(parameters.max_agents, parameters.max_tasks, parameters.max_tasks_per_agent)

    def refusal(self, n_agents: int, n_tasks: int) -> str | None:
        """Why an ``n_agents`` x ``n_tasks`` world is refused, or None when it is taken."""
        if n_agents > self.max_agents:
            return f"refused: {n_agents} agents > limit {self.max_agents}"
        if n_tasks > self.max_tasks:
            return f"refused: {n_tasks} tasks > limit {self.max_tasks}"
        if n_tasks > self.max_tasks_per_agent * n_agents:
            return (f"refused: {n_tasks} tasks for {n_agents} agents > limit "
                    f"{self.max_tasks_per_agent} per agent")
        return None
