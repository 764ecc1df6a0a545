"""World model: robots, tasks, an optional communication graph and the objective.

A world file is JSON holding one world object or a list of them::

    {"name": "w1", "objective": "distance", "agents": [[x, y], ...],
     "tasks": [[x, y], ...], "comm": [[i, k], ...], "costs": [[d, ...], ...]}

Agents and tasks are points (2-D or 3-D, one dimension per world) or objects carrying a
heterogeneous fleet's fields (speed, capabilities, capacity; requires, duration, window,
priority); ``costs`` replaces straight lines by given travel distances. docs/heterogeneous.md
is the contract. ``name``, ``comm`` and the rest are optional; unknown top-level keys are
kept so other tools can annotate worlds. Validation is strict because every other tool
(solvers, robots, the oracle) trusts a :class:`World` blindly once it exists.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

#: Largest world accepted by default; a guard against typos and hostile messages, not a
#: limit of the algorithms. Callers may pass their own ``max_size``.
DEFAULT_MAX_AGENTS = 1000
DEFAULT_MAX_TASKS = 5000
#: What an allocation minimises: summed route length (the paper), summed priority x finish
#: time, or the latest finish time.
OBJECTIVES = ("distance", "time", "makespan")
#: The fields an agent or task object may carry (besides its ``position``).
AGENT_FIELDS = ("speed", "capabilities", "capacity")
TASK_FIELDS = ("requires", "duration", "window", "priority")


class WorldError(ValueError):
    """A world description is malformed; the message names the world and the field."""


@dataclass(frozen=True, eq=False)
class World:
    """One allocation problem. Agent ``i`` is row ``i`` of ``agents``; task ``j`` row ``j``.

    ``comm`` holds undirected edges as sorted ``(i, k)`` pairs, or ``None`` for a fully
    connected team. The per-robot (``speed``, ``capabilities``, ``capacity``: ``None`` is
    unlimited) and per-task (``requires``, ``duration``, ``window`` as ``(N_t, 2)`` with
    ``inf`` for no deadline, ``priority``) fields default to the paper's homogeneous robots
    and instantaneous tasks. ``costs`` is the explicit travel-distance matrix (rows agents
    then tasks, columns tasks, ``inf`` unreachable) or ``None`` for straight lines.
    Construct through :func:`make_world` or :func:`world_from_dict` so the invariants hold.
    """

    name: str
    agents: np.ndarray
    tasks: np.ndarray
    comm: tuple[tuple[int, int], ...] | None = None
    side: float | None = None
    _extra: dict[str, Any] = field(default_factory=dict, repr=False)
    objective: str = "distance"
    # None here means "the default", filled in by __post_init__ (never None afterwards)
    speed: np.ndarray = None  # type: ignore[assignment]
    capabilities: tuple[frozenset[str], ...] = None  # type: ignore[assignment]
    capacity: tuple[int | None, ...] = None  # type: ignore[assignment]
    requires: tuple[frozenset[str], ...] = None  # type: ignore[assignment]
    duration: np.ndarray = None  # type: ignore[assignment]
    window: np.ndarray = None  # type: ignore[assignment]
    priority: np.ndarray = None  # type: ignore[assignment]
    costs: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        n_a, n_t = len(self.agents), len(self.tasks)
        defaults = {"speed": np.ones(n_a), "capabilities": (frozenset(),) * n_a,
                    "capacity": (None,) * n_a, "requires": (frozenset(),) * n_t,
                    "duration": np.zeros(n_t),
                    "window": np.column_stack([np.zeros(n_t), np.full(n_t, np.inf)]),
                    "priority": np.ones(n_t)}
        for name, value in defaults.items():
            if getattr(self, name) is None:
                if isinstance(value, np.ndarray):
                    value.setflags(write=False)
                object.__setattr__(self, name, value)

    @property
    def n_agents(self) -> int:
        return int(self.agents.shape[0])

    @property
    def n_tasks(self) -> int:
        return int(self.tasks.shape[0])

    @cached_property
    def homogeneous(self) -> bool:
        """The paper's problem: distance objective, identical robots, instantaneous tasks
        without windows, every task reachable. Allocators keep their paper code paths
        (and numbers) exactly when this holds."""
        return (self.objective == "distance" and bool(np.all(self.speed == 1.0))
                and not any(self.capabilities) and all(c is None for c in self.capacity)
                and not any(self.requires) and not np.any(self.duration)
                and not np.any(self.window[:, 0]) and bool(np.all(np.isinf(self.window[:, 1])))
                and bool(np.all(self.priority == 1.0))
                and bool(np.isfinite(self.agent_dist).all())
                and bool(np.isfinite(self.task_dist).all()))

    @cached_property
    def task_dist(self) -> np.ndarray:
        """Task-to-task travel distances, ``(N_t, N_t)``: the ``costs`` rows of the tasks,
        else straight lines (``inf``: unreachable)."""
        if self.costs is not None:
            return self.costs[self.n_agents:]
        diff = self.tasks[:, None, :] - self.tasks[None, :, :]
        return np.sqrt((diff**2).sum(axis=-1))

    @cached_property
    def agent_dist(self) -> np.ndarray:
        """Agent-start-to-task travel distances, ``(N_a, N_t)``: the ``costs`` rows of the
        agents, else straight lines (``inf``: unreachable)."""
        if self.costs is not None:
            return self.costs[:self.n_agents]
        diff = self.agents[:, None, :] - self.tasks[None, :, :]
        return np.sqrt((diff**2).sum(axis=-1))

    def route_cost(self, agent: int, route: Sequence[int]) -> float:
        """Length of the open path from ``agent``'s start through ``route`` in order."""
        if len(route) == 0:
            return 0.0
        idx = np.asarray(route, dtype=np.intp)
        cost = float(self.agent_dist[agent, idx[0]])
        if len(idx) > 1:
            cost += float(self.task_dist[idx[:-1], idx[1:]].sum())
        return cost

    def allocation_cost(self, routes: Sequence[Sequence[int]]) -> float:
        """Total team travel distance of one route per agent (the min-sum objective)."""
        if len(routes) != self.n_agents:
            raise ValueError(f"expected {self.n_agents} routes, got {len(routes)}")
        return sum(self.route_cost(i, r) for i, r in enumerate(routes))

    def to_dict(self) -> dict[str, Any]:
        """The JSON form; round-trips through :func:`world_from_dict`. An entry whose fields
        are all defaults stays a point, so a homogeneous world's form is unchanged."""
        out: dict[str, Any] = dict(self._extra)
        out["name"] = self.name
        if self.objective != "distance":
            out["objective"] = self.objective
        out["agents"] = [self._agent_dict(i) for i in range(self.n_agents)]
        out["tasks"] = [self._task_dict(j) for j in range(self.n_tasks)]
        if self.comm is not None:
            out["comm"] = [list(e) for e in self.comm]
        if self.side is not None:
            out["side"] = self.side
        if self.costs is not None:
            out["costs"] = [[None if math.isinf(v) else v for v in row]
                            for row in self.costs.tolist()]
        return out

    def _agent_dict(self, i: int) -> list[float] | dict[str, Any]:
        spec: dict[str, Any] = {}
        if self.speed[i] != 1.0:
            spec["speed"] = float(self.speed[i])
        if self.capabilities[i]:
            spec["capabilities"] = sorted(self.capabilities[i])
        if self.capacity[i] is not None:
            spec["capacity"] = self.capacity[i]
        point = self.agents[i].tolist()
        return {"position": point, **spec} if spec else point

    def _task_dict(self, j: int) -> list[float] | dict[str, Any]:
        spec: dict[str, Any] = {}
        if self.requires[j]:
            spec["requires"] = sorted(self.requires[j])
        if self.duration[j] != 0.0:
            spec["duration"] = float(self.duration[j])
        start, end = self.window[j].tolist()
        if start != 0.0 or not math.isinf(end):
            spec["window"] = [start, None if math.isinf(end) else end]
        if self.priority[j] != 1.0:
            spec["priority"] = float(self.priority[j])
        point = self.tasks[j].tolist()
        return {"position": point, **spec} if spec else point


