"""World model: robot starts, task positions and an optional communication graph.

A world file is JSON holding one world object or a list of them::

    {"name": "w1", "agents": [[x, y], ...], "tasks": [[x, y], ...], "comm": [[i, k], ...]}

``name`` and ``comm`` are optional (no ``comm`` means fully connected); unknown keys are
ignored so other tools can annotate worlds. Validation is strict because every other tool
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


class WorldError(ValueError):
    """A world description is malformed; the message names the world and the field."""


@dataclass(frozen=True, eq=False)
class World:
    """One allocation problem. Agent ``i`` is row ``i`` of ``agents``; task ``j`` row ``j``.

    ``comm`` holds undirected edges as sorted ``(i, k)`` pairs, or ``None`` for a fully
    connected team. Construct through :func:`make_world` or :func:`world_from_dict` so the
    invariants (finite coordinates, valid edges) hold.
    """

    name: str
    agents: np.ndarray
    tasks: np.ndarray
    comm: tuple[tuple[int, int], ...] | None = None
    side: float | None = None
    _extra: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def n_agents(self) -> int:
        return int(self.agents.shape[0])

    @property
    def n_tasks(self) -> int:
        return int(self.tasks.shape[0])

    @cached_property
    def task_dist(self) -> np.ndarray:
        """Euclidean task-to-task distances, ``(N_t, N_t)``."""
        diff = self.tasks[:, None, :] - self.tasks[None, :, :]
        return np.sqrt((diff**2).sum(axis=-1))

    @cached_property
    def agent_dist(self) -> np.ndarray:
        """Euclidean agent-start-to-task distances, ``(N_a, N_t)``."""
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
        """The JSON form; round-trips through :func:`world_from_dict`."""
        out: dict[str, Any] = dict(self._extra)
        out["name"] = self.name
        out["agents"] = self.agents.tolist()
        out["tasks"] = self.tasks.tolist()
        if self.comm is not None:
            out["comm"] = [list(e) for e in self.comm]
        if self.side is not None:
            out["side"] = self.side
        return out


def _points(raw: Any, where: str, field_name: str, *, allow_empty: bool) -> np.ndarray:
    if not isinstance(raw, (list, tuple)):
        raise WorldError(f"{where}: field '{field_name}' must be a list of [x, y] pairs")
    if not raw and not allow_empty:
        raise WorldError(f"{where}: field '{field_name}' must not be empty")
    out = np.empty((len(raw), 2), dtype=float)
    for idx, point in enumerate(raw):
        if not isinstance(point, (list, tuple)) or len(point) != 2:
            raise WorldError(f"{where}: field '{field_name}[{idx}]' must be an [x, y] pair")
        for axis, value in enumerate(point):
            # bool is an int subclass; a coordinate of `true` is a bug upstream, not 1.0.
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise WorldError(f"{where}: field '{field_name}[{idx}]' is not numeric")
            if not math.isfinite(value):
                raise WorldError(f"{where}: field '{field_name}[{idx}]' is not finite")
            out[idx, axis] = float(value)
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
    data: dict[str, Any] = {"name": name, "agents": np.asarray(agents, float).tolist(),
                            "tasks": np.asarray(tasks, float).reshape(-1, 2).tolist()}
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
    if "agents" not in data:
        raise WorldError(f"{where}: field 'agents' is missing")
    if "tasks" not in data:
        raise WorldError(f"{where}: field 'tasks' is missing")
    raw_agents, raw_tasks = data["agents"], data["tasks"]
    if isinstance(raw_agents, (list, tuple)) and len(raw_agents) > max_agents:
        raise WorldError(f"{where}: field 'agents' has {len(raw_agents)} > {max_agents} entries")
    if isinstance(raw_tasks, (list, tuple)) and len(raw_tasks) > max_tasks:
        raise WorldError(f"{where}: field 'tasks' has {len(raw_tasks)} > {max_tasks} entries")
    agents = _points(raw_agents, where, "agents", allow_empty=False)
    tasks = _points(raw_tasks, where, "tasks", allow_empty=True)
    comm = _edges(data["comm"], len(agents), where) if data.get("comm") is not None else None
    side = data.get("side")
    if side is not None and (isinstance(side, bool) or not isinstance(side, (int, float))
                             or not math.isfinite(side) or side <= 0):
        raise WorldError(f"{where}: field 'side' must be a positive number")
    agents.setflags(write=False)
    tasks.setflags(write=False)
    known = {"name", "agents", "tasks", "comm", "side"}
    extra = {k: v for k, v in data.items() if k not in known}
    return World(name=name, agents=agents, tasks=tasks, comm=comm,
                 side=None if side is None else float(side), _extra=extra)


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
