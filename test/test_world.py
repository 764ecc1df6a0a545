"""World model contract: parsing, validation errors, generator protocol."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gaca_ros.core.generate import paper_worlds, random_world, variety_worlds
from gaca_ros.core.world import (WorldError, dump_worlds, load_worlds, make_world,
                                 world_from_dict, worlds_from_json)


def test_round_trip_keeps_everything_and_unknown_keys():
    world = world_from_dict({"name": "w", "agents": [[0, 0], [1, 2]], "tasks": [[3, 4]],
                             "comm": [[1, 0]], "side": 10, "note": "kept"})
    again = worlds_from_json(dump_worlds([world]))[0]
    assert again.name == "w" and again.comm == ((0, 1),) and again.side == 10.0
    assert np.array_equal(again.agents, world.agents)
    assert again.to_dict()["note"] == "kept"


def test_single_object_or_list_and_zero_tasks():
    one = worlds_from_json(json.dumps({"agents": [[0, 0]], "tasks": []}))
    assert len(one) == 1 and one[0].n_tasks == 0 and one[0].name == "world-0"
    assert one[0].allocation_cost([[]]) == 0.0


@pytest.mark.parametrize("data, field", [
    ({"tasks": []}, "'agents' is missing"),
    ({"agents": [], "tasks": []}, "'agents' must not be empty"),
    ({"agents": [[0, 0]]}, "'tasks' is missing"),
    ({"agents": [[0, "x"]], "tasks": []}, "'agents[0]' is not numeric"),
    ({"agents": [[0, True]], "tasks": []}, "'agents[0]' is not numeric"),
    ({"agents": [[0, 0]], "tasks": [[1, float("nan")]]}, "'tasks[0]' is not finite"),
    ({"agents": [[0, 0]], "tasks": [[1, float("inf")]]}, "'tasks[0]' is not finite"),
    ({"agents": [[0, 0, 0, 0]], "tasks": []}, "'agents[0]' must be an [x, y] or [x, y, z]"),
    ({"agents": [[0, 0]], "tasks": {"a": 1}}, "'tasks' must be a list"),
    ({"agents": [[0, 0], [1, 1]], "tasks": [], "comm": [[0, 2]]}, "'comm[0]' refers"),
    ({"agents": [[0, 0], [1, 1]], "tasks": [], "comm": [[1, 1]]}, "'comm[0]' is a self-loop"),
    ({"agents": [[0, 0], [1, 1]], "tasks": [], "comm": [[0]]}, "'comm[0]' must be a pair"),
    ({"agents": [[0, 0]], "tasks": [], "side": -1}, "'side' must be a positive"),
    ({"name": 3, "agents": [[0, 0]], "tasks": []}, "'name' must be a string"),
])
def test_bad_worlds_name_world_and_field(data, field):
    data = {"name": "bad", **data} if "name" not in data else data
    with pytest.raises(WorldError) as err:
        world_from_dict(data)
    assert field in str(err.value)
    if isinstance(data["name"], str):
        assert "world 'bad'" in str(err.value)


def test_size_limits_are_configurable():
    data = {"agents": [[0, 0]] * 3, "tasks": [[1, 1]] * 5}
    with pytest.raises(WorldError, match="'tasks' has 5 > 4"):
        world_from_dict(data, max_tasks=4)
    with pytest.raises(WorldError, match="'agents' has 3 > 2"):
        world_from_dict(data, max_agents=2)


def test_file_errors_are_all_or_nothing(tmp_path):
    path = tmp_path / "w.json"
    path.write_text(json.dumps([{"agents": [[0, 0]], "tasks": []},
                                {"name": "second", "agents": [[0, 0]], "tasks": [[1]]}]))
    with pytest.raises(WorldError, match="world 'second'"):
        load_worlds(path)
    path.write_text("{not json")
    with pytest.raises(WorldError, match="not valid JSON"):
        load_worlds(path)
    with pytest.raises(WorldError, match="cannot read"):
        load_worlds(tmp_path / "missing.json")
    path.write_text(json.dumps([{"name": "a", "agents": [[0, 0]], "tasks": []}] * 2))
    with pytest.raises(WorldError, match="'a' appears more than once"):
        load_worlds(path)


def test_costs_are_open_paths():
    world = make_world([[0, 0], [10, 0]], [[3, 4], [3, 8], [10, 1]])
    assert world.route_cost(0, [0, 1]) == pytest.approx(5 + 4)
    assert world.allocation_cost([[0, 1], [2]]) == pytest.approx(10)
    with pytest.raises(ValueError):
        world.allocation_cost([[0, 1, 2]])


def test_generator_follows_the_paper_protocol():
    for k in range(30):
        world = random_world(5, seed=1, index=k)
        assert 25 <= world.side <= 55
        assert 10 <= world.n_tasks <= 20
        for pts in (world.agents, world.tasks):
            assert pts.min() >= 0 and pts.max() <= world.side
    a = random_world(7, 20, seed=3, index=2)
    b = random_world(7, 20, seed=3, index=2)
    assert np.array_equal(a.tasks, b.tasks) and a.n_tasks == 20
    assert not np.array_equal(a.tasks, random_world(7, 20, seed=3, index=3).tasks)


def test_protocol_sets():
    paper = list(paper_worlds(2, sizes=(5, 20)))
    assert [w.n_agents for w in paper] == [5, 5, 20, 20]
    assert all(40 <= w.n_tasks <= 80 for w in paper[2:])
    # a world does not depend on how many were drawn with it
    assert np.array_equal(list(paper_worlds(5, sizes=(5,)))[1].tasks, paper[1].tasks)
    variety = list(variety_worlds(1))
    assert len(variety) == 16 * 41
    assert {(w.n_agents, w.n_tasks) for w in variety} == {
        (a, t) for a in range(5, 21) for t in range(10, 51)}
    assert math.isclose(len(variety) * 5, 3280)


# -- heterogeneous fleets (docs/heterogeneous.md) ------------------------------------------

HETERO = {"name": "h1", "objective": "time",
          "agents": [[0, 0], {"position": [10, 0], "speed": 2.0, "capabilities": ["lift"],
                              "capacity": 3}],
          "tasks": [[1, 2], {"position": [9, 3], "requires": ["lift"], "duration": 4.0,
                             "window": [5.0, 60.0], "priority": 2}]}


def test_hetero_fields_defaults_and_round_trip():
    world = world_from_dict(HETERO)
    assert world.objective == "time" and not world.homogeneous
    assert world.speed.tolist() == [1.0, 2.0] and world.capacity == (None, 3)
    assert world.capabilities == (frozenset(), frozenset({"lift"}))
    assert world.requires == (frozenset(), frozenset({"lift"}))
    assert world.duration.tolist() == [0.0, 4.0] and world.priority.tolist() == [1.0, 2.0]
    assert world.window.tolist() == [[0.0, math.inf], [5.0, 60.0]]
    data = world.to_dict()
    assert data["agents"][0] == [0.0, 0.0] and data["tasks"][0] == [1.0, 2.0]
    assert data["tasks"][1] == {"position": [9.0, 3.0], "requires": ["lift"],
                                "duration": 4.0, "window": [5.0, 60.0], "priority": 2.0}
    again = worlds_from_json(dump_worlds([world]))[0]
    assert again.to_dict() == data


def test_objects_with_default_fields_become_points():
    world = world_from_dict({"agents": [{"position": [1, 2], "speed": 1, "capabilities": []}],
                             "tasks": [{"position": [3, 4], "window": [0, None]}]})
    assert world.homogeneous
    data = world.to_dict()
    assert data["agents"] == [[1.0, 2.0]] and data["tasks"] == [[3.0, 4.0]]
    assert "objective" not in data and "costs" not in data


def test_three_dimensional_worlds():
    world = world_from_dict({"agents": [[0, 0, 0]], "tasks": [[0, 3, 4], {"position": [0, 0, 1]}]})
    assert world.agents.shape == (1, 3) and world.agent_dist[0].tolist() == [5.0, 1.0]


def test_explicit_costs_replace_straight_lines():
    world = world_from_dict({"agents": [[0, 0], [5, 5]], "tasks": [[1, 0], [2, 0]],
                             "costs": [[7, None], [1, 2], [0, 3], [3, 0]]})
    assert world.agent_dist.tolist() == [[7.0, math.inf], [1.0, 2.0]]
    assert world.task_dist.tolist() == [[0.0, 3.0], [3.0, 0.0]]
    assert world.route_cost(0, [0, 1]) == 10.0 and not world.homogeneous
    assert world.to_dict()["costs"][0] == [7.0, None]
    finite = world_from_dict({"agents": [[0, 0]], "tasks": [[1, 0]], "costs": [[4], [0]]})
    assert finite.homogeneous and finite.route_cost(0, [0]) == 4.0


@pytest.mark.parametrize("change, field", [
    ({"objective": "fastest"}, "'objective' must be one of distance, time, makespan"),
    ({"agents": [{"position": [0, 0], "capabilities": [3]}]}, "'agents[0].capabilities[0]'"),
    ({"agents": [{"position": [0, 0], "capabilities": "lift"}]}, "'agents[0].capabilities'"),
    ({"agents": [{"position": [0, 0], "speed": 0}]}, "'agents[0].speed' must be positive"),
    ({"agents": [{"position": [0, 0], "speed": -1}]}, "'agents[0].speed' must be positive"),
    ({"agents": [{"position": [0, 0], "capacity": 0}]}, "'agents[0].capacity' must be a pos"),
    ({"agents": [{"position": [0, 0], "capacity": 1.5}]}, "'agents[0].capacity'"),
    ({"agents": [{"position": [0, 0], "capacity": True}]}, "'agents[0].capacity'"),
    ({"agents": [{"speed": 2}]}, "'agents[0].position' is missing"),
    ({"agents": [{"position": [0, 0], "sped": 2}]}, "'agents[0].sped' is not one of"),
    ({"tasks": [{"position": [0, 0], "window": [5, 1]}]}, "'tasks[0].window' ends (1)"),
    ({"tasks": [{"position": [0, 0], "window": [5]}]}, "'tasks[0].window' must be"),
    ({"tasks": [{"position": [0, 0], "window": [None, 3]}]}, "'tasks[0].window[0]'"),
    ({"tasks": [{"position": [0, 0], "duration": -1}]}, "'tasks[0].duration' must be at"),
    ({"tasks": [{"position": [0, 0], "priority": float("nan")}]}, "'tasks[0].priority'"),
    ({"tasks": [{"position": [0, 0], "requires": [""]}]}, "'tasks[0].requires[0]'"),
    ({"tasks": [[0, 0, 0]]}, "mix 2-D and 3-D"),
    ({"costs": [[1]]}, "'costs' must be a list of 2 rows"),
    ({"costs": [[1], [1, 2]]}, "'costs[1]' must hold 1"),
    ({"costs": [[-1], [0]]}, "'costs[0][0]' must be at least 0"),
    ({"costs": [["x"], [0]]}, "'costs[0][0]' is not numeric"),
    ({"costs": [[1], [2]]}, "'costs[1][0]' must be 0"),
])
def test_bad_hetero_fields_are_named(change, field):
    data = {"name": "bad", "agents": [[0, 0]], "tasks": [[1, 1]], **change}
    with pytest.raises(WorldError) as err:
        world_from_dict(data)
    assert field in str(err.value) and "world 'bad'" in str(err.value)
