"""Every node parameter with its default and description, declared from one table.

The tables are plain data (no rclpy import), so the fleet can write parameter files and the
tests can compare ``config/*.yaml`` against the very defaults the nodes declare.
"""

from __future__ import annotations

import array
from dataclasses import dataclass
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any, Mapping, Sequence

from gaca_ros.codec import DEFAULT_MAX_BYTES
from gaca_ros.core.world import DEFAULT_MAX_AGENTS, DEFAULT_MAX_TASKS
from gaca_ros.ros.rounds import RoundTiming

if TYPE_CHECKING:
    from rclpy.node import Node


@dataclass(frozen=True)
class Param:
    """One parameter. ``default`` fixes its type; an empty-list default needs ``array_of``
    because ROS cannot infer an array type from ``[]``."""

    name: str
    default: Any
    description: str
    array_of: type | None = None


_TIMING = RoundTiming()
_LIMITS = (
    Param("max_agents", DEFAULT_MAX_AGENTS, "Largest world accepted (agents)."),
    Param("max_tasks", DEFAULT_MAX_TASKS, "Largest world accepted (tasks)."),
    Param("max_message_bytes", DEFAULT_MAX_BYTES, "Largest message accepted (bytes)."),
)

ROBOT: tuple[Param, ...] = (
    Param("robot_id", 0, "Agent index this robot plays in every world; a robot whose id is "
          "not an agent of the world stays idle."),
    Param("robot_ids", [], "Run one robot per id in this process (one executor) instead of "
          "robot_id alone; for large fleets on one machine.", array_of=int),
    Param("fleet_size", 20, "Robots expected on the state topic; sizes its QoS history."),
    Param("round_timeout", _TIMING.round_timeout, "Seconds a round waits for its neighbours' "
          "states before it proceeds with those it has (logged and counted)."),
    Param("dropout_timeout", _TIMING.dropout_timeout, "Seconds of silence after which a "
          "neighbour is reported lost and no longer waited for (until heard again)."),
    Param("resend_period", _TIMING.resend_period, "Seconds without progress after which the "
          "current and previous state are published again."),
    Param("inject_loss", 0.0, "Probability of dropping each received state on purpose, to "
          "exercise the resends (fault injection; 0 disables)."),
    Param("inject_delay", 0.0, "Probability of holding each received state back for "
          "inject_delay_seconds, so it arrives late and out of order (fault injection)."),
    Param("inject_delay_seconds", 0.5, "How long inject_delay holds a state back."),
    Param("inject_seed", 0, "Seed of inject_loss and inject_delay (with the robot id)."),
    Param("kill_at_round", 0, "Fault injection: SIGKILL this robot's whole process instead "
          "of publishing its state of round N of a world, as a crash would (0 disables)."),
    *_LIMITS,
)

COORDINATOR: tuple[Param, ...] = (
    Param("worlds_file", "", "World file (JSON object or list); empty: generate worlds with "
          "the paper's protocol below."),
    Param("protocol", "paper", "Generated worlds: 'paper' (per_size worlds per swarm size "
          "in sizes) or 'variety' (agents 5-20 x tasks 10-50 x per_cell)."),
    Param("per_size", 2, "Worlds per swarm size for protocol 'paper'."),
    Param("per_cell", 1, "Worlds per (agents, tasks) cell for protocol 'variety'."),
    Param("sizes", [5, 10, 15, 20], "Swarm sizes for protocol 'paper'."),
    Param("world_seed", 0, "Seed of the generated worlds."),
    Param("algorithms", "gaca", "Comma-separated record labels (gaca, gaca+refine, "
          "cbba-minsum, cbba-discounted, milp); the oracle answers every world."),
    Param("topology", "full", "Communication graph of worlds without 'comm' (full, line, "
          "ring, star, range:R)."),
    Param("loss", 0.0, "Simulated per-message loss in [0, 1), drawn as the in-process "
          "simulator draws it."),
    Param("seed", 0, "Seed of the simulated loss."),
    Param("max_rounds", 0, "Round cap per world; 0: the simulator's default cap."),
    Param("out", "results_ros.jsonl", "Records file (JSONL, appended; a CSV beside it)."),
    Param("use_oracle", True, "Wait for the oracle's optimum of every world."),
    Param("expected_nodes", 0, "World-topic subscribers (robots plus oracle) to wait for "
          "before the first world; 0: the largest world's agents (plus the oracle)."),
    Param("startup_timeout", 60.0, "Seconds to wait for expected_nodes before starting."),
    Param("world_timeout", 60.0, "Seconds to wait for every robot's result of one world."),
    Param("oracle_timeout", 300.0, "Seconds without any oracle answer after which the "
          "remaining worlds are recorded without an optimum."),
    Param("summary_path", "", "Also write the final summary as JSON to this file."),
    Param("run_id", "", "Prefix of the world ids; empty: a random one."),
    *_LIMITS,
)

ORACLE: tuple[Param, ...] = (
    Param("solver", "cbc", "MILP solver: cbc (bundled with PuLP) or highs."),
    Param("time_limit", 60.0, "MILP time limit per world (seconds)."),
    Param("log_path", "oracle.jsonl", "JSONL file every answer is appended to; empty: none."),
    Param("nice", 10, "Niceness added to the oracle process, so solving yields the CPU to "
          "the robots (0: unchanged)."),
    *_LIMITS,
)


def defaults(table: Sequence[Param]) -> dict[str, Any]:
    """Name -> default of a table (a copy, safe to modify)."""
    return {p.name: list(p.default) if isinstance(p.default, list) else p.default
            for p in table}


def merged(table: Sequence[Param], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """The table's defaults with ``overrides``, each of its parameter's type (ROS refuses
    an integer for a double parameter); an unknown name or a wrong type is an error."""
    by_name = {p.name: p for p in table}
    unknown = set(overrides) - set(by_name)
    if unknown:
        raise ValueError(f"unknown parameter(s): {', '.join(sorted(unknown))}")
    out = defaults(table)
    for name, value in overrides.items():
        default = by_name[name].default
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        elif isinstance(default, list):
            value = list(value)
        elif type(value) is not type(default):
            raise ValueError(f"parameter {name}: expected {type(default).__name__}, got "
                             f"{value!r}")
        out[name] = value
    return out


def declare(node: Node, table: Sequence[Param]) -> SimpleNamespace:
    """Declare every parameter of ``table`` on ``node``; their values as attributes."""
    from rcl_interfaces.msg import ParameterDescriptor
    from rclpy.parameter import Parameter

    values = {}
    for p in table:
        descriptor = ParameterDescriptor(description=p.description)
        if isinstance(p.default, list) and not p.default:
            node.declare_parameter(p.name, Parameter.Type.INTEGER_ARRAY
                                   if p.array_of is int else Parameter.Type.STRING_ARRAY,
                                   descriptor)
            value = node.get_parameter_or(p.name, Parameter(p.name, value=[])).value
        else:
            value = node.declare_parameter(p.name, p.default, descriptor).value
        # rclpy hands arrays back as array.array or tuples; callers want plain lists
        values[p.name] = list(value) if isinstance(value, (list, tuple, array.array)) \
            else value
    return SimpleNamespace(**values)