def _number(value: Any, where: str, name: str, *, low: float | None = None,
            strict: bool = False, allow_none: bool = False) -> float | None:
    """A finite number ``>= low`` (``> low`` when ``strict``); ``None`` when allowed."""
    if value is None and allow_none:
        return None
    # bool is an int subclass; a value of `true` is a bug upstream, not 1.0.
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise WorldError(f"{where}: field '{name}' is not numeric")
    if not math.isfinite(value):
        raise WorldError(f"{where}: field '{name}' is not finite")
    if low is not None and (value <= low if strict else value < low):
        rule = "positive" if strict and low == 0 else f"at least {low:g}"
        raise WorldError(f"{where}: field '{name}' must be {rule}, got {value!r}")
    return float(value)


def _point(raw: Any, where: str, name: str) -> list[float]:
    if not isinstance(raw, (list, tuple)) or len(raw) not in (2, 3):
        raise WorldError(f"{where}: field '{name}' must be an [x, y] or [x, y, z] point")
    return [_number(v, where, name) for v in raw]  # type: ignore[misc]


def _labels(raw: Any, where: str, name: str) -> frozenset[str]:
    if not isinstance(raw, (list, tuple)):
        raise WorldError(f"{where}: field '{name}' must be a list of strings")
    for k, label in enumerate(raw):
        if not isinstance(label, str) or not label:
            raise WorldError(f"{where}: field '{name}[{k}]' must be a non-empty string")
    return frozenset(raw)


