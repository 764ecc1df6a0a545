"""Online scenarios: robots, tasks with release times, kills and joins (the file contract).

A scenario file is one JSON object::

    {"name": "s1", "speed": 1.0,
     "robots": [{"id": 0, "start": [x, y]}, ...],
     "tasks":  [{"id": "t0", "position": [x, y], "release": 0.0}, ...],
     "events": [{"time": 40.0, "kill": 3},
                {"time": 60.0, "join": {"id": 6, "start": [x, y]}}]}

``name``, ``speed`` (default 1), ``events`` and ``map`` / ``inflation_radius`` (docs/maps.md)
are optional, unknown keys ignored. A static world file is accepted too: robot ``i`` starts at
``agents[i]``, task ``t<j>`` is ``tasks[j]`` released at 0, no events. Validation is strict and
every refusal names the scenario and the field: the simulator, fleet mode and the feeder all
trust a :class:`Scenario` once it exists.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from gaca_ros.core.world import MapSource, WorldError, world_from_dict

Point = tuple[float, float]


class ScenarioError(WorldError):
    """A scenario description is malformed; the message names the scenario and the field."""


@dataclass(frozen=True)
class Task:
    """A task: a stable id (unique in its scenario), a position and the time it is known."""

    id: str
    position: Point
    release: float = 0.0


@dataclass(frozen=True)
class Kill:
    """Robot ``robot`` stops for good at ``time`` (neither drives nor talks)."""

    time: float
    robot: int


@dataclass(frozen=True)
class Join:
    """A new robot ``robot`` appears at ``start`` at ``time`` and offers to work."""

    time: float
    robot: int
    start: Point


@dataclass(frozen=True)
class Scenario:
    """One online problem; build through :func:`scenario_from_dict` so invariants hold."""

    name: str
    speed: float
    robots: tuple[tuple[int, Point], ...]
    tasks: tuple[Task, ...]
    kills: tuple[Kill, ...] = ()
    joins: tuple[Join, ...] = ()
    side: float | None = None
    _extra: dict[str, Any] = field(default_factory=dict, repr=False)
    map: MapSource | None = None

    @property
    def task_by_id(self) -> dict[str, Task]:
        return {t.id: t for t in self.tasks}

    def cost_model(self) -> Any:
        """Distances, paths and drives: the map's grid (shared per map and radius), else
        straight lines."""
        from gaca_ros.core.maps import EuclideanCosts, map_cost_model

        if self.map is None:
            return EuclideanCosts()
        return map_cost_model(self.map.file, self.map.inflation_radius)

    def to_dict(self, *, map_base: str | Path | None = None) -> dict[str, Any]:
        """The JSON form; round-trips through :func:`scenario_from_dict`. A map is named by
        its absolute path, or relative to ``map_base`` (the folder the JSON goes to)."""
        events: list[dict[str, Any]] = [{"time": k.time, "kill": k.robot} for k in self.kills]
        events += [{"time": j.time, "join": {"id": j.robot, "start": list(j.start)}}
                   for j in self.joins]
        events.sort(key=lambda e: e["time"])
        out: dict[str, Any] = dict(self._extra)
        out.update({"name": self.name, "speed": self.speed,
                    "robots": [{"id": i, "start": list(p)} for i, p in self.robots],
                    "tasks": [{"id": t.id, "position": list(t.position), "release": t.release}
                              for t in self.tasks],
                    "events": events})
        if self.side is not None:
            out["side"] = self.side
        if self.map is not None:
            out["map"] = (self.map.file if map_base is None
                          else os.path.relpath(self.map.file, Path(map_base).resolve()))
            if self.map.inflation_radius:
                out["inflation_radius"] = self.map.inflation_radius
        return out


def _number(value: Any, where: str, name: str, *, minimum: float | None = None,
            positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{where}: field '{name}' is not numeric")
    if not math.isfinite(value):
        raise ScenarioError(f"{where}: field '{name}' is not finite")
    if positive and value <= 0:
        raise ScenarioError(f"{where}: field '{name}' must be positive")
    if minimum is not None and value < minimum:
        raise ScenarioError(f"{where}: field '{name}' must not be negative")
    return float(value)


def _point(value: Any, where: str, name: str) -> Point:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ScenarioError(f"{where}: field '{name}' must be an [x, y] pair")
    return (_number(value[0], where, name), _number(value[1], where, name))


def _robot_id(value: Any, where: str, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ScenarioError(f"{where}: field '{name}' must be a non-negative integer")
    return value


def _object(value: Any, where: str, name: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ScenarioError(f"{where}: field '{name}' must be an object")
    return value


def _list(data: dict[str, Any], where: str, name: str, *, required: bool) -> list[Any]:
    if name not in data:
        if required:
            raise ScenarioError(f"{where}: field '{name}' is missing")
        return []
    if not isinstance(data[name], list):
        raise ScenarioError(f"{where}: field '{name}' must be a list")
    return data[name]


def _from_world(data: dict[str, Any], base_dir: str | Path | None) -> Scenario:
    if data.get("costs") is not None:
        raise ScenarioError(f"world '{data.get('name', 'world-0')}': field 'costs' fits fixed "
                            "points only; robots on the move need a 'map'")
    try:
        world = world_from_dict(data, base_dir=base_dir)
    except WorldError as exc:
        raise ScenarioError(str(exc)) from None
    robots = tuple((i, (float(x), float(y))) for i, (x, y) in enumerate(world.agents.tolist()))
    tasks = tuple(Task(f"t{j}", (float(x), float(y)), 0.0)
                  for j, (x, y) in enumerate(world.tasks.tolist()))
    return Scenario(world.name, 1.0, robots, tasks, side=world.side, map=world.map)


def _scenario_map(data: dict[str, Any], scenario: Scenario,
                  base_dir: str | Path | None, where: str) -> MapSource | None:
    """The scenario's map; every robot start, join and task must lie in its free space."""
    from gaca_ros.core.maps import MapError, map_cost_model
    from gaca_ros.core.maps.costs import map_fields

    if data.get("costs") is not None:
        raise ScenarioError(f"{where}: field 'costs' fits fixed points only; robots on the "
                            "move need a 'map'")
    try:
        fields = map_fields(data, where)
        if fields is None:
            return None
        source = MapSource(str((Path(base_dir or ".") / fields[0]).resolve()), fields[1])
        model = map_cost_model(source.file, source.inflation_radius)
        starts = [*scenario.robots, *((j.robot, j.start) for j in scenario.joins)]
        model.nodes(np.array([p for _, p in starts]).reshape(-1, 2),
                    [f"robot {r}" for r, _ in starts], "robots")
        model.nodes(np.array([t.position for t in scenario.tasks]).reshape(-1, 2),
                    [f"task {t.id}" for t in scenario.tasks], "tasks")
    except MapError as exc:
        message = str(exc)
        raise ScenarioError(message if message.startswith(where) else f"{where}: {message}") \
            from None
    return source


