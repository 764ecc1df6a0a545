"""GACA and CBBA under faults in the simulator: dropout, restart, late start, partitions, loss.

Every test runs GACA and CBBA with both scores: the fault model is the simulator's, not an
algorithm's, and a baseline that cannot survive it would make no fair comparison.
"""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gaca_ros.core.generate import random_world
from gaca_ros.core.metrics import allocation_problems
from gaca_ros.core.simulator import Faults, simulate

WORLD = random_world(8, seed=3, index=1)

#: (algorithm, options) of every algorithm under test, with readable ids.
RUNS = {"gaca": ("gaca", {}), "cbba-minsum": ("cbba", {"score": "minsum"}),
        "cbba-discounted": ("cbba", {"score": "discounted"})}


@pytest.fixture(params=list(RUNS), scope="module")
def run(request):
    """``simulate`` bound to one algorithm and its options."""
    algorithm, options = RUNS[request.param]
    return lambda world=WORLD, **kw: simulate(world, algorithm, options=options, **kw)


def assert_sound(result, world=WORLD):
    assert result.converged, result.reason
    assert allocation_problems(world, result.routes) == []
    assert result.cost == pytest.approx(world.allocation_cost(result.routes))


def test_a_killed_robot_is_released_and_named(run):
    result = run(faults=Faults(kill={2: 3}))
    assert_sound(result)
    assert result.extra["lost"] == [2] and result.routes[2] == []


def test_a_quick_restart_rejoins_without_anyone_noticing(run):
    clean = run()
    result = run(faults=Faults(kill={2: 3}, restart={2: 6}))
    assert_sound(result)
    assert result.routes == clean.routes and "lost" not in result.extra


def test_a_robot_restarted_after_being_released_is_readmitted(run):
    result = run(faults=Faults(kill={2: 2}, restart={2: 40}))
    assert_sound(result)
    assert "lost" not in result.extra and result.iterations > 40


def test_a_robot_that_starts_late_catches_up(run):
    clean = run()
    result = run(faults=Faults(kill={5: 1}, restart={5: 8}))
    assert_sound(result)
    assert result.routes == clean.routes


def test_a_short_link_cut_only_delays(run):
    clean = run(topology="line")
    result = run(topology="line", faults=Faults(cut=[(3, 4, 2, 8)]))
    assert_sound(result)
    assert result.routes == clean.routes and result.iterations > clean.iterations


def test_a_long_partition_heals_into_one_allocation(run):
    result = run(topology="line", faults=Faults(cut=[(3, 4, 2, 150)]))
    assert_sound(result)
    assert "lost" not in result.extra


def test_a_partition_by_dead_robots_is_reported(run):
    result = run(topology="line", faults=Faults(kill={3: 2}))
    assert not result.converged and "split into 2 groups" in result.reason


def test_every_robot_but_one_dies(run):
    faults = Faults(kill={k: 2 for k in range(1, 8)})
    result = run(faults=faults)
    assert_sound(result)
    assert result.extra["lost"] == list(range(1, 8))
    assert sorted(result.routes[0]) == list(range(WORLD.n_tasks))


@pytest.mark.parametrize("seed", [9, 1])
def test_a_survivor_outside_the_live_set_carries_on_alone(run, seed):
    # the cut makes 1 and 2 declare each other lost; 2 adopts lists without itself, then
    # every robot it could rejoin through dies
    world = random_world(4, seed=seed)
    result = run(world, faults=Faults(kill={1: 24, 3: 20, 0: 22}, cut=[(2, 1, 2, 42)]))
    assert_sound(result, world)
    assert result.extra["lost"] == [0, 1, 3]
    assert sorted(result.routes[2]) == list(range(world.n_tasks))


def test_a_healed_partition_is_not_over_until_the_isolated_robot_rejoins(run):
    # star: robot 5 alone for 60 rounds releases everyone; after the heal the hub adopts
    # the smaller-digest lists without itself, which is not yet convergence
    world = random_world(6, seed=44)
    result = run(world, topology="star", faults=Faults(cut=[(0, 5, 4, 63)]))
    assert_sound(result, world)
    assert "lost" not in result.extra


@pytest.mark.parametrize("loss", [0.1, 0.3])
@pytest.mark.parametrize("topology", ["full", "ring"])
def test_loss_on_many_worlds_always_ends_conflict_free(run, loss, topology):
    for k in range(12):
        world = random_world(6 + k % 10, seed=21, index=k)
        assert_sound(run(world, loss=loss, topology=topology, seed=k), world)


@pytest.mark.parametrize("topology", ["full", "ring"])
def test_late_out_of_order_messages_still_end_conflict_free(run, topology):
    slower = 0
    for k in range(8):
        world = random_world(5 + k, seed=31, index=k)
        clean = run(world, topology=topology)
        late = run(world, topology=topology, delay=0.3, loss=0.1, seed=k)
        assert_sound(late, world)
        slower += late.iterations > clean.iterations
    assert slower >= 4  # the delays really happened


def test_delay_and_loss_are_probabilities():
    for bad in ({"delay": 1.0}, {"delay": -0.1}, {"loss": 1.0}):
        with pytest.raises(ValueError, match="must be in"):
            simulate(WORLD, "gaca", **bad)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10**6), data=st.data())
def test_random_fault_schedules_never_lose_a_task(run, seed, data):
    world = random_world(data.draw(st.integers(2, 8)), seed=seed)
    n = world.n_agents
    victims = data.draw(st.lists(st.integers(0, n - 1), max_size=n - 1, unique=True))
    kill = {v: data.draw(st.integers(1, 30)) for v in victims}
    restart = {v: kill[v] + data.draw(st.integers(1, 60)) for v in victims
               if data.draw(st.booleans())}
    topology = data.draw(st.sampled_from(["full", "line", "ring", "star"]))
    loss = data.draw(st.sampled_from([0.0, 0.1, 0.3]))
    result = run(world, faults=Faults(kill=kill, restart=restart),
                 topology=topology, loss=loss, seed=seed)
    if result.reason and "cannot reach each other" in result.reason:
        assert not result.converged  # the dead split the survivors: said, not hidden
        return
    assert_sound(result, world)
    assert result.extra.get("lost", []) == sorted(set(kill) - set(restart))