def _entry(raw: Any, where: str, name: str, allowed: Sequence[str]) -> tuple[list[float],
                                                                           dict[str, Any]]:
    """An agent or task: a bare point, or an object with ``position`` and ``allowed``."""
    if not isinstance(raw, dict):
        return _point(raw, where, name), {}
    unknown = sorted(set(raw) - {"position", *allowed})
    if unknown:
        raise WorldError(f"{where}: field '{name}.{unknown[0]}' is not one of position, "
                         f"{', '.join(allowed)}")
    if "position" not in raw:
        raise WorldError(f"{where}: field '{name}.position' is missing")
    return _point(raw["position"], where, f"{name}.position"), raw


def agent_fields(spec: dict[str, Any], where: str,
                 name: str) -> tuple[float, frozenset[str], int | None]:
    """An agent object's ``speed``, ``capabilities`` and ``capacity`` (defaults filled in),
    refused naming ``name``'s field; the online scenarios check their robots with it."""
    speed = _number(spec.get("speed", 1.0), where, f"{name}.speed", low=0, strict=True)
    caps = _labels(spec.get("capabilities", []), where, f"{name}.capabilities")
    cap = spec.get("capacity")
    if cap is not None and (isinstance(cap, bool) or not isinstance(cap, int) or cap < 1):
        raise WorldError(f"{where}: field '{name}.capacity' must be a positive integer "
                         f"or null, got {cap!r}")
    return speed, caps, cap  # type: ignore[return-value]


def task_fields(spec: dict[str, Any], where: str,
                name: str) -> tuple[frozenset[str], float, tuple[float, float], float]:
    """A task object's ``requires``, ``duration``, ``window`` (``inf``: no deadline) and
    ``priority`` (defaults filled in), refused naming ``name``'s field."""
    requires = _labels(spec.get("requires", []), where, f"{name}.requires")
    duration = _number(spec.get("duration", 0.0), where, f"{name}.duration", low=0)
    span = spec.get("window", [0.0, None])
    if not isinstance(span, (list, tuple)) or len(span) != 2:
        raise WorldError(f"{where}: field '{name}.window' must be [start, end or null]")
    start = _number(span[0], where, f"{name}.window[0]")
    end = _number(span[1], where, f"{name}.window[1]", allow_none=True)
    if end is not None and end < start:  # type: ignore[operator]
        raise WorldError(f"{where}: field '{name}.window' ends ({end:g}) before it "
                         f"starts ({start:g})")
    priority = _number(spec.get("priority", 1.0), where, f"{name}.priority", low=0)
    return (requires, duration, (start, math.inf if end is None else end),  # type: ignore
            priority)  # type: ignore[return-value]


