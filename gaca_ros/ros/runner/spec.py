"""What a fleet is made of: which processes, with which parameters and planned faults.

Plain data and pure functions (no rclpy, no subprocess): :func:`fleet_nodes` turns a robot
count, per-node parameters and a :class:`FaultPlan` into :class:`NodeSpec` s, which the
supervisor (:mod:`gaca_ros.ros.runner.supervise`) starts and the launch file
(:mod:`gaca_ros.ros.runner.launch_args`) maps onto launch actions, so both run the same fleet.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

from gaca_ros.ros.protocol import params


class FleetError(RuntimeError):
    """The fleet itself failed (a process died, bad input, a time limit), not a world."""


@dataclass(frozen=True)
class FaultPlan:
    """Process faults of a fleet run, by robot id (each such robot gets a process of its own).

    ``kill``: robot -> round; the robot's process SIGKILLs itself instead of publishing
    its state of that round of a world, so it is gone from that round on as in the
    simulator's ``Faults(kill=...)`` (a round, not a time, so the kill lands
    mid-allocation however fast the machine is). ``restart``: robot -> seconds; a fresh
    process for a killed robot starts that long after the death. ``late``: robot ->
    seconds; the robot's process starts that long after the coordinator sent the first world
    (which it does not wait for this robot to send), so the robot joins a world under way
    however long start-up took.
    """

    kill: Mapping[int, int] = field(default_factory=dict)
    restart: Mapping[int, float] = field(default_factory=dict)
    late: Mapping[int, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if any(r < 1 for r in self.kill.values()):
            raise ValueError("kill rounds count from 1")
        if any(t < 0 for t in (*self.restart.values(), *self.late.values())):
            raise ValueError("restart and late delays must not be negative")
        if not set(self.restart) <= set(self.kill):
            raise ValueError(f"restart of robot(s) {sorted(set(self.restart) - set(self.kill))}"
                             " that no kill stops")

    @property
    def robots(self) -> set[int]:
        return {*self.kill, *self.late}

    def check(self, robots: int) -> None:
        """Every robot named is one of the fleet's ``0..robots-1``."""
        outside = sorted(r for r in self.robots if not 0 <= r < robots)
        if outside:
            raise ValueError(f"fault plan names robot(s) {outside} outside 0..{robots - 1}")


def parse_fault(text: str, kind: type = float) -> tuple[int, Any]:
    """``ROBOT@VALUE`` (the CLI's ``--kill 2@5``) as ``(robot, value)``."""
    robot, sep, value = text.partition("@")
    try:
        if not sep:
            raise ValueError(text)
        return int(robot), kind(value)
    except ValueError:
        raise ValueError(f"expected ROBOT@{kind.__name__.upper()}, got {text!r}") from None


@dataclass(frozen=True)
class NodeSpec:
    """One process of the fleet: an executable of the package and its parameters;
    ``delay``: seconds after the fleet's work began it is started (a late robot, see
    :class:`~gaca_ros.ros.runner.supervise.Supervisor`); ``restart``:
    seconds after its planned kill a fresh process replaces it (None: it stays dead)."""

    executable: str
    label: str
    parameters: Mapping[str, Any]
    delay: float = 0.0
    restart: float | None = None

    @property
    def module(self) -> str:
        return f"gaca_ros.ros.nodes.{self.executable}"

    @property
    def is_robot(self) -> bool:
        """A robot process (the production ``robot`` or the ``fault_robot``)."""
        return self.executable in ("robot", "fault_robot")

    @property
    def planned_kill(self) -> bool:
        return self.parameters.get("kill_at_round", 0) > 0

    def replacement(self) -> NodeSpec:
        """The fresh process that replaces this one after its planned kill."""
        return NodeSpec(self.executable, f"{self.label}-restart",
                        {**self.parameters, "kill_at_round": 0})


def node_table(executable: str) -> tuple[params.Param, ...]:
    """The parameters ``executable`` declares."""
    return {"robot": params.ROBOT, "fault_robot": params.FAULT_ROBOT,
            "coordinator": params.COORDINATOR, "oracle": params.ORACLE_NODE}[executable]


def _fault_values(robot: Mapping[str, Any]) -> dict[str, Any]:
    """The fault injection parameters among ``robot`` that differ from their defaults."""
    defaults = params.defaults(params.FAULTS)
    return {k: v for k, v in robot.items() if k in defaults and v != defaults[k]}


def _merged(executable: str, values: Mapping[str, Any], keystore: str | None) -> dict[str, Any]:
    """``executable``'s parameters: its defaults, ``values`` and, where it declares one, the
    fleet's keystore."""
    table = node_table(executable)
    if keystore is not None and any(p.name == "keystore" for p in table):
        values = {**values, "keystore": keystore}
    return params.merged(table, values)


def fleet_nodes(*, robots: int, robots_per_process: int = 1,
                coordinator: Mapping[str, Any] | None = None,
                oracle: Mapping[str, Any] | None = None,
                robot: Mapping[str, Any] | None = None,
                faults: FaultPlan = FaultPlan(),
                keystore: str | None = None) -> list[NodeSpec]:
    """The processes of a fleet: the oracle (when ``oracle`` is not None), robots
    ``0..robots-1`` in groups of ``robots_per_process`` (a robot ``faults`` names in a
    process of its own, so its kill takes no other robot along), and the coordinator last.

    ``keystore`` (a directory, see :mod:`gaca_ros.wire.trust`) goes to every node that declares a
    ``keystore`` parameter, so the whole fleet signs and verifies with one roster.

    Parameters not given keep their node defaults; the coordinator is told how many world
    subscribers to wait for (late robots are not among them). Robots are the production
    ``robot`` executable unless they inject faults (a fault parameter in ``robot``, a kill
    in ``faults``) or the coordinator's worlds ask for simulated loss: those are
    ``fault_robot`` processes.
    """
    if robots < 1 or robots_per_process < 1:
        raise ValueError("robots and robots_per_process must be at least 1")
    faults.check(robots)
    specs = []
    if oracle is not None:
        specs.append(NodeSpec("oracle", "oracle", _merged("oracle", oracle, keystore)))
    injected = _fault_values(robot or {})
    plain = {k: v for k, v in (robot or {}).items() if k not in params.defaults(params.FAULTS)}
    every_faulty = bool(injected) or float((coordinator or {}).get("loss", 0.0)) > 0.0
    healthy = [i for i in range(robots) if i not in faults.robots]
    groups = [healthy[k:k + robots_per_process]
              for k in range(0, len(healthy), robots_per_process)]
    for ids in sorted([*groups, *([i] for i in faults.robots)]):
        # a robot alone in its process is the one a fault plan can name (-1: several robots)
        alone = ids[0] if len(ids) == 1 else -1
        values = {**plain, "robot_ids": ids, "fleet_size": robots}
        if every_faulty or alone in faults.kill:
            executable = "fault_robot"
            values.update(injected, kill_at_round=faults.kill.get(alone, 0))
        else:
            executable = "robot"
        label = f"robot_{ids[0]}" if alone >= 0 else f"robots_{ids[0]}-{ids[-1]}"
        specs.append(NodeSpec(executable, label, _merged(executable, values, keystore),
                              delay=faults.late.get(alone, 0.0),
                              restart=faults.restart.get(alone)))
    values = {"expected_nodes": robots - len(faults.late) + (oracle is not None),
              "use_oracle": oracle is not None, **(coordinator or {})}
    specs.append(NodeSpec("coordinator", "coordinator", _merged("coordinator", values, keystore)))
    return specs
