"""Travel distances and paths over an occupancy grid, searched in C and cached.

Free cells (after inflation) are the nodes of an 8-connected graph: side steps cost 1,
diagonals sqrt 2 and exist only when both side neighbours are free (no corner cutting).
Distances are ``resolution`` x the shortest path, from scipy.sparse.csgraph.dijkstra.
One :class:`GridCosts` per (map, inflation) keeps a symmetric table of the distances
between every cell a point has ever been placed in, so a re-plan epoch only searches from
the cells it has not met (a vertex cover of the unknown pairs). docs/maps.md
"""

from __future__ import annotations

import math
from collections import OrderedDict
from typing import Sequence

import numpy as np
from scipy import ndimage
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

from gaca_ros.core.maps.mapfile import FREE, MapError, OccupancyGrid

Point = tuple[float, float]

#: The table of known cell-to-cell distances is dropped (and rebuilt from the next request)
#: when it would hold more cells than this: 4096 cells are 128 MiB of float64.
DEFAULT_MAX_CELLS = 4096
#: Sources searched per dijkstra call: bounds the (sources x free cells) block it returns.
BATCH = 16
#: Goals whose predecessor trees are kept for path queries (~4 bytes per free cell each).
PATH_TREES = 64
SQRT2 = math.sqrt(2.0)


def inflate(grid: OccupancyGrid, radius: float) -> np.ndarray:
    """Free mask ``[row, col]``: free cells farther than ``radius`` from every blocking one.

    Distances are between cell centres (the exact Euclidean distance transform); "within"
    is inclusive, with a 1e-9 cell slack so a radius of exactly k cells blocks k cells.
    """
    free = grid.cells == FREE
    if radius > 0 and not free.all():
        reach = ndimage.distance_transform_edt(free)
        free = reach > radius / grid.resolution + 1e-9
    free.setflags(write=False)
    return free


def free_graph(free: np.ndarray) -> tuple[csr_matrix, np.ndarray]:
    """The 8-connected graph over free cells and the node number of each cell (-1 blocked)."""
    height, width = free.shape
    node = np.full(free.shape, -1, dtype=np.int64)
    node[free] = np.arange(int(free.sum()))
    heads, tails, weights = [], [], []
    # (d_row, d_col, weight): the four forward neighbours; edges go both ways below.
    for dr, dc, weight in ((0, 1, 1.0), (1, 0, 1.0), (1, 1, SQRT2), (1, -1, SQRT2)):
        rows = slice(0, height - dr)
        cols = slice(max(0, -dc), width - max(0, dc))
        to_rows = slice(dr, height)
        to_cols = slice(max(0, dc), width - max(0, -dc))
        ok = free[rows, cols] & free[to_rows, to_cols]
        if dr and dc:  # both side neighbours of a diagonal step must be free
            ok &= free[to_rows, cols] & free[rows, to_cols]
        heads.append(node[rows, cols][ok])
        tails.append(node[to_rows, to_cols][ok])
        weights.append(np.full(int(ok.sum()), weight))
    u, v, w = (np.concatenate(parts) for parts in (heads, tails, weights))
    n = int(free.sum())
    graph = csr_matrix((np.concatenate([w, w]), (np.concatenate([u, v]),
                                                  np.concatenate([v, u]))), shape=(n, n))
    return graph, node