def _agents(raw: list[Any], where: str) -> dict[str, Any]:
    points, speed, caps, capacity = [], [], [], []
    for i, item in enumerate(raw):
        name = f"agents[{i}]"
        point, spec = _entry(item, where, name, AGENT_FIELDS)
        points.append(point)
        fields = agent_fields(spec, where, name)
        speed.append(fields[0])
        caps.append(fields[1])
        capacity.append(fields[2])
    return {"agents": points, "speed": np.array(speed, dtype=float),
            "capabilities": tuple(caps), "capacity": tuple(capacity)}


def _tasks(raw: list[Any], where: str) -> dict[str, Any]:
    points, requires, duration, window, priority = [], [], [], [], []
    for j, item in enumerate(raw):
        name = f"tasks[{j}]"
        point, spec = _entry(item, where, name, TASK_FIELDS)
        points.append(point)
        fields = task_fields(spec, where, name)
        requires.append(fields[0])
        duration.append(fields[1])
        window.append(fields[2])
        priority.append(fields[3])
    return {"tasks": points, "requires": tuple(requires),
            "duration": np.array(duration, dtype=float),
            "window": np.array(window, dtype=float).reshape(-1, 2),
            "priority": np.array(priority, dtype=float)}


def _costs(raw: Any, n_agents: int, n_tasks: int, where: str) -> np.ndarray:
    """The explicit travel-distance matrix: ``n_agents + n_tasks`` rows of ``n_tasks``
    non-negative numbers or ``null`` (unreachable, kept as ``inf``); a task to itself is 0."""
    rows = n_agents + n_tasks
    if not isinstance(raw, (list, tuple)) or len(raw) != rows:
        raise WorldError(f"{where}: field 'costs' must be a list of {rows} rows (the agents "
                         f"then the tasks)")
    out = np.empty((rows, n_tasks))
    for r, row in enumerate(raw):
        if not isinstance(row, (list, tuple)) or len(row) != n_tasks:
            raise WorldError(f"{where}: field 'costs[{r}]' must hold {n_tasks} entries")
        for c, value in enumerate(row):
            got = _number(value, where, f"costs[{r}][{c}]", low=0, allow_none=True)
            out[r, c] = math.inf if got is None else got
    if n_tasks and np.any(np.diagonal(out[n_agents:]) != 0.0):
        j = int(np.flatnonzero(np.diagonal(out[n_agents:]) != 0.0)[0])
        raise WorldError(f"{where}: field 'costs[{n_agents + j}][{j}]' must be 0 (a task "
                         f"to itself)")
    return out


def _edges(raw: Any, n_agents: int, where: str) -> tuple[tuple[int, int], ...]:
    if not isinstance(raw, (list, tuple)):
        raise WorldError(f"{where}: field 'comm' must be a list of [i, k] edges")
    edges: set[tuple[int, int]] = set()
    for idx, edge in enumerate(raw):
        ok = isinstance(edge, (list, tuple)) and len(edge) == 2
        ok = ok and all(isinstance(v, int) and not isinstance(v, bool) for v in edge)
        if not ok:
            raise WorldError(f"{where}: field 'comm[{idx}]' must be a pair of agent indices")
        a, b = edge
        if not (0 <= a < n_agents and 0 <= b < n_agents):
            raise WorldError(
                f"{where}: field 'comm[{idx}]' refers to an agent outside 0..{n_agents - 1}"
            )
        if a == b:
            raise WorldError(f"{where}: field 'comm[{idx}]' is a self-loop")
        edges.add((min(a, b), max(a, b)))
    return tuple(sorted(edges))


