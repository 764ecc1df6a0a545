"""Online scenarios: robots, tasks with release times, kills and joins (the file contract).

A scenario file is one JSON object (docs/online.md has the full contract)::

    {"name": "s1", "speed": 1.0, "objective": "distance",
     "robots": [{"id": 0, "start": [x, y], "speed": 2.0, "capabilities": ["lift"]}, ...],
     "tasks":  [{"id": "t0", "position": [x, y], "release": 0.0, "duration": 4.0}, ...],
     "events": [{"time": 40.0, "kill": 3}, {"time": 60.0, "join": {"id": 6, "start": [x, y]}}]}

Only ``robots`` and ``tasks`` are required, unknown keys ignored; ``map``/``inflation_radius``
(docs/maps.md) are optional, the heterogeneous fields default as in the world contract (speed:
the scenario's ``speed``; windows in absolute time). A static world file is accepted too (robot
``i`` at ``agents[i]``, task ``t<j>`` = ``tasks[j]`` released at 0). Validation is strict and
names the scenario and the field: the simulator, fleet mode and the feeder trust a Scenario.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from gaca_ros.core.world import (OBJECTIVES, MapSource, WorldError, agent_fields, task_fields,
                                 world_from_dict)

Point = tuple[float, float]
#: A task's window when it has none: open from the start, no deadline.
NO_WINDOW = (0.0, math.inf)


class ScenarioError(WorldError):
    """A scenario description is malformed; the message names the scenario and the field."""


@dataclass(frozen=True)
class Task:
    """A task: a stable id (unique in its scenario), a position, the time it is known and
    the heterogeneous fields (``window`` in absolute time, ``inf``: no deadline); ``robot``:
    pinned to that robot (an operator's direct assignment, never auctioned)."""

    id: str
    position: Point
    release: float = 0.0
    requires: frozenset[str] = frozenset()
    duration: float = 0.0
    window: tuple[float, float] = NO_WINDOW
    priority: float = 1.0
    robot: int | None = None

    @property
    def plain(self) -> bool:
        """The paper's task: instantaneous, no window, needs nothing, weight 1."""
        return (not self.requires and self.duration == 0.0 and self.priority == 1.0
                and self.window == NO_WINDOW)

    def finish(self, arrival: float) -> float:
        """When a robot arriving at ``arrival`` finishes it: after the window opens and
        ``duration`` of work."""
        return max(arrival, self.window[0]) + self.duration

    def fields(self) -> dict[str, Any]:
        """The non-default heterogeneous fields as JSON (``task.v1``, scenarios, worlds)."""
        out: dict[str, Any] = {}
        if self.requires:
            out["requires"] = sorted(self.requires)
        if self.duration:
            out["duration"] = self.duration
        if self.window != NO_WINDOW:
            out["window"] = [self.window[0],
                             None if math.isinf(self.window[1]) else self.window[1]]
        if self.priority != 1.0:
            out["priority"] = self.priority
        return out


@dataclass(frozen=True)
class Profile:
    """What a robot can do: its speed, capabilities and capacity (``None``: unlimited)."""

    speed: float = 1.0
    capabilities: frozenset[str] = frozenset()
    capacity: int | None = None

    def can(self, task: Task) -> bool:
        return task.requires <= self.capabilities

    def fields(self, speed: float = 1.0) -> dict[str, Any]:
        """The fields that differ from a robot of ``speed`` with nothing else, as JSON."""
        out: dict[str, Any] = {}
        if self.speed != speed:
            out["speed"] = self.speed
        if self.capabilities:
            out["capabilities"] = sorted(self.capabilities)
        if self.capacity is not None:
            out["capacity"] = self.capacity
        return out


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
    """One online problem; build through :func:`scenario_from_dict` so invariants hold.

    ``profiles`` holds the robots (initial and joining) whose profile is not the default
    one, a robot of the scenario's ``speed`` (:meth:`profile` reads it)."""

    name: str
    speed: float
    robots: tuple[tuple[int, Point], ...]
    tasks: tuple[Task, ...]
    kills: tuple[Kill, ...] = ()
    joins: tuple[Join, ...] = ()
    side: float | None = None
    _extra: dict[str, Any] = field(default_factory=dict, repr=False)
    objective: str = "distance"
    profiles: Mapping[int, Profile] = field(default_factory=dict)
    map: MapSource | None = None

    @property
    def task_by_id(self) -> dict[str, Task]:
        return {t.id: t for t in self.tasks}

    def profile(self, robot: int) -> Profile:
        """Robot ``robot``'s speed, capabilities and capacity."""
        return self.profiles.get(robot) or Profile(self.speed)

    @property
    def homogeneous(self) -> bool:
        """The paper's online problem (distance, identical robots, plain tasks): the
        simulator and the robots then run exactly their homogeneous code."""
        return (self.objective == "distance" and all(t.plain for t in self.tasks)
                and all(p == Profile(self.speed) for p in self.profiles.values()))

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
        events += [{"time": j.time, "join": {"id": j.robot, "start": list(j.start),
                                             **self.profile(j.robot).fields(self.speed)}}
                   for j in self.joins]
        events.sort(key=lambda e: e["time"])
        out: dict[str, Any] = dict(self._extra)
        out.update({"name": self.name, "speed": self.speed,
                    "robots": [{"id": i, "start": list(p),
                                **self.profile(i).fields(self.speed)}
                               for i, p in self.robots],
                    "tasks": [{"id": t.id, "position": list(t.position), "release": t.release,
                               **t.fields()} for t in self.tasks],
                    "events": events})
        if self.objective != "distance":
            out["objective"] = self.objective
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


def _profile(raw: dict[str, Any], where: str, name: str, speed: float) -> Profile:
    try:
        fields = agent_fields({"speed": speed, **raw}, where, name)
    except WorldError as exc:
        raise ScenarioError(str(exc)) from None
    return Profile(*fields)


def _task(raw: dict[str, Any], where: str, name: str) -> Task:
    tid = raw.get("id")
    if not isinstance(tid, str) or not tid:
        raise ScenarioError(f"{where}: field '{name}.id' must be a non-empty string")
    try:
        requires, duration, window, priority = task_fields(raw, where, name)
    except WorldError as exc:
        raise ScenarioError(str(exc)) from None
    return Task(tid, _point(raw.get("position"), where, f"{name}.position"),
                _number(raw.get("release", 0.0), where, f"{name}.release", minimum=0.0),
                requires, duration, window, priority)


def _from_world(data: dict[str, Any], base_dir: str | Path | None) -> Scenario:
    if data.get("costs") is not None:
        raise ScenarioError(f"world '{data.get('name', 'world-0')}': field 'costs' fits fixed "
                            "points only; robots on the move need a 'map'")
    try:
        world = world_from_dict(data, base_dir=base_dir)
    except WorldError as exc:
        raise ScenarioError(str(exc)) from None
    if world.agents.shape[1] != 2:
        raise ScenarioError(f"world '{world.name}': online scenarios are planar (2-D)")
    robots = tuple((i, (float(x), float(y))) for i, (x, y) in enumerate(world.agents.tolist()))
    tasks = tuple(Task(f"t{j}", (float(x), float(y)), 0.0, world.requires[j],
                       float(world.duration[j]), (float(world.window[j, 0]),
                                                  float(world.window[j, 1])),
                       float(world.priority[j]))
                  for j, (x, y) in enumerate(world.tasks.tolist()))
    profiles = {i: Profile(float(world.speed[i]), world.capabilities[i], world.capacity[i])
                for i in range(world.n_agents)}
    return Scenario(world.name, 1.0, robots, tasks, side=world.side,
                    objective=world.objective, profiles=_non_default(profiles, 1.0),
                    map=world.map)


def _non_default(profiles: Mapping[int, Profile], speed: float) -> dict[int, Profile]:
    return {r: p for r, p in profiles.items() if p != Profile(speed)}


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
    objective = data.get("objective", "distance")
    if objective not in OBJECTIVES:
        raise ScenarioError(f"{where}: field 'objective' must be one of "
                            f"{', '.join(OBJECTIVES)}, got {objective!r}")
    robots: list[tuple[int, Point]] = []
    profiles: dict[int, Profile] = {}
    for k, raw in enumerate(raw_robots):
        label = f"robots[{k}]"
        raw = _object(raw, where, label)
        rid = _robot_id(raw.get("id"), where, f"{label}.id")
        if any(rid == r for r, _ in robots):
            raise ScenarioError(f"{where}: field '{label}.id' repeats robot id {rid}")
        robots.append((rid, _point(raw.get("start"), where, f"{label}.start")))
        profiles[rid] = _profile(raw, where, label, speed)
    tasks: list[Task] = []
    seen: set[str] = set()
    for k, raw in enumerate(raw_tasks):
        label = f"tasks[{k}]"
        task = _task(_object(raw, where, label), where, label)
        if task.id in seen:
            raise ScenarioError(f"{where}: field '{label}.id' repeats task id '{task.id}'")
        seen.add(task.id)
        tasks.append(task)
    kills, joins = _events(_list(data, where, "events", required=False), where,
                           {r for r, _ in robots}, speed, profiles)
    known = {"name", "speed", "robots", "tasks", "events", "side", "objective", "map",
             "inflation_radius"}
    scenario = Scenario(name, speed, tuple(robots), tuple(tasks), kills, joins, side,
                        {k: v for k, v in data.items() if k not in known}, objective,
                        _non_default(profiles, speed))
    where_map = _scenario_map(data, scenario, base_dir, where)
    return scenario if where_map is None else replace(scenario, map=where_map)


def _events(raw_events: list[Any], where: str, robots: set[int], speed: float,
            profiles: dict[int, Profile]) -> tuple[tuple[Kill, ...], tuple[Join, ...]]:
    """Kills and joins, checked in time order: a robot is killed at most once, only while it
    exists, and a joining robot brings a new id (its profile goes into ``profiles``)."""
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
            profiles[rid] = _profile(body, where, f"{label}.join", speed)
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
