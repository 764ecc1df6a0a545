"""One cost-model interface for every allocator: straight lines, a given matrix, or a map.

A :class:`CostModel` turns agent and task points into the two travel-distance matrices the
allocators read (agent x task, task x task; ``inf`` = unreachable) and gives the path a
robot drives between two points. :class:`EuclideanCosts` is the default and computes the
same numbers as ``World``; :class:`MatrixCosts` serves a world's ``"costs"`` field;
:class:`~gaca_ros.core.maps.grid.GridCosts` a map. :func:`world_costs` is what the world
loader calls for ``"map"`` / ``"inflation_radius"``. docs/maps.md
"""

from __future__ import annotations

import math
from collections import OrderedDict
from pathlib import Path
from typing import Any, Mapping, Protocol, Sequence

import numpy as np
import yaml

from gaca_ros.core.maps.grid import GridCosts, Point
from gaca_ros.core.maps.mapfile import MapError, load_map

#: Maps (x inflation radii) kept loaded with their distance tables.
MAP_CACHE = 4


class CostModel(Protocol):
    """Travel distances between points, and the path a robot drives between two of them."""

    kind: str

    def matrices(self, agents: np.ndarray, tasks: np.ndarray, *,
                 agent_names: Sequence[str] | None = None,
                 task_names: Sequence[str] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(agent x task, task x task)`` distances; ``inf`` where a task is unreachable."""
        ...

    def path(self, a: Point, b: Point) -> list[Point] | None:
        """Polyline from ``a`` to ``b`` (``None`` if unreachable)."""
        ...

    def distance(self, a: Point, b: Point) -> float:
        """Travel distance between two points (``inf`` if unreachable)."""
        ...

    def through(self, points: Sequence[Point]) -> list[Point]:
        """The route through ``points`` as driven: legs that would cross an obstacle
        replaced by their paths."""
        ...


class EuclideanCosts:
    """Straight lines: the paper's homogeneous distance problem, bit for bit ``World``'s."""

    kind = "euclidean"

    def matrices(self, agents: np.ndarray, tasks: np.ndarray, *,
                 agent_names: Sequence[str] | None = None,
                 task_names: Sequence[str] | None = None) -> tuple[np.ndarray, np.ndarray]:
        agents, tasks = np.asarray(agents, dtype=float), np.asarray(tasks, dtype=float)
        to_tasks = agents[:, None, :] - tasks[None, :, :]
        between = tasks[:, None, :] - tasks[None, :, :]
        return np.sqrt((to_tasks**2).sum(axis=-1)), np.sqrt((between**2).sum(axis=-1))

    def path(self, a: Point, b: Point) -> list[Point] | None:
        return [a, b]

    def distance(self, a: Point, b: Point) -> float:
        return math.dist(a, b)

    def through(self, points: Sequence[Point]) -> list[Point]:
        return [(float(x), float(y)) for x, y in points]


class MatrixCosts(EuclideanCosts):
    """A given travel-distance matrix: rows the agents then the tasks, columns the tasks.

    It knows no geometry, so it serves only the points it was given for (counts checked)
    and its paths (and the distances of points between them) are straight lines.
    """

    kind = "matrix"

    def __init__(self, costs: Any, n_agents: int) -> None:
        if isinstance(costs, (list, tuple)):  # the JSON form: null = unreachable
            costs = [[math.inf if v is None else v for v in row] for row in costs]
        try:
            matrix = np.array(costs, dtype=float)
        except (TypeError, ValueError):
            raise MapError("costs: must be a matrix of numbers or null") from None
        n_tasks = matrix.shape[1] if matrix.ndim == 2 else -1
        if matrix.ndim != 2 or matrix.shape[0] != n_agents + n_tasks:
            raise MapError(f"costs: must be {n_agents} agent rows then one row per task, "
                           f"one column per task; got shape {matrix.shape}")
        if np.isnan(matrix).any() or (matrix < 0).any():
            raise MapError("costs: entries must be >= 0 (inf = unreachable)")
        matrix.setflags(write=False)
        self.costs, self.n_agents = matrix, n_agents

    def matrices(self, agents: np.ndarray, tasks: np.ndarray, *,
                 agent_names: Sequence[str] | None = None,
                 task_names: Sequence[str] | None = None) -> tuple[np.ndarray, np.ndarray]:
        n_tasks = self.costs.shape[1]
        if len(agents) != self.n_agents or len(tasks) != n_tasks:
            raise MapError(f"costs: the matrix is for {self.n_agents} agents and {n_tasks} "
                           f"tasks, not {len(agents)} and {len(tasks)}")
        return self.costs[:self.n_agents], self.costs[self.n_agents:]


_loaded: OrderedDict[tuple[Any, ...], GridCosts] = OrderedDict()


def map_cost_model(path: str | Path, inflation_radius: float = 0.0) -> GridCosts:
    """The :class:`GridCosts` of a map file, shared per (file content stamp, radius).

    Sharing is what makes epochs cheap: the distance table outlives one world. A map whose
    YAML or image changed on disk (mtime or size) is read again.
    """
    path = Path(path).resolve()
    key = (str(path), _stamp(path), float(inflation_radius))
    if key in _loaded:
        _loaded.move_to_end(key)
        return _loaded[key]
    model = GridCosts(load_map(path), inflation_radius)
    _loaded[key] = model
    if len(_loaded) > MAP_CACHE:
        _loaded.popitem(last=False)
    return model


def map_fields(data: Mapping[str, Any], where: str) -> tuple[str, float] | None:
    """``(map, inflation_radius)`` of a world or scenario object, checked; ``None`` when it
    names no map. Refuses a radius without a map, a map beside ``costs``, bad values."""
    radius = data.get("inflation_radius")
    if data.get("map") is None:
        if radius is not None:
            raise MapError(f"{where}: field 'inflation_radius' needs a 'map'")
        return None
    if data.get("costs") is not None:
        raise MapError(f"{where}: give field 'map' or field 'costs', not both")
    name = data["map"]
    if not isinstance(name, str) or not name:
        raise MapError(f"{where}: field 'map' must be the path of a map_server YAML")
    radius = 0.0 if radius is None else radius
    if (isinstance(radius, bool) or not isinstance(radius, (int, float))
            or not math.isfinite(radius) or radius < 0):
        raise MapError(f"{where}: field 'inflation_radius' must be a number >= 0 (metres)")
    return name, float(radius)


def world_costs(data: Mapping[str, Any], agents: np.ndarray, tasks: np.ndarray, *,
                base_dir: str | Path, where: str = "world") -> np.ndarray | None:
    """The ``costs`` matrix of a world that names a ``map`` (``None`` if it names none).

    ``data`` is the world object (``map`` relative to ``base_dir``, the world file's folder;
    ``inflation_radius`` in metres, default 0); ``agents`` and ``tasks`` its parsed points.
    Rows are the agents then the tasks, columns the tasks, ``inf`` where unreachable: the
    layout of the ``costs`` field. Refusals name the world, the field or the point.
    """
    fields = map_fields(data, where)
    if fields is None:
        return None
    name, radius = fields
    for field, points in (("agents", agents), ("tasks", tasks)):
        if np.asarray(points).size and np.asarray(points).shape[-1] != 2:
            raise MapError(f"{where}: maps are 2-D, but field '{field}' holds 3-D points")
    try:
        model = map_cost_model(Path(base_dir) / name, radius)
        to_tasks, between = model.matrices(
            agents, tasks,
            agent_names=[f"robot {i} (agents[{i}])" for i in range(len(agents))],
            task_names=[f"task {j} (tasks[{j}])" for j in range(len(tasks))])
    except MapError as exc:
        raise MapError(f"{where}: {exc}") from None
    return np.vstack([to_tasks, between])


def _stamp(path: Path) -> tuple[Any, ...]:
    """(mtime, size) of the YAML and of the image it names; missing files stamp ``None``."""
    def stat(p: Path) -> tuple[int, int] | None:
        try:
            st = p.stat()
        except OSError:
            return None
        return st.st_mtime_ns, st.st_size

    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError):
        doc = None
    image = doc.get("image") if isinstance(doc, dict) else None
    return stat(path), stat(path.parent / image) if isinstance(image, str) else None
