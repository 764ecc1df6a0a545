"""Cluster first, route second: k-means clusters, Hungarian matching, refined routes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gaca_ros.cli import main
from gaca_ros.core.generate import random_world
from gaca_ros.core.metrics import allocation_problems
from gaca_ros.core.refine import refine_route
from gaca_ros.core.world import dump_worlds, make_world
from gaca_ros.oracle import solve_brute_force
from gaca_ros.oracle.cluster import kmeans, solve_cluster
from gaca_ros.service import RunSettings, parse_label, solve_world


def test_kmeans_finds_separated_blobs_and_is_seeded():
    rng = np.random.default_rng(0)
    blobs = np.vstack([rng.normal(c, 0.3, (20, 2)) for c in ((0, 0), (10, 0), (5, 9))])
    labels = kmeans(blobs, 3, seed=4)
    assert sorted(np.bincount(labels).tolist()) == [20, 20, 20]
    assert all(len(set(labels[20 * b:20 * b + 20].tolist())) == 1 for b in range(3))
    assert np.array_equal(kmeans(blobs, 3, seed=4), labels)


def test_each_cluster_goes_to_the_robot_it_costs_least():
    # two robots, each beside the far end of the other's nearest cluster: a greedy
    # nearest-cluster choice would cross them, the matching must not
    world = make_world([[0.0, 0.0], [20.0, 0.0]],
                       [[1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [17.0, 0.0], [18.0, 0.0],
                        [19.0, 0.0]])
    result = solve_cluster(world, seed=0)
    assert result.routes == [[0, 1, 2], [5, 4, 3]]
    assert result.cost == pytest.approx(6.0)
    assert result.extra["centralized"] is True and result.extra["optimal"] is False


@pytest.mark.parametrize("agents, tasks", [(5, None), (8, None), (20, 60), (6, 3)])
def test_a_valid_deterministic_allocation_with_refined_routes(agents, tasks):
    world = random_world(agents, tasks, seed=9, index=1)
    result = solve_cluster(world, seed=2)
    assert not allocation_problems(world, result.routes)
    assert sum(1 for r in result.routes if r) == min(agents, world.n_tasks)
    assert solve_cluster(world, seed=2).routes == result.routes
    for robot, route in enumerate(result.routes):  # already at refine's fixed point
        assert refine_route(world, robot, route) == route
    assert result.cost == pytest.approx(world.allocation_cost(result.routes))


def test_never_below_the_optimum():
    for index in range(3):
        world = random_world(3, 6, seed=5, index=index)
        assert solve_cluster(world).cost >= solve_brute_force(world).cost - 1e-9


def test_empty_worlds_and_bad_seeds():
    assert solve_cluster(make_world([[0.0, 0.0], [1.0, 1.0]], [])).routes == [[], []]
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="seed"):
            solve_cluster(make_world([[0.0, 0.0]], [[1.0, 1.0]]), seed=bad)


def test_a_centralized_label_of_gaca_solve(tmp_path, capsys):
    assert parse_label("cluster").algorithm == "cluster"
    world = random_world(4, 10, seed=3, index=0)
    assert solve_world(world, "cluster", RunSettings(seed=1)).routes == \
        solve_cluster(world, seed=1).routes
    path = tmp_path / "w.json"
    path.write_text(dump_worlds([world]))
    assert main(["solve", str(path), "--algorithm", "cluster"]) == 0
    line = json.loads(capsys.readouterr().out)
    assert line["algorithm"] == "cluster" and line["centralized"] is True
    assert main(["solve", str(path), "--algorithm", "cluster", "--refine"]) == 2