def scenario_from_dict(data: Any, *, max_robots: int = 1000, max_tasks: int = 5000,
                       base_dir: str | Path | None = None) -> Scenario:
    """Validate one scenario object (or a static world object, see the module docstring);
    ``base_dir`` is the folder a ``map`` is relative to (default: the working directory)."""
    if not isinstance(data, dict):
        raise ScenarioError("scenario: must be a JSON object")
    if "agents" in data and "robots" not in data:
        return _from_world(data, base_dir)
    name = data.get("name", "scenario")
    if not isinstance(name, str):
        raise ScenarioError("scenario: field 'name' must be a string")
    where = f"scenario '{name}'"
    speed = _number(data.get("speed", 1.0), where, "speed", positive=True)
    side = data.get("side")
    if side is not None:
        side = _number(side, where, "side", positive=True)
    raw_robots = _list(data, where, "robots", required=True)
    raw_tasks = _list(data, where, "tasks", required=True)
    if not raw_robots:
        raise ScenarioError(f"{where}: field 'robots' must not be empty")
    if len(raw_robots) > max_robots:
        raise ScenarioError(f"{where}: field 'robots' has {len(raw_robots)} > {max_robots}")
    if len(raw_tasks) > max_tasks:
        raise ScenarioError(f"{where}: field 'tasks' has {len(raw_tasks)} > {max_tasks}")
    robots: list[tuple[int, Point]] = []
    for k, raw in enumerate(raw_robots):
        label = f"robots[{k}]"
        raw = _object(raw, where, label)
        rid = _robot_id(raw.get("id"), where, f"{label}.id")
        if any(rid == r for r, _ in robots):
            raise ScenarioError(f"{where}: field '{label}.id' repeats robot id {rid}")
        robots.append((rid, _point(raw.get("start"), where, f"{label}.start")))
    tasks: list[Task] = []
    seen: set[str] = set()
    for k, raw in enumerate(raw_tasks):
        label = f"tasks[{k}]"
        raw = _object(raw, where, label)
        tid = raw.get("id")
        if not isinstance(tid, str) or not tid:
            raise ScenarioError(f"{where}: field '{label}.id' must be a non-empty string")
        if tid in seen:
            raise ScenarioError(f"{where}: field '{label}.id' repeats task id '{tid}'")
        seen.add(tid)
        tasks.append(Task(tid, _point(raw.get("position"), where, f"{label}.position"),
                          _number(raw.get("release", 0.0), where, f"{label}.release",
                                  minimum=0.0)))
    kills, joins = _events(_list(data, where, "events", required=False), where,
                           {r for r, _ in robots})
    known = {"name", "speed", "robots", "tasks", "events", "side", "map", "inflation_radius"}
    scenario = Scenario(name, speed, tuple(robots), tuple(tasks), kills, joins, side,
                        {k: v for k, v in data.items() if k not in known})
    where_map = _scenario_map(data, scenario, base_dir, where)
    return scenario if where_map is None else replace(scenario, map=where_map)


