"""Map travel costs (issue 20): the map_server reader, grid distances, the cost models.

Hand-built grids whose answers are worked out by hand, hand-made PGM/PNG files, refusals
that name the field or the point, and hypothesis properties checked against a reference
Dijkstra written here from the contract text alone (heapq over cells, no scipy).
"""

from __future__ import annotations

import heapq
import math
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from gaca_ros.core.maps import (EuclideanCosts, GridCosts, MapError, MatrixCosts, load_map,
                                make_grid, map_cost_model, world_costs)
from gaca_ros.core.maps.grid import canonical
from gaca_ros.core.world import make_world

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "config" / "maps" / "warehouse.yaml"
S2 = math.sqrt(2.0)


def grid_of(art: str, resolution: float = 1.0, origin=(0.0, 0.0)):
    """A grid drawn as text, top line = top row: '.' free, '#' occupied, '?' unknown."""
    lines = art.strip().split()
    cells = [[{".": 0, "#": 100, "?": -1}[ch] for ch in line] for line in lines]
    return make_grid(np.flipud(np.array(cells)), resolution, origin)


def at(row: int, col: int, resolution: float = 1.0) -> list[float]:
    """Centre of cell (row from the bottom, col) on a grid with origin (0, 0)."""
    return [(col + 0.5) * resolution, (row + 0.5) * resolution]


def dist(model: GridCosts, a, b) -> float:
    return model.distance(tuple(a), tuple(b))


def reference(art_cells: np.ndarray, a: tuple[int, int], b: tuple[int, int]) -> float:
    """Cell-unit distance by the contract's words: heapq Dijkstra over free cells."""
    free = art_cells == 0
    best = {a: 0.0}
    heap = [(0.0, a)]
    while heap:
        d, (r, c) = heapq.heappop(heap)
        if (r, c) == b:
            return d
        if d > best[(r, c)]:
            continue
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                nr, nc = r + dr, c + dc
                if (dr, dc) == (0, 0) or not (0 <= nr < free.shape[0] and 0 <= nc < free.shape[1]):
                    continue
                if not free[nr, nc] or (dr and dc and not (free[r, nc] and free[nr, c])):
                    continue
                nd = d + (S2 if dr and dc else 1.0)
                if nd < best.get((nr, nc), math.inf):
                    best[(nr, nc)] = nd
                    heapq.heappush(heap, (nd, (nr, nc)))
    return math.inf


# -- hand-built grids -------------------------------------------------------------------

WALL = """
.......
...#...
...#...
...#...
...#...
"""


def test_a_wall_makes_the_near_task_far():
    model = GridCosts(grid_of(WALL))
    robot, near, far = at(0, 2), at(0, 4), at(2, 0)
    to_tasks, between = model.matrices(np.array([robot]), np.array([near, far]))
    # near (2 m away): up column 2, over the wall's only gap (row 4: no diagonal can enter
    # it, the wall is a side neighbour) and down column 4 = 4 + 2 + 4; far: two diagonals
    assert to_tasks[0].tolist() == pytest.approx([10.0, 2 * S2])
    # near -> far: up 4, over 2, then two diagonals down to (2, 0)
    assert between[0, 1] == between[1, 0] == pytest.approx(6 + 2 * S2)
    euclid, _ = EuclideanCosts().matrices(np.array([robot]), np.array([near, far]))
    assert euclid[0, 0] <= euclid[0, 1]  # straight lines would call the near task nearer


def test_the_door_is_the_only_way_through():
    art = """
    ..#..
    .....
    ..#..
    ..#..
    """
    model = GridCosts(grid_of(art, resolution=0.5))
    # from row 0 col 0 to row 0 col 4 through the door at row 2 col 2:
    # diag to (1,1), diag to door (2,2)? needs (2,1) and (1,2): (1,2) is wall -> no.
    # (0,0)->(1,1) diag [sides (0,1),(1,0) free], (1,1)->(2,1) side, (2,1)->(2,2)->(2,3),
    # (2,3)->(1,3) side, (1,3)->(0,4) diag = 2 sqrt 2 + 4 cells
    assert dist(model, at(0, 0, 0.5), at(0, 4, 0.5)) == pytest.approx(0.5 * (4 + 2 * S2))
    closed = GridCosts(grid_of(art.replace("..#..\n    .....", "..#..\n    ..#..", 1), 0.5))
    assert dist(closed, at(0, 0, 0.5), at(0, 4, 0.5)) == math.inf


