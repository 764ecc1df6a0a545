"""GACA preprocessing Steps 1-4 on hand-built worlds, plus properties on random ones."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gaca_ros.core.gaca.config import GacaConfig
from gaca_ros.core.generate import random_world
from gaca_ros.core.gaca.grouping import (cut_at_starts, group_tasks, nearest_neighbor_edges,
                                         open_loops, paths_from_edges, resolve_conflicts)
from gaca_ros.core.simulator import simulate


def dist_of(points) -> np.ndarray:
    pts = np.asarray(points, dtype=float)
    return np.sqrt(((pts[:, None] - pts[None]) ** 2).sum(-1))


def test_step1_mutual_neighbours_merge_and_ties_go_to_lowest_index():
    # a unit square: every corner has two neighbours at distance 1
    dist = dist_of([(0, 0), (1, 0), (1, 1), (0, 1)])
    assert nearest_neighbor_edges(dist) == {(0, 1), (1, 2), (0, 3)}
    assert group_tasks(dist) == [[2, 1, 0, 3]]


def test_step2_star_resolves_conflicts_by_heaviest_edge_and_reroutes():
    # centre 0 with four leaves at distances 1, 2, 3, 4: every leaf picks the centre
    dist = dist_of([(0, 0), (1, 0), (0, 2), (-3, 0), (0, -4)])
    edges = nearest_neighbor_edges(dist)
    assert edges == {(0, 1), (0, 2), (0, 3), (0, 4)}
    resolved = resolve_conflicts(edges, dist)
    # 0-4 removed, 4 rerouted to the nearest degree-one task (1); then 0-3 removed and
    # 3 rerouted to the nearest degree-one task (2)
    assert resolved == {(0, 1), (0, 2), (1, 4), (2, 3)}
    assert paths_from_edges(5, resolved) == [[3, 2, 0, 1, 4]]


def test_step2_leaves_an_isolated_task_alone_when_no_endpoint_exists():
    # two tasks only, both picking each other: a single edge, nothing to resolve
    dist = dist_of([(0, 0), (5, 0)])
    assert resolve_conflicts(nearest_neighbor_edges(dist), dist) == {(0, 1)}


def test_step3_opens_a_triangle_loop_at_its_heaviest_edge():
    dist = dist_of([(0, 0), (4, 0), (0, 3)])  # sides 4, 3, 5
    loop = {(0, 1), (1, 2), (0, 2)}
    opened = open_loops(loop, dist)
    assert opened == {(0, 1), (0, 2)}  # the 5-long edge 1-2 is gone
    assert paths_from_edges(3, opened) == [[1, 0, 2]]
    # the full pipeline on the same triangle yields one simple path as well
    assert group_tasks(dist) == [[1, 0, 2]]


def test_step4_orders_groups_and_handles_singletons_and_empty():
    dist = dist_of([(0, 0), (100, 0), (1, 0), (100, 1)])
    assert group_tasks(dist) == [[0, 2], [1, 3]]
    assert group_tasks(dist_of([(3, 3)])) == [[0]]
    assert group_tasks(np.zeros((0, 0))) == []


def test_coincident_tasks_form_a_deterministic_group():
    dist = dist_of([(1, 1), (1, 1), (1, 1), (5, 5)])
    first = group_tasks(dist)
    assert first == group_tasks(dist)
    assert sorted(t for g in first for t in g) == [0, 1, 2, 3]


points = st.lists(st.tuples(st.integers(0, 12), st.integers(0, 12)), min_size=1, max_size=40)


@settings(max_examples=200, deadline=None)
@given(points)
def test_groups_are_simple_paths_covering_every_task_once(pts):
    dist = dist_of(pts)
    edges = open_loops(resolve_conflicts(nearest_neighbor_edges(dist), dist), dist)
    degree = np.zeros(len(pts), dtype=int)
    for a, b in edges:
        degree[a] += 1
        degree[b] += 1
    assert degree.max(initial=0) <= 2
    groups = group_tasks(dist)
    flat = [t for g in groups for t in g]
    assert sorted(flat) == list(range(len(pts)))
    for group in groups:  # consecutive tasks are joined by a kept edge: a path, no jumps
        for a, b in zip(group, group[1:]):
            assert (min(a, b), max(a, b)) in edges
    assert groups == group_tasks(dist)


def test_agent_aware_grouping_cuts_where_a_robot_starts_between_two_tasks():
    # tasks on a line 0 - 1 - 2 - 3 with gaps of 2; a robot at x = 3 sits between 1 and 2
    tasks = np.array([(0.0, 0.0), (2.0, 0.0), (4.0, 0.0), (6.0, 0.0)])
    dist = dist_of(tasks)
    starts = np.sqrt(((np.array([(3.0, 0.5)])[:, None] - tasks[None]) ** 2).sum(-1))
    assert group_tasks(dist) == [[0, 1, 2, 3]]
    assert cut_at_starts({(0, 1), (1, 2), (2, 3)}, dist, starts) == {(0, 1), (2, 3)}
    assert group_tasks(dist, starts) == [[0, 1], [2, 3]]
    # a robot off to the side (outside every edge's lune) cuts nothing
    far = np.sqrt(((np.array([(3.0, 5.0)])[:, None] - tasks[None]) ** 2).sum(-1))
    assert group_tasks(dist, far) == [[0, 1, 2, 3]]
    assert cut_at_starts(set(), dist, starts) == set()


def test_agent_aware_grouping_runs_gaca_to_a_valid_allocation():
    for index in range(3):
        world = random_world(8, seed=41, index=index)
        result = simulate(world, "gaca", options={"grouping": "agents"})
        assert result.converged, result.reason
    with pytest.raises(ValueError, match="grouping"):
        GacaConfig(grouping="robots")  # type: ignore[arg-type]