def _events(raw_events: list[Any], where: str,
            robots: set[int]) -> tuple[tuple[Kill, ...], tuple[Join, ...]]:
    """Kills and joins, checked in time order: a robot is killed at most once, only while it
    exists, and a joining robot brings a new id."""
    parsed: list[tuple[float, int, str, dict[str, Any]]] = []
    for k, raw in enumerate(raw_events):
        label = f"events[{k}]"
        raw = _object(raw, where, label)
        when = _number(raw.get("time"), where, f"{label}.time", minimum=0.0)
        kinds = [kind for kind in ("kill", "join") if kind in raw]
        if len(kinds) != 1:
            raise ScenarioError(f"{where}: field '{label}' must hold exactly one of "
                                "'kill' or 'join'")
        parsed.append((when, k, kinds[0], raw))
    exists = set(robots)
    ever = set(robots)
    kills: list[Kill] = []
    joins: list[Join] = []
    for when, k, kind, raw in sorted(parsed, key=lambda e: (e[0], e[1])):
        label = f"events[{k}]"
        if kind == "kill":
            rid = _robot_id(raw["kill"], where, f"{label}.kill")
            if rid not in exists:
                raise ScenarioError(f"{where}: field '{label}.kill' names robot {rid}, which "
                                    "does not exist at that time")
            exists.discard(rid)
            kills.append(Kill(when, rid))
        else:
            body = _object(raw["join"], where, f"{label}.join")
            rid = _robot_id(body.get("id"), where, f"{label}.join.id")
            if rid in ever:
                raise ScenarioError(f"{where}: field '{label}.join.id' reuses robot id {rid}")
            ever.add(rid)
            exists.add(rid)
            joins.append(Join(when, rid, _point(body.get("start"), where,
                                                f"{label}.join.start")))
    return tuple(kills), tuple(joins)


def scenario_from_json(text: str, *, source: str = "<input>",
                       base_dir: str | Path | None = None) -> Scenario:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ScenarioError(f"{source}: not valid JSON ({exc.msg} at line {exc.lineno})") \
            from None
    if isinstance(data, list):
        if len(data) != 1:
            raise ScenarioError(f"{source}: holds {len(data)} worlds or scenarios; "
                                "give one per file")
        data = data[0]
    return scenario_from_dict(data, base_dir=base_dir)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario (or a single static world) file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read ({exc.strerror})") from None
    return scenario_from_json(text, source=str(path), base_dir=path.parent)


def dump_scenarios(scenarios: Sequence[Scenario], *,
                   map_base: str | Path | None = None) -> str:
    """One scenario as a JSON object, several as a list (one scenario per line); a map is
    named relative to ``map_base`` when given (the folder the JSON goes to)."""
    texts = [json.dumps(s.to_dict(map_base=map_base)) for s in scenarios]
    if len(texts) == 1:
        return texts[0] + "\n"
    return "[\n" + ",\n".join(texts) + "\n]\n"