def test_an_unreachable_room_is_inf_for_every_robot():
    art = """
    ......
    ...###
    ...#..
    ...###
    """
    model = GridCosts(grid_of(art))
    to_tasks, between = model.matrices(np.array([at(0, 0), at(3, 5)]),
                                       np.array([at(1, 4), at(0, 2)]))
    assert np.isinf(to_tasks[:, 0]).all() and np.isfinite(to_tasks[:, 1]).all()
    assert np.isinf(between[0, 1]) and between[0, 0] == 0.0


def test_inflation_closes_a_gap_by_cell_centre_distance():
    art = """
    .......
    .......
    ##...##
    .......
    .......
    """
    # a wall with a 3-cell gap: the gap's middle cell is 2 cells from the wall, the others 1
    res = 0.1
    grid = grid_of(art, resolution=res)
    below, above = at(0, 3, res), at(4, 3, res)
    for radius in (0.0, res, 1.9 * res):
        assert dist(GridCosts(grid, radius), below, above) == pytest.approx(4 * res), radius
    assert GridCosts(grid, res).free[2].tolist() == [False] * 3 + [True] + [False] * 3
    closed = GridCosts(grid, 2 * res)  # exactly 2 cells: "within" includes it
    assert dist(closed, below, above) == math.inf
    with pytest.raises(MapError, match="within the inflation radius 0.1 m of an obstacle"):
        GridCosts(grid, res).distance(tuple(at(2, 2, res)), tuple(above))


def test_inflation_radius_is_inclusive_at_whole_cells():
    grid = grid_of("#....")
    for radius, free_from in ((0.0, 1), (1.0, 2), (2.0, 3), (2.5, 3), (3.0, 4)):
        free = GridCosts(grid, radius).free[0]
        assert free.tolist() == [False] + [c >= free_from for c in range(1, 5)], radius


def test_diagonals_never_cut_a_corner():
    assert dist(GridCosts(grid_of("..\n..")), at(0, 0), at(1, 1)) == pytest.approx(S2)
    assert dist(GridCosts(grid_of("..\n#.")), at(0, 1), at(1, 0)) == pytest.approx(2.0)
    assert dist(GridCosts(grid_of(".#\n#.")), at(0, 1), at(1, 0)) == math.inf
    assert dist(GridCosts(grid_of("?.\n..")), at(0, 0), at(1, 1)) == pytest.approx(2.0)


def test_zero_within_one_cell_and_resolution_scales():
    grid = grid_of(WALL, resolution=0.25, origin=(-1.0, 2.0))
    model = GridCosts(grid)
    assert model.distance((-0.99, 2.01), (-0.76, 2.24)) == 0.0
    # column 2 and column 4 of row 0, as above but at 0.25 m per cell
    assert model.distance((-0.375, 2.125), (0.125, 2.125)) == pytest.approx(0.25 * 10)


def test_points_count_rows_from_the_bottom_row():
    grid = grid_of("#.\n..", resolution=0.5, origin=(1.0, 1.0))
    assert grid.cell_of(1.1, 1.1) == (0, 0) and grid.cell_of(1.1, 1.9) == (1, 0)
    assert grid.cell_of(0.99, 1.1) is None and grid.cell_of(2.0, 1.1) is None
    assert grid.cell_of(math.nan, 1.1) is None and grid.cell_of(1.1, math.inf) is None
    model = GridCosts(grid)
    with pytest.raises(MapError, match=r"robot 0 at \(1.1, 1.9\) lies in a blocked .*occupied"):
        model.matrices(np.array([[1.1, 1.9]]), np.array([[1.6, 1.1]]),
                       agent_names=["robot 0"], task_names=["task a"])
    with pytest.raises(MapError, match=r"task b at \(2.1, 1.1\) lies outside the map"):
        model.matrices(np.array([[1.1, 1.1]]), np.array([[1.6, 1.1], [2.1, 1.1]]),
                       task_names=["task a", "task b"])
    with pytest.raises(MapError, match=r"tasks\[0\] .* unknown"):
        GridCosts(grid_of("?.")).matrices(np.array([[1.5, 0.5]]), np.array([[0.5, 0.5]]))