def make_world(
    agents: Any,
    tasks: Any,
    *,
    name: str = "world",
    comm: Iterable[Sequence[int]] | None = None,
    side: float | None = None,
    max_agents: int = DEFAULT_MAX_AGENTS,
    max_tasks: int = DEFAULT_MAX_TASKS,
) -> World:
    """Build a validated :class:`World` from plain coordinates (lists or arrays)."""
    points = np.asarray(agents, float)
    data: dict[str, Any] = {"name": name, "agents": points.tolist(),
                            "tasks": np.asarray(tasks, float).reshape(
                                -1, points.shape[-1] if points.ndim == 2 else 2).tolist()}
    if comm is not None:
        data["comm"] = [list(map(int, e)) for e in comm]
    if side is not None:
        data["side"] = side
    return world_from_dict(data, max_agents=max_agents, max_tasks=max_tasks)


def world_from_dict(
    data: Any,
    *,
    index: int = 0,
    max_agents: int = DEFAULT_MAX_AGENTS,
    max_tasks: int = DEFAULT_MAX_TASKS,
) -> World:
    """Validate one world object; ``index`` names it in errors when it has no name."""
    if not isinstance(data, dict):
        raise WorldError(f"world #{index}: must be a JSON object")
    name = data.get("name", f"world-{index}")
    if not isinstance(name, str):
        raise WorldError(f"world #{index}: field 'name' must be a string")
    where = f"world '{name}'"
    for key, limit in (("agents", max_agents), ("tasks", max_tasks)):
        if key not in data:
            raise WorldError(f"{where}: field '{key}' is missing")
        raw = data[key]
        if not isinstance(raw, (list, tuple)):
            raise WorldError(f"{where}: field '{key}' must be a list of points or objects")
        if len(raw) > limit:
            raise WorldError(f"{where}: field '{key}' has {len(raw)} > {limit} entries")
    if not data["agents"]:
        raise WorldError(f"{where}: field 'agents' must not be empty")
    objective = data.get("objective", "distance")
    if objective not in OBJECTIVES:
        raise WorldError(f"{where}: field 'objective' must be one of {', '.join(OBJECTIVES)}, "
                         f"got {objective!r}")
    fields_ = {**_agents(data["agents"], where), **_tasks(data["tasks"], where)}
    dims = {len(p) for p in fields_["agents"] + fields_["tasks"]}
    if len(dims) > 1:
        raise WorldError(f"{where}: fields 'agents' and 'tasks' mix 2-D and 3-D points")
    dim = dims.pop()
    for key in ("agents", "tasks"):
        fields_[key] = np.array(fields_[key], dtype=float).reshape(-1, dim)
    n_agents, n_tasks = len(fields_["agents"]), len(fields_["tasks"])
    comm = _edges(data["comm"], n_agents, where) if data.get("comm") is not None else None
    side = data.get("side")
    if side is not None and (isinstance(side, bool) or not isinstance(side, (int, float))
                             or not math.isfinite(side) or side <= 0):
        raise WorldError(f"{where}: field 'side' must be a positive number")
    if data.get("costs") is not None:
        fields_["costs"] = _costs(data["costs"], n_agents, n_tasks, where)
    for value in fields_.values():
        if isinstance(value, np.ndarray):
            value.setflags(write=False)
    known = {"name", "agents", "tasks", "comm", "side", "objective", "costs"}
    extra = {k: v for k, v in data.items() if k not in known}
    return World(name=name, comm=comm, side=None if side is None else float(side),
                 _extra=extra, objective=objective, **fields_)


def worlds_from_json(text: str, *, source: str = "<input>", **limits: int) -> list[World]:
    """Parse a JSON document holding one world or a list of worlds; all or nothing."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise WorldError(f"{source}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    items = data if isinstance(data, list) else [data]
    worlds = [world_from_dict(item, index=i, **limits) for i, item in enumerate(items)]
    names = [w.name for w in worlds]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise WorldError(f"{source}: world name '{dup}' appears more than once")
    return worlds


def load_worlds(path: str | Path, **limits: int) -> list[World]:
    """Read and validate a world file (see the module docstring for the format)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise WorldError(f"{path}: cannot read ({exc.strerror})") from None
    return worlds_from_json(text, source=str(path), **limits)


def dump_worlds(worlds: Sequence[World]) -> str:
    """Serialise worlds as a JSON list (one world per line, easy to diff)."""
    return "[\n" + ",\n".join(json.dumps(w.to_dict()) for w in worlds) + "\n]\n"
