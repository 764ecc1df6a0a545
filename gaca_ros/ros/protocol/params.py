"""Every node parameter: values from ``config/*.yaml``, descriptions and ranges from here.

One parameter source. The YAML files shipped in the package share (or a checkout's
``config/``) are ROS parameter files that launch files hand to the nodes, and the very
defaults every node declares: this module reads them at import, and a name in a file with
no entry here, or an entry with no value there, is an error. What a value means, its
range and whether it is read-only live in the tables below. Every parameter is read once
when its node starts (timers, QoS, limits and the campaign are built from it), so every
one is declared ``read_only``: ``ros2 param set`` is refused instead of changing a value
the node would ignore. A value outside its range is refused, at start-up or later.

The tables are plain data (no rclpy import), so the fleet can write parameter files and
tests can check the declarations without ROS.
"""

from __future__ import annotations

import array
import sys
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import yaml

from gaca_ros.share import share_dir

if TYPE_CHECKING:
    from rclpy.node import Node

#: Upper bound of integer parameters without a natural one (ROS integers are 64-bit).
INT_MAX = 2**63 - 1
#: Upper bound of float parameters without a natural one.
FLOAT_MAX = sys.float_info.max


@dataclass(frozen=True)
class Param:
    """One parameter. ``default`` (from the YAML) fixes its type; an empty-list default
    needs ``array_of`` because ROS cannot infer an array type from ``[]``. ``range``:
    inclusive bounds of a number. ``read_only``: a change at run time is refused."""

    name: str
    default: Any
    description: str
    array_of: type | None = None
    range: tuple[float, float] | None = None
    read_only: bool = True


@dataclass(frozen=True)
class _Doc:
    """A table entry before its default is read from the YAML."""

    description: str
    range: tuple[float, float] | None = None
    array_of: type | None = None


def config_dir() -> Path:
    """The directory of the node parameter files (checkout ``config/`` or installed share)."""
    return share_dir("config", "robot.yaml")


def config_file(name: str) -> Path:
    """``config/<name>.yaml`` (``robot``, ``fault_robot``, ``coordinator``, ``oracle``)."""
    return config_dir() / f"{name}.yaml"


def config_files(executable: str) -> list[Path]:
    """The parameter files of an executable of the package, in the order to apply them."""
    names = {"robot": ["robot"], "fault_robot": ["robot", "fault_robot"],
             "coordinator": ["coordinator"], "oracle": ["oracle"]}[executable]
    return [config_file(name) for name in names]


def _table(name: str, docs: Mapping[str, _Doc]) -> tuple[Param, ...]:
    """The parameters of ``docs`` with their defaults from ``config/<name>.yaml``."""
    path = config_file(name)
    (section,) = yaml.safe_load(path.read_text(encoding="utf-8")).values()
    values = section["ros__parameters"]
    if set(values) != set(docs):
        raise RuntimeError(f"{path}: parameters {sorted(set(values) ^ set(docs))} are in only "
                           "one of the file and gaca_ros.ros.protocol.params")
    out = []
    for key, doc in docs.items():
        value = values[key]
        if doc.range is not None and isinstance(doc.range[0], float) and \
                isinstance(value, int) and not isinstance(value, bool):
            value = float(value)  # "3" for a seconds parameter is still a double
        out.append(Param(key, value, doc.description, doc.array_of, doc.range))
    return tuple(out)


_POSITIVE_SECONDS = (1e-3, FLOAT_MAX)
_PROBABILITY = (0.0, 1.0)
_LIMITS = {
    "max_agents": _Doc("Largest world accepted (agents).", (1, INT_MAX)),
    "max_tasks": _Doc("Largest world accepted (tasks).", (1, INT_MAX)),
    "max_message_bytes": _Doc("Largest message accepted (bytes).", (1, INT_MAX)),
}

ROBOT: tuple[Param, ...] = _table("robot", {
    "robot_id": _Doc("Agent index this robot plays in every world; a robot whose id is not "
                     "an agent of the world stays idle.", (0, INT_MAX)),
    "robot_ids": _Doc("Run one robot per id in this process (one executor) instead of "
                      "robot_id alone; for large fleets on one machine.", array_of=int),
    "fleet_size": _Doc("Robots expected on the state topic; sizes its QoS history.",
                       (1, INT_MAX)),
    "round_timeout": _Doc("Seconds a round waits for its neighbours' states before it "
                          "proceeds with those it has (logged and counted).", _POSITIVE_SECONDS),
    "dropout_timeout": _Doc("Seconds of silence after which a neighbour is reported lost "
                            "and no longer waited for (until heard again).", _POSITIVE_SECONDS),
    "resend_period": _Doc("Seconds without any new state after which the current state "
                          "(and the previous one, when a neighbour waited for is behind) "
                          "is published again; waits double while resends bring nothing "
                          "new, up to two periods.", _POSITIVE_SECONDS),
    "max_agents": _Doc("Largest world allocated (agents); a larger one is refused at once "
                       "with the reason in the result.", (1, INT_MAX)),
    "max_tasks": _Doc("Largest world allocated (tasks); a larger one is refused at once "
                      "with the reason in the result. Set from scripts/bench_limits.py.",
                      (1, INT_MAX)),
    "max_tasks_per_agent": _Doc("Largest tasks-per-agent ratio allocated; a world above it "
                                "is refused at once with the reason in the result.",
                                (1, INT_MAX)),
    "max_message_bytes": _LIMITS["max_message_bytes"],
    "keystore": _Doc("Keystore directory (gaca keystore create): seal every publication as "
                     "robot/<id> (states with a MAC per receiving robot, results signed) and "
                     "drop unsealed or mis-sealed states and worlds as 'unauthenticated'. "
                     "Empty: $GACA_KEYSTORE, else signing is off."),
})