def test_paths_go_round_walls_through_free_cell_centres():
    model = GridCosts(grid_of(WALL))
    a, b = (2.5, 0.5), (4.5, 0.5)
    route = model.path(a, b)
    assert route[0] == a and route[-1] == b
    assert polyline(route) == pytest.approx(dist(model, a, b))  # a, b are cell centres
    assert all(model.free[model.grid.cell_of(*p)] for p in sample(route, 0.1))
    assert model.path(a, (2.7, 0.6)) == [a, (2.7, 0.6)]
    assert GridCosts(grid_of(".#.")).path((0.5, 0.5), (2.5, 0.5)) is None


def polyline(points) -> float:
    return sum(math.dist(p, q) for p, q in zip(points, points[1:]))


def sample(points, step: float):
    """Points along a polyline every ``step`` (corner points included)."""
    for p, q in zip(points, points[1:]):
        n = max(1, math.ceil(math.dist(p, q) / step))
        for k in range(n + 1):
            yield (p[0] + (q[0] - p[0]) * k / n, p[1] + (q[1] - p[1]) * k / n)


def test_free_points_are_seeded_and_all_reach_each_other():
    art = """
    ......#..
    ......#..
    ......###
    .........
    """
    model = GridCosts(grid_of(art, resolution=0.5, origin=(1.0, -1.0)))
    points = model.free_points(27, seed=4)
    assert np.array_equal(points, model.free_points(27, seed=4))
    assert not np.array_equal(points, model.free_points(27, seed=5))
    _, between = model.matrices(points[:1], points)
    assert np.isfinite(between).all()  # all 27 cells outside the walled-off 2 x 2 corner
    assert len({model.grid.cell_of(*p) for p in points.tolist()}) == 27
    with pytest.raises(MapError, match="28 points asked for, but its largest free region "
                                       "has 27 cells"):
        model.free_points(28, seed=0)


# -- the map_server reader --------------------------------------------------------------

def write_map(folder: Path, values, *, file="m.pgm", yaml_text: str | None = None,
              **fields) -> Path:
    """A hand-made map: an 8-bit image (PGM written byte by byte, else Pillow) + YAML."""
    values = np.asarray(values, dtype=np.uint8)
    if file.endswith(".pgm"):
        height, width = values.shape
        (folder / file).write_bytes(b"P5\n# hand-made\n%d %d\n255\n" % (width, height)
                                    + values.tobytes())
    else:
        Image.fromarray(values).save(folder / file)
    doc = {"image": file, "resolution": 0.5, "origin": "[0.0, 0.0, 0.0]", "negate": 0,
           "occupied_thresh": 0.65, "free_thresh": 0.196, "mode": "trinary", **fields}
    text = yaml_text or "".join(f"{k}: {v}\n" for k, v in doc.items() if v is not None)
    path = folder / "m.yaml"
    path.write_text(text)
    return path


def test_pgm_pixels_become_trinary_cells_bottom_row_first(tmp_path):
    # p = (255 - v) / 255: 254 -> 0.004 free, 0 -> 1 occupied, 205 -> 0.196.. unknown,
    # 90 -> 0.647 unknown (just under 0.65), 88 -> 0.655 occupied, 206 -> 0.192 free
    grid = load_map(write_map(tmp_path, [[254, 0, 205], [90, 88, 206]]))
    assert grid.cells.tolist() == [[-1, 100, 0], [0, 100, -1]]
    assert grid.resolution == 0.5 and grid.origin == (0.0, 0.0)
    assert grid.occupancy_values() == [-1, 100, 0, 0, 100, -1]


def test_png_with_negate_and_own_thresholds(tmp_path):
    # negate 1: p = v / 255; thresholds 0.5 / 0.1: 20 -> 0.078 free, 200 -> 0.78 occupied,
    # 100 -> 0.39 unknown
    path = write_map(tmp_path, [[20, 200, 100]], file="m.png", negate=1,
                     occupied_thresh=0.5, free_thresh=0.1)
    assert load_map(path).cells.tolist() == [[0, 100, -1]]


def test_left_out_optional_fields_take_nav2s_defaults(tmp_path):
    # negate 0, occupied 0.65, free 0.25 (map_saver's): 205 (p 0.196) is free, 90 unknown
    path = write_map(tmp_path, [[205, 90, 88]], negate=None, occupied_thresh=None,
                     free_thresh=None, mode=None)
    assert load_map(path).cells.tolist() == [[0, -1, 100]]


