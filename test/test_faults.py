"""GACA under faults in the simulator: dropout, restart, late start, partitions, loss."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gaca_ros.core.generate import random_world
from gaca_ros.core.metrics import allocation_problems
from gaca_ros.core.simulator import Faults, simulate

WORLD = random_world(8, seed=3, index=1)


def assert_sound(result, world=WORLD):
    assert result.converged, result.reason
    assert allocation_problems(world, result.routes) == []
    assert result.cost == pytest.approx(world.allocation_cost(result.routes))


def test_a_killed_robot_is_released_and_named():
    result = simulate(WORLD, "gaca", faults=Faults(kill={2: 3}))
    assert_sound(result)
    assert result.extra["lost"] == [2] and result.routes[2] == []


def test_a_quick_restart_rejoins_without_anyone_noticing():
    clean = simulate(WORLD, "gaca")
    result = simulate(WORLD, "gaca", faults=Faults(kill={2: 3}, restart={2: 6}))
    assert_sound(result)
    assert result.routes == clean.routes and "lost" not in result.extra


def test_a_robot_restarted_after_being_released_is_readmitted():
    result = simulate(WORLD, "gaca", faults=Faults(kill={2: 2}, restart={2: 40}))
    assert_sound(result)
    assert "lost" not in result.extra and result.iterations > 40


def test_a_robot_that_starts_late_catches_up():
    clean = simulate(WORLD, "gaca")
    result = simulate(WORLD, "gaca", faults=Faults(kill={5: 1}, restart={5: 8}))
    assert_sound(result)
    assert result.routes == clean.routes


def test_a_short_link_cut_only_delays():
    clean = simulate(WORLD, "gaca", topology="line")
    result = simulate(WORLD, "gaca", topology="line", faults=Faults(cut=[(3, 4, 2, 8)]))
    assert_sound(result)
    assert result.routes == clean.routes and result.iterations > clean.iterations


def test_a_long_partition_heals_into_one_allocation():
    result = simulate(WORLD, "gaca", topology="line", faults=Faults(cut=[(3, 4, 2, 150)]))
    assert_sound(result)
    assert "lost" not in result.extra


def test_a_partition_by_dead_robots_is_reported():
    result = simulate(WORLD, "gaca", topology="line", faults=Faults(kill={3: 2}))
    assert not result.converged and "split into 2 groups" in result.reason


def test_every_robot_but_one_dies():
    faults = Faults(kill={k: 2 for k in range(1, 8)})
    result = simulate(WORLD, "gaca", faults=faults)
    assert_sound(result)
    assert result.extra["lost"] == list(range(1, 8))
    assert sorted(result.routes[0]) == list(range(WORLD.n_tasks))


@pytest.mark.parametrize("loss", [0.1, 0.3])
@pytest.mark.parametrize("topology", ["full", "ring"])
def test_loss_on_many_worlds_always_ends_conflict_free(loss, topology):
    for k in range(12):
        world = random_world(6 + k % 10, seed=21, index=k)
        assert_sound(simulate(world, "gaca", loss=loss, topology=topology, seed=k), world)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10**6), data=st.data())
def test_random_fault_schedules_never_lose_a_task(seed, data):
    world = random_world(data.draw(st.integers(2, 8)), seed=seed)
    n = world.n_agents
    victims = data.draw(st.lists(st.integers(0, n - 1), max_size=n - 1, unique=True))
    kill = {v: data.draw(st.integers(1, 30)) for v in victims}
    restart = {v: kill[v] + data.draw(st.integers(1, 60)) for v in victims
               if data.draw(st.booleans())}
    topology = data.draw(st.sampled_from(["full", "line", "ring", "star"]))
    loss = data.draw(st.sampled_from([0.0, 0.1, 0.3]))
    result = simulate(world, "gaca", faults=Faults(kill=kill, restart=restart),
                      topology=topology, loss=loss, seed=seed)
    if result.reason and "cannot reach each other" in result.reason:
        assert not result.converged  # the dead split the survivors: said, not hidden
        return
    assert_sound(result, world)
    assert result.extra.get("lost", []) == sorted(set(kill) - set(restart))