#: What the ``fault_robot`` executable declares on top of :data:`ROBOT`.
FAULTS: tuple[Param, ...] = _table("fault_robot", {
    "inject_loss": _Doc("Probability in [0, 1) of dropping each received state on purpose, "
                        "to exercise the resends (0 disables).", _PROBABILITY),
    "inject_delay": _Doc("Probability in [0, 1) of holding each received state back for "
                         "inject_delay_seconds, so it arrives late and out of order.",
                         _PROBABILITY),
    "inject_delay_seconds": _Doc("How long inject_delay holds a state back.",
                                 (0.0, FLOAT_MAX)),
    "inject_seed": _Doc("Seed of inject_loss and inject_delay (with the robot id).",
                        (0, INT_MAX)),
    "kill_at_round": _Doc("SIGKILL this robot's whole process instead of publishing its "
                          "state of round N of a world, as a crash would (0 disables).",
                          (0, INT_MAX)),
})
FAULT_ROBOT: tuple[Param, ...] = ROBOT + FAULTS

COORDINATOR: tuple[Param, ...] = _table("coordinator", {
    "worlds_file": _Doc("World file (JSON object or list); empty: generate worlds with the "
                        "paper's protocol below."),
    "protocol": _Doc("Generated worlds: 'paper' (per_size worlds per swarm size in sizes) "
                     "or 'variety' (agents 5-20 x tasks 10-50 x per_cell)."),
    "per_size": _Doc("Worlds per swarm size for protocol 'paper'.", (1, INT_MAX)),
    "per_cell": _Doc("Worlds per (agents, tasks) cell for protocol 'variety'.", (1, INT_MAX)),
    "sizes": _Doc("Swarm sizes for protocol 'paper'.", array_of=int),
    "world_seed": _Doc("Seed of the generated worlds.", (0, INT_MAX)),
    "algorithms": _Doc("Comma-separated record labels (gaca, gaca+refine, cbba-minsum, "
                       "cbba-discounted, milp); the oracle answers every world."),
    "topology": _Doc("Communication graph of worlds without 'comm' (full, line, ring, star, "
                     "range:R)."),
    "loss": _Doc("Simulated per-message loss in [0, 1), drawn as the in-process simulator "
                 "draws it (robots must be fault_robot executables).", _PROBABILITY),
    "seed": _Doc("Seed of the simulated loss.", (0, INT_MAX)),
    "max_rounds": _Doc("Round cap per world; 0: the simulator's default cap.", (0, INT_MAX)),
    "out": _Doc("Records file (JSONL, appended; a CSV beside it)."),
    "use_oracle": _Doc("Wait for the oracle's optimum of every world."),
    "expected_nodes": _Doc("Nodes to see on the graph before the first world, by name: "
                           "robot_0..robot_<n-1> plus the oracle node gaca_oracle (when "
                           "use_oracle); 0: the largest world's agents (plus the oracle).",
                           (0, INT_MAX)),
    "startup_timeout": _Doc("Seconds to wait for expected_nodes before starting; a late "
                            "oracle still gets every world without an optimum.",
                            (0.0, FLOAT_MAX)),
    "world_timeout": _Doc("Seconds to wait for every robot's result of one world.",
                          _POSITIVE_SECONDS),
    "oracle_timeout": _Doc("Seconds without any oracle answer after which the remaining "
                           "worlds are recorded without an optimum.", (0.0, FLOAT_MAX)),
    "summary_path": _Doc("Also write the final summary as JSON to this file."),
    "started_path": _Doc("Write the wall time the first world is sent to this file (a "
                         "scripted run starts its late robots from then); empty: none."),
    "run_id": _Doc("Prefix of the world ids; empty: a random one. Give each coordinator "
                   "process its own: a robot takes a world id it has seen for a "
                   "re-delivery."),
    "keystore": _Doc("Keystore directory (gaca keystore create): sign worlds and oracle "
                     "requests as coordinator; drop results not signed by robot/<robot> and "
                     "answers not signed by oracle as 'unauthenticated'. Empty: "
                     "$GACA_KEYSTORE, else signing is off."),
    **_LIMITS,
})

#: The parameters of the MILP oracle node.
ORACLE_NODE: tuple[Param, ...] = _table("oracle", {
    "solver": _Doc("MILP solver: cbc (bundled with PuLP) or highs."),
    "time_limit": _Doc("MILP time limit per world (seconds).", _POSITIVE_SECONDS),
    "log_path": _Doc("JSONL file every answer is appended to; empty: none."),
    "nice": _Doc("Niceness added to the oracle process, so solving yields the CPU to the "
                 "robots (0: unchanged).", (0, 19)),
    "answer_memory": _Doc("Answers remembered by world content, so a world asked for again "
                          "(another campaign, another algorithm) is answered without "
                          "solving it again.", (1, INT_MAX)),
    "keystore": _Doc("Keystore directory (gaca keystore create): sign answers as oracle; "
                     "drop requests not signed by the coordinator as 'unauthenticated'. "
                     "Empty: $GACA_KEYSTORE, else signing is off."),
    **_LIMITS,
})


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
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    from rclpy.parameter import Parameter

    values = {}
    for p in table:
        descriptor = ParameterDescriptor(description=p.description, read_only=p.read_only)
        if p.range is not None and isinstance(p.default, float):
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(p.range[0]), to_value=float(p.range[1]), step=0.0)]
        elif p.range is not None:
            descriptor.integer_range = [IntegerRange(
                from_value=int(p.range[0]), to_value=int(p.range[1]), step=1)]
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