class GridCosts:
    """Map travel distances between points, for one grid and one inflation radius.

    ``searches`` counts the single-source searches run so far (public so tests and
    benchmarks can see what the cache saved).
    """

    kind = "map"

    def __init__(self, grid: OccupancyGrid, inflation_radius: float = 0.0, *,
                 max_cells: int = DEFAULT_MAX_CELLS) -> None:
        if (isinstance(inflation_radius, bool) or not isinstance(inflation_radius, (int, float))
                or not math.isfinite(inflation_radius) or inflation_radius < 0):
            raise MapError(f"map '{grid.name}': inflation_radius must be a number >= 0, got "
                           f"{inflation_radius!r}")
        self.grid = grid
        self.inflation_radius = float(inflation_radius)
        self.free = inflate(grid, self.inflation_radius)
        self._graph, self._node = free_graph(self.free)
        self._cells = np.argwhere(self.free)  # (row, col) of node k, row-major like _node
        self._max_cells = max_cells
        self._slot: dict[int, int] = {}  # graph node -> row/column of the table
        self._table = np.empty((0, 0))  # cell units, grown by doubling; NaN = not known
        self._trees: OrderedDict[int, np.ndarray] = OrderedDict()
        self._regions: np.ndarray | None = None
        self.searches = 0

    def matrices(self, agents: np.ndarray, tasks: np.ndarray, *,
                 agent_names: Sequence[str] | None = None,
                 task_names: Sequence[str] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(agent x task, task x task)`` distances in metres; ``inf`` where unreachable."""
        a_nodes = self.nodes(agents, agent_names, "agents")
        t_nodes = self.nodes(tasks, task_names, "tasks")
        slots, t_slots = self._known(np.concatenate([a_nodes, t_nodes]), t_nodes)
        res = self.grid.resolution
        return (self._table[np.ix_(slots[:len(a_nodes)], t_slots)] * res,
                self._table[np.ix_(t_slots, t_slots)] * res)

    def distance(self, a: Point, b: Point) -> float:
        """Travel distance in metres between two points (``inf`` if unreachable)."""
        nodes = self.nodes(np.array([a, b], dtype=float), ["start", "goal"], "points")
        slots, _ = self._known(nodes, nodes)
        return float(self._table[slots[0], slots[1]] * self.grid.resolution)

    def path(self, a: Point, b: Point) -> list[Point] | None:
        """Polyline from ``a`` to ``b`` through free cell centres (``None`` if unreachable).

        The corners between ``a`` and ``b`` are cell centres where the direction changes;
        between them the route's cell-centre length is exactly :meth:`distance` (the
        centres of the end cells are left out when the end reaches the next corner in a
        clear straight line, so the two end pieces are at most that short). The path
        is read off the goal's search tree, so paths to one goal from anywhere on an
        earlier path to it are that path's rest (a robot re-planning on its way keeps its
        corners), and the trees of task cells serve every robot driving to them.
        """
        start, goal = self.nodes(np.array([a, b], dtype=float), ["start", "goal"], "points")
        ends = [(float(a[0]), float(a[1])), (float(b[0]), float(b[1]))]
        if start == goal:
            return ends
        if not math.isfinite(self.distance(a, b)):
            return None
        tree = self._tree(int(goal))
        chain = [int(start)]
        while chain[-1] != goal:
            chain.append(int(tree[chain[-1]]))
        cells = self._cells[chain]
        turn = np.any(np.diff(cells, 2, axis=0) != 0, axis=1)
        keep = np.concatenate([[True], turn, [True]])
        centres = [self.grid.centre(int(r), int(c)) for r, c in cells[keep]]
        # an end off its cell's centre goes straight to the next corner when that leg is
        # clear: a robot re-planning from where it stands must not turn back to the centre
        if len(centres) > 1 and self.clear(ends[0], centres[1]):
            centres = centres[1:]
        if self.clear(centres[-2] if len(centres) > 1 else ends[0], ends[1]):
            centres = centres[:-1]
        line = [ends[0], *centres, ends[1]]
        return [p for k, p in enumerate(line) if k == 0 or p != line[k - 1]]

    def clear(self, a: Point, b: Point) -> bool:
        """Whether the segment a-b lies in free cells (sampled every 1/16 cell, ends
        included): a leg a robot may drive straight."""
        ends = np.array([a, b], dtype=float)
        steps = int(math.ceil(math.dist(a, b) / self.grid.resolution * 16)) + 1
        share = np.linspace(0.0, 1.0, steps + 1)[:, None]
        points = ends[0] + share * (ends[1] - ends[0])
        cols = np.floor((points[:, 0] - self.grid.origin[0]) / self.grid.resolution)
        rows = np.floor((points[:, 1] - self.grid.origin[1]) / self.grid.resolution)
        inside = (rows >= 0) & (rows < self.grid.height) & (cols >= 0) & (cols < self.grid.width)
        if not inside.all():
            return False
        return bool(self.free[rows.astype(np.intp), cols.astype(np.intp)].all())

    def through(self, points: Sequence[Point]) -> list[Point]:
        """A route's points with every leg that is not :meth:`clear` replaced by its grid
        :meth:`path`; the route stops before a leg that cannot be driven at all.

        What a robot publishes as its ``nav_msgs/Path`` and what the simulated fleet
        drives: a route already through free cells comes back unchanged, without a search.
        """
        if not points:
            return []
        out = [(float(points[0][0]), float(points[0][1]))]
        for a, b in zip(points, points[1:]):
            b = (float(b[0]), float(b[1]))
            if self.clear(a, b):
                out.append(b)
                continue
            leg = self.path(a, b)
            if leg is None:
                break
            out += leg[1:]
        return [p for k, p in enumerate(out) if k == 0 or p != out[k - 1]]

    def regions(self) -> np.ndarray:
        """The connected free region of each free cell (graph node order), numbered from 0:
        points in different regions cannot reach each other."""
        if self._regions is None:
            self._regions = connected_components(self._graph, directed=False)[1]
        return self._regions

    def free_points(self, count: int, seed: int) -> np.ndarray:
        """``count`` distinct-cell points, seeded, in the largest connected free region.

        One region, so every robot reaches every task; uniform over its cells, then over
        the inside of each cell (never on a cell edge, where floor could round either way).
        """
        label = self.regions()
        region = np.flatnonzero(label == np.argmax(np.bincount(label))) if label.size else label
        if count > region.size:
            raise MapError(f"map '{self.grid.name}': {count} points asked for, but its largest "
                           f"free region has {region.size} cells")
        rng = np.random.default_rng(seed)
        cells = self._cells[np.sort(rng.choice(region, count, replace=False))]
        inside = rng.uniform(0.05, 0.95, (count, 2))
        return (cells[:, ::-1] + inside) * self.grid.resolution + np.array(self.grid.origin)

    def nodes(self, points: np.ndarray, names: Sequence[str] | None, what: str) -> np.ndarray:
        """Graph node of each point's cell; a point off the map or blocked is refused."""
        pts = np.asarray(points, dtype=float)
        if pts.size == 0:
            return np.empty(0, dtype=np.int64)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise MapError(f"map '{self.grid.name}': maps are 2-D, but {what} are not "
                           f"[x, y] points (shape {pts.shape})")
        out = np.empty(len(pts), dtype=np.int64)
        for k, (x, y) in enumerate(pts.tolist()):
            label = names[k] if names is not None else f"{what}[{k}]"
            cell = self.grid.cell_of(x, y)
            if cell is None:
                raise MapError(f"map '{self.grid.name}': {label} at ({x:g}, {y:g}) lies "
                               "outside the map")
            out[k] = self._node[cell]
            if out[k] < 0:
                raise MapError(f"map '{self.grid.name}': {label} at ({x:g}, {y:g}) lies in "
                               f"a blocked cell (row {cell[0]}, column {cell[1]}: "
                               f"{self._why_blocked(cell)})")
        return out

    def _why_blocked(self, cell: tuple[int, int]) -> str:
        value = int(self.grid.cells[cell])
        if value == FREE:
            return f"within the inflation radius {self.inflation_radius:g} m of an obstacle"
        return "occupied" if value > 0 else "unknown"

    def _known(self, rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Table slots of ``rows`` and ``cols`` with every (row, col) distance filled in."""
        fresh = [n for n in dict.fromkeys([*rows.tolist(), *cols.tolist()])
                 if n not in self._slot]
        if len(self._slot) + len(fresh) > self._max_cells:
            self._slot, self._table = {}, np.empty((0, 0))
            fresh = list(dict.fromkeys([*rows.tolist(), *cols.tolist()]))
        if fresh:
            self._grow(fresh)
        r = np.array([self._slot[n] for n in rows.tolist()], dtype=np.intp)
        c = np.array([self._slot[n] for n in cols.tolist()], dtype=np.intp)
        self._search(_cover(r, c, self._table))
        return r, c

    def _grow(self, fresh: list[int]) -> None:
        """Slots for new cells; the table's capacity doubles so epochs rarely copy it."""
        old = len(self._slot)
        size = old + len(fresh)
        if size > len(self._table):
            table = np.full((max(size, 2 * len(self._table), 64),) * 2, np.nan)
            table[:old, :old] = self._table[:old, :old]
            self._table = table
        for k, n in enumerate(fresh):
            self._slot[n] = old + k
            self._table[old + k, old + k] = 0.0

    def _search(self, slots: list[int]) -> None:
        """Dijkstra from the cells of ``slots``; fills their rows and columns of the table."""
        if not slots:
            return
        by_slot = np.empty(len(self._slot), dtype=np.int64)
        for n, s in self._slot.items():
            by_slot[s] = n
        for first in range(0, len(slots), BATCH):
            chunk = slots[first:first + BATCH]
            dist = dijkstra(self._graph, directed=True, indices=by_slot[chunk])
            self.searches += len(chunk)
            rows = canonical(dist[:, by_slot])
            self._table[chunk, :len(by_slot)] = rows
            self._table[:len(by_slot), chunk] = rows.T

    def _tree(self, source: int) -> np.ndarray:
        if source in self._trees:
            self._trees.move_to_end(source)
            return self._trees[source]
        _, tree = dijkstra(self._graph, directed=True, indices=source,
                           return_predecessors=True)
        self.searches += 1
        self._trees[source] = tree
        if len(self._trees) > PATH_TREES:
            self._trees.popitem(last=False)
        return tree


def canonical(cells: np.ndarray) -> np.ndarray:
    """Path lengths rewritten as ``a + b * sqrt 2`` from their integer step counts.

    A length summed along a path in another order differs in the last bit, so the same
    distance searched from either end, or in another epoch, would not be the same float;
    robots comparing bids need identical numbers. Distinct (a, b) differ by far more than
    rounding (|a - a' - (b' - b) sqrt 2| >= ~0.35 / |b' - b|), so the fractional part of
    a length names b: the one whose ``b sqrt 2`` has the nearest fractional part.
    """
    out = cells.copy()
    finite = np.isfinite(out)
    length = out[finite]
    if length.size == 0:
        return out
    steps = np.arange(int(length.max() / SQRT2) + 2)
    frac = (steps * SQRT2) % 1.0
    order = np.argsort(frac)
    ring = np.concatenate([frac[order] - 1.0, frac[order], frac[order] + 1.0])
    ring_steps = np.tile(steps[order], 3)
    near = np.searchsorted(ring, length % 1.0)
    below, above = ring_steps[near - 1], ring_steps[near]
    pick = np.where(np.abs(ring[near - 1] - length % 1.0) < np.abs(ring[near] - length % 1.0),
                    below, above)
    diagonals = pick.astype(float)
    sides = np.rint(length - diagonals * SQRT2)
    out[finite] = sides + diagonals * SQRT2
    return out


def _cover(rows: np.ndarray, cols: np.ndarray, table: np.ndarray) -> list[int]:
    """Slots to search from so every unknown (row, col) pair is covered (greedy cover).

    Searching from the tasks covers a fresh problem (agents x tasks and tasks x tasks);
    in a re-plan epoch only the cells not met before have unknown pairs.
    """
    unknown = np.isnan(table[np.ix_(rows, cols)])
    if not unknown.any():
        return []
    slots = np.unique(np.concatenate([rows, cols]))
    at = {int(s): k for k, s in enumerate(slots)}
    pairs = np.zeros((len(slots), len(slots)), dtype=bool)
    ri = np.array([at[int(s)] for s in rows])
    ci = np.array([at[int(s)] for s in cols])
    hit_r, hit_c = np.nonzero(unknown)
    pairs[ri[hit_r], ci[hit_c]] = True
    pairs |= pairs.T
    degree = pairs.sum(axis=1)
    chosen: list[int] = []
    while degree.max() > 0:
        k = int(np.argmax(degree))
        chosen.append(int(slots[k]))
        degree -= pairs[:, k]
        pairs[:, k] = pairs[k, :] = False
        degree[k] = 0
    return sorted(chosen)