def test_colour_png_reads_as_its_grey_and_plain_pgm_reads_too(tmp_path):
    Image.fromarray(np.array([[[254] * 3, [0] * 3]], dtype=np.uint8)).save(tmp_path / "c.png")
    assert load_map(write_map(tmp_path, [[0]], file="x.png", image="c.png")
                    ).cells.tolist() == [[0, 100]]
    (tmp_path / "a.pgm").write_text("P2\n2 1\n255\n0 254\n")
    assert load_map(write_map(tmp_path, [[0]], file="y.pgm", image="a.pgm")
                    ).cells.tolist() == [[100, 0]]


def test_the_example_map_loads_and_its_doors_connect_the_halls():
    model = map_cost_model(EXAMPLE, 0.3)
    assert model.grid.width == 420 and model.grid.height == 320
    left, right = (11.6, 7.0), (13.0, 7.0)  # either side of the dividing wall
    d = model.distance(left, right)
    assert math.isfinite(d) and d > 4 * math.dist(left, right)
    assert map_cost_model(EXAMPLE, 0.3) is model and map_cost_model(EXAMPLE, 0.0) is not model


@pytest.mark.parametrize("fields, refusal", [
    ({"origin": "[0.0, 0.0, 0.5]"}, "'origin' has yaw 0.5"),
    ({"origin": "[0.0, 0.0]"}, "'origin' must be \\[x, y, yaw\\]"),
    ({"resolution": None}, "'resolution' is missing"),
    ({"resolution": 0}, "'resolution' must be positive"),
    ({"resolution": "fine"}, "'resolution' must be numeric"),
    ({"mode": "scale"}, "'mode' must be 'trinary'"),
    ({"negate": 2}, "'negate' must be 0 or 1"),
    ({"free_thresh": 0.7}, "'free_thresh' \\(0.7\\) exceeds"),
    ({"occupied_thresh": 1.5}, "'occupied_thresh' must lie in"),
    ({"image": "gone.pgm"}, "'image' names 'gone.pgm', which does not exist"),
])
def test_bad_maps_are_refused_by_field(tmp_path, fields, refusal):
    path = write_map(tmp_path, [[254]], **fields)
    with pytest.raises(MapError, match=refusal):
        load_map(path)


def test_unreadable_files_are_refused_by_name(tmp_path):
    with pytest.raises(MapError, match="missing.yaml': cannot read"):
        load_map(tmp_path / "missing.yaml")
    with pytest.raises(MapError, match="must be a YAML mapping"):
        load_map(write_map(tmp_path, [[0]], yaml_text="- 1\n"))
    path = write_map(tmp_path, [[0]])
    (tmp_path / "m.pgm").write_bytes(b"not an image")
    with pytest.raises(MapError, match="image 'm.pgm' cannot be read"):
        load_map(path)
    Image.fromarray(np.array([[1000]], dtype=np.uint16)).save(tmp_path / "deep.png")
    with pytest.raises(MapError, match="only 8-bit"):
        load_map(write_map(tmp_path, [[0]], file="z.png", image="deep.png"))


# -- the world loader's hook and the other cost models ----------------------------------

def test_world_costs_rows_agents_then_tasks_and_refusals_name_the_world(tmp_path):
    write_map(tmp_path, [[254, 0, 254], [254, 254, 254]])  # 3 x 2 cells of 0.5 m
    data = {"map": "m.yaml", "inflation_radius": 0}
    agents, tasks = np.array([[0.25, 0.75]]), np.array([[1.25, 0.25], [1.25, 0.75]])
    with pytest.raises(MapError, match=r"world 'w': .*robot 0 \(agents\[0\]\)"):
        world_costs(data, np.array([[0.75, 0.75]]), tasks, base_dir=tmp_path, where="world 'w'")
    with pytest.raises(MapError, match=r"task 1 \(tasks\[1\]\) at \(1.25, 1.25\) lies outside"):
        world_costs(data, agents, np.array([[0.25, 0.25], [1.25, 1.25]]), base_dir=tmp_path)
    costs = world_costs({"map": "m.yaml"}, agents, np.array([[0.25, 0.25], [1.25, 0.25]]),
                        base_dir=tmp_path)
    assert costs.shape == (3, 2)
    # the robot's diagonal to the second task would cut the occupied cell's corner
    assert costs.tolist() == [[0.5, 1.5], [0, 1.0], [1.0, 0]]
    assert world_costs({"name": "plain"}, agents, tasks, base_dir=tmp_path) is None


