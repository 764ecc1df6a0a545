"""The arguments of ``launch/fleet.launch.py`` and the fleet they describe.

Launch substitutions hand every value over as text; this module declares the arguments
(defaults and descriptions from the parameter tables) and turns their text back into the
typed :func:`~gaca_ros.ros.runner.spec.fleet_nodes` description, tested without launch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from gaca_ros.ros.runner.spec import NodeSpec, fleet_nodes, node_table
from gaca_ros.ros.protocol.params import Param

@dataclass(frozen=True)
class LaunchArgument:
    name: str
    default: str
    description: str
    node: str | None  # the node whose parameter it sets; None: a fleet-level argument


def _param(node: str, name: str) -> Param:
    """A parameter of ``node``; a robot's include the fault ones (a robot that injects
    faults is started as ``fault_robot``, see :func:`fleet_nodes`)."""
    return next(p for p in node_table("fault_robot" if node == "robot" else node)
                if p.name == name)


def _launch_argument(node: str, name: str) -> LaunchArgument:
    param = _param(node, name)
    return LaunchArgument(name, _to_text(param.default), param.description, node)


def _to_text(value: Any) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, list):
        return ",".join(map(str, value))
    return str(value)


def launch_arguments() -> list[LaunchArgument]:
    """The arguments of ``launch/fleet.launch.py``, defaults from the parameter tables."""
    return [
        LaunchArgument("robots", "5", "Robots to start (ids 0..robots-1).", None),
        LaunchArgument("robots_per_process", "1", "Robots sharing one process.", None),
        LaunchArgument("oracle", "true", "Start the MILP oracle.", None),
        *(_launch_argument("coordinator", name) for name in (
            "worlds_file", "protocol", "per_size", "per_cell", "sizes", "world_seed",
            "algorithms", "topology", "loss", "seed", "out", "world_timeout")),
        *(_launch_argument("oracle", name) for name in ("solver", "time_limit", "log_path")),
        *(_launch_argument("robot", name) for name in (
            "round_timeout", "dropout_timeout", "resend_period", "inject_loss")),
    ]


def _from_text(text: str, default: Any) -> Any:
    """A launch argument's text as the type of the parameter's default."""
    if isinstance(default, bool):
        if text.lower() not in ("true", "false"):
            raise ValueError(f"expected true or false, got {text!r}")
        return text.lower() == "true"
    if isinstance(default, int):
        return int(text)
    if isinstance(default, float):
        return float(text)
    if isinstance(default, list):
        return [int(v) for v in text.split(",") if v.strip()]
    return text


def nodes_from_launch_arguments(values: Mapping[str, str]) -> list[NodeSpec]:
    """The fleet of ``launch/fleet.launch.py``: :func:`launch_arguments` values (text, as
    launch substitutions give them) turned into :func:`fleet_nodes`."""
    by_node: dict[str, dict[str, Any]] = {"coordinator": {}, "oracle": {}, "robot": {}}
    fleet: dict[str, Any] = {}
    for arg in launch_arguments():
        text = values.get(arg.name, arg.default)
        try:
            if arg.node is None:
                fleet[arg.name] = _from_text(text, True if arg.name == "oracle" else 0)
            else:
                by_node[arg.node][arg.name] = _from_text(text, _param(arg.node, arg.name).default)
        except ValueError as exc:
            raise ValueError(f"launch argument {arg.name}: {exc}") from None
    return fleet_nodes(robots=fleet["robots"], robots_per_process=fleet["robots_per_process"],
                       coordinator=by_node["coordinator"],
                       oracle=by_node["oracle"] if fleet["oracle"] else None,
                       robot=by_node["robot"])