@pytest.mark.parametrize("data, refusal", [
    ({"inflation_radius": 0.2}, "'inflation_radius' needs a 'map'"),
    ({"map": "m.yaml", "costs": [[1.0]]}, "'map' or field 'costs', not both"),
    ({"map": 3}, "'map' must be the path"),
    ({"map": "m.yaml", "inflation_radius": -1}, "'inflation_radius' must be a number >= 0"),
    ({"map": "nowhere.yaml"}, "nowhere.yaml': cannot read"),
])
def test_world_costs_refuses_bad_fields(tmp_path, data, refusal):
    write_map(tmp_path, [[254, 254]])
    with pytest.raises(MapError, match=refusal):
        world_costs(data, np.array([[0.25, 0.25]]), np.array([[0.75, 0.25]]),
                    base_dir=tmp_path, where="world 'w'")


def test_a_3d_world_with_a_map_is_refused(tmp_path):
    write_map(tmp_path, [[254, 254]])
    with pytest.raises(MapError, match="maps are 2-D, but field 'agents' holds 3-D"):
        world_costs({"map": "m.yaml"}, np.array([[0.25, 0.25, 1.0]]),
                    np.array([[0.75, 0.25, 0.0]]), base_dir=tmp_path)
    with pytest.raises(MapError, match="maps are 2-D"):
        GridCosts(grid_of("..")).matrices(np.array([[0.5, 0.5, 0.0]]), np.empty((0, 3)))


def test_euclidean_costs_are_the_worlds_own_numbers():
    rng = np.random.default_rng(3)
    world = make_world(rng.uniform(0, 10, (4, 2)), rng.uniform(0, 10, (7, 2)))
    to_tasks, between = EuclideanCosts().matrices(world.agents, world.tasks)
    assert np.array_equal(to_tasks, world.agent_dist)
    assert np.array_equal(between, world.task_dist)


def test_matrix_costs_serve_the_given_matrix_with_null_unreachable():
    model = MatrixCosts([[1.0, None], [0.0, 2.5], [2.5, 0.0]], n_agents=1)
    to_tasks, between = model.matrices(np.zeros((1, 2)), np.zeros((2, 2)))
    assert to_tasks.tolist() == [[1.0, math.inf]] and between.tolist() == [[0, 2.5], [2.5, 0]]
    with pytest.raises(MapError, match="for 1 agents and 2 tasks, not 2 and 2"):
        model.matrices(np.zeros((2, 2)), np.zeros((2, 2)))
    with pytest.raises(MapError, match="1 agent rows then one row per task"):
        MatrixCosts([[1.0, 2.0]], n_agents=1)
    with pytest.raises(MapError, match=">= 0"):
        MatrixCosts([[-1.0]], n_agents=0)


# -- the cache ---------------------------------------------------------------------------

def test_an_epoch_only_searches_from_the_points_it_has_not_met():
    model = GridCosts(grid_of(WALL))
    tasks = np.array([at(r, c) for r, c in ((0, 0), (4, 6), (2, 5), (4, 0), (1, 1), (0, 6))])
    agents = np.array([at(0, 2), at(3, 4), at(4, 3)])
    first = model.matrices(agents, tasks)
    assert model.searches == len(tasks)  # tasks cover agents x tasks and tasks x tasks
    # next epoch: robots stand on three served tasks, two tasks are new
    moved, fresh = tasks[:3], np.array([at(2, 0), at(1, 6)])
    open_tasks = np.concatenate([tasks[3:], fresh])
    second = model.matrices(moved, open_tasks)
    assert model.searches == len(tasks) + len(fresh)
    assert model.matrices(moved, open_tasks)[0].tolist() == second[0].tolist()
    assert model.searches == len(tasks) + len(fresh)
    for got, want in zip((*first, *second), (*GridCosts(model.grid).matrices(agents, tasks),
                                             *GridCosts(model.grid).matrices(moved,
                                                                              open_tasks))):
        assert np.array_equal(got, want)


def test_a_table_over_its_cell_limit_starts_again_and_stays_right():
    grid = grid_of(WALL)
    model = GridCosts(grid, max_cells=4)
    points = np.array([at(0, c) for c in range(7) if c != 3])
    for agents, tasks in ((points[:1], points[1:3]), (points[3:4], points[4:])):
        to_tasks, between = model.matrices(agents, tasks)  # the second meets 3 new cells
        want = GridCosts(grid).matrices(agents, tasks)
        assert np.array_equal(to_tasks, want[0]) and np.array_equal(between, want[1])


def test_the_table_grows_past_its_first_capacity_and_stays_right():
    cells = np.zeros((12, 12), dtype=int)
    cells[2:10, 6] = 100
    model = GridCosts(make_grid(cells, 0.1))
    points = model.free_points(100, seed=1)
    for tasks in (points[10:50], points[40:]):  # 50 cells, then 100 (the first capacity is 64)
        got = model.matrices(points[:10], tasks)
        want = GridCosts(model.grid).matrices(points[:10], tasks)
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])


def test_the_map_cache_reads_a_changed_image_again(tmp_path):
    path = write_map(tmp_path, [[254, 254, 254]])
    model = map_cost_model(path)
    assert model.distance((0.25, 0.25), (1.25, 0.25)) == pytest.approx(1.0)
    write_map(tmp_path, [[254, 0, 254]])
    stamp = os.stat(tmp_path / "m.pgm").st_mtime_ns + 10**9
    os.utime(tmp_path / "m.pgm", ns=(stamp, stamp))
    again = map_cost_model(path)
    assert again is not model and again.distance((0.25, 0.25), (1.25, 0.25)) == math.inf


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 400), st.integers(0, 400)), min_size=1,
                max_size=8), st.randoms(use_true_random=False))
def test_lengths_are_the_same_float_whatever_order_their_steps_were_summed(steps, rnd):
    """What keeps robots' bids identical: a length no longer depends on the search's end."""
    summed = []
    for sides, diagonals in steps:
        moves = [1.0] * sides + [S2] * diagonals
        rnd.shuffle(moves)
        summed.append(math.fsum(moves[:len(moves) // 2]) + sum(moves[len(moves) // 2:]))
    want = [sides + diagonals * S2 for sides, diagonals in steps]
    assert canonical(np.array(summed)).tolist() == want


# -- properties against the reference ---------------------------------------------------

@st.composite
def grids_and_cells(draw):
    height, width = draw(st.integers(2, 8)), draw(st.integers(2, 8))
    cells = np.array(draw(st.lists(st.sampled_from([0, 0, 0, 100, -1]),
                                   min_size=height * width, max_size=height * width)))
    cells = cells.reshape(height, width)
    free = [tuple(rc) for rc in np.argwhere(cells == 0).tolist()]
    if len(free) < 3:
        cells[0, :3 if width >= 3 else width] = 0
        cells[1, 0] = 0
        free = [tuple(rc) for rc in np.argwhere(cells == 0).tolist()]
    picks = draw(st.lists(st.sampled_from(free), min_size=3, max_size=6))
    offsets = draw(st.lists(st.tuples(st.floats(0.01, 0.99), st.floats(0.01, 0.99)),
                            min_size=len(picks), max_size=len(picks)))
    return cells, picks, offsets


@settings(max_examples=60, deadline=None)
@given(grids_and_cells(), st.sampled_from([0.05, 0.1, 1.0]))
def test_distances_match_the_reference_and_are_a_metric(case, res):
    cells, picks, offsets = case
    model = GridCosts(make_grid(cells, res))
    points = np.array([[(c + u) * res, (r + v) * res] for (r, c), (u, v) in zip(picks, offsets)])
    to_tasks, between = model.matrices(points, points)
    assert np.array_equal(to_tasks, between) and np.array_equal(between, between.T)
    n = len(points)
    for i in range(n):
        for j in range(n):
            want = reference(cells, picks[i], picks[j]) * res
            assert between[i, j] == pytest.approx(want, rel=1e-12, abs=1e-12)
            if math.isfinite(between[i, j]):
                # each point is within half a cell diagonal of its cell's centre and the
                # path joins the centres, so it is at least the line minus a cell diagonal
                assert between[i, j] >= math.dist(points[i], points[j]) - res * S2 - 1e-12
            for k in range(n):
                if math.isfinite(between[i, k] + between[k, j]):
                    assert between[i, j] <= between[i, k] + between[k, j] + 1e-9


@settings(max_examples=40, deadline=None)
@given(grids_and_cells())
def test_paths_have_the_distance_as_length_and_stay_in_free_cells(case):
    cells, picks, _ = case
    model = GridCosts(make_grid(cells, 0.5))
    a, b = (model.grid.centre(*picks[0]), model.grid.centre(*picks[1]))
    route = model.path(a, b)
    d = model.distance(a, b)
    if not math.isfinite(d):
        assert route is None
        return
    assert route[0] == a and route[-1] == b
    assert polyline(route) == pytest.approx(d, abs=1e-9)
    assert all(model.free[model.grid.cell_of(*p)] for p in sample(route, 0.1))
