"""Online rules of heterogeneous fleets: capabilities, durations, speeds, capacity, windows.

Hand-built scenarios where one rule decides what happens, run by the product's fleet
(``gaca``: until GACA honours heterogeneous worlds, its epochs are solved by the schedule
allocator) and by the greedy dispatcher, plus the scenario contract's validation.
"""

from __future__ import annotations

import json
import math

import pytest

from gaca_ros.core.generate import hetero_world
from gaca_ros.core.online.epoch import epoch_world, plain_epoch
from gaca_ros.core.online.generate import hetero_scenario, random_scenario
from gaca_ros.core.online.robot import OnlineRobot, StartReport
from gaca_ros.core.online.scenario import (Profile, ScenarioError, Task, dump_scenarios,
                                           scenario_from_dict, scenario_from_json)
from gaca_ros.core.online.sim import hindsight_world, run_online, summarize
from gaca_ros.core.schedule import allocation_problems

METHODS = ("gaca", "greedy")


def scenario(robots, tasks, events=(), objective="distance", name="hetero-hand"):
    return scenario_from_dict({"name": name, "objective": objective, "robots": list(robots),
                               "tasks": list(tasks), "events": list(events)})


def _done(run):
    return {e["task"]: (e["robot"], e["time"]) for e in run.events if e["event"] == "done"}


@pytest.mark.parametrize("method", METHODS)
def test_a_task_nobody_can_do_is_unassignable_until_a_capable_robot_joins(method):
    s = scenario([{"id": 0, "start": [0, 0]}],
                 [{"id": "plain", "position": [3, 0]},
                  {"id": "cold", "position": [5, 5], "requires": ["cold"]}],
                 [{"time": 10.0, "join": {"id": 7, "start": [6, 6], "capabilities": ["cold"]}}])
    run = run_online(s, method)
    reports = [e for e in run.events if e["event"] == "unassignable"]
    assert reports and reports[0]["task"] == "cold"
    assert reports[0]["reason"] == "no robot has 'cold'" and reports[0]["time"] < 10.0
    done = _done(run)
    assert done["plain"][0] == 0 and done["cold"][0] == 7 and done["cold"][1] >= 10.0
    figures = summarize(run)
    assert figures["lost"] == [] and figures["unassignable"] == {}
    assert figures["capability_violations"] == [] and figures["duplicated"] == 0


@pytest.mark.parametrize("method", METHODS)
def test_a_task_nobody_ever_can_do_is_reported_and_the_run_ends(method):
    s = scenario([{"id": 0, "start": [0, 0], "capabilities": ["lift"]}],
                 [{"id": "a", "position": [1, 0]},
                  {"id": "both", "position": [2, 2], "requires": ["lift", "cold"]}])
    run = run_online(s, method)
    figures = summarize(run)
    assert figures["unassignable"] == {"both": "no robot has 'cold'"}
    assert figures["lost"] == [] and figures["done"] == 1
    assert run.end_time < 30.0  # not the deadline: nothing could change any more


@pytest.mark.parametrize("method", METHODS)
def test_done_comes_after_the_window_opens_and_the_duration(method):
    s = scenario([{"id": 0, "start": [0, 0]}],
                 [{"id": "work", "position": [3, 4], "duration": 2.5},
                  {"id": "late", "position": [3, 0], "window": [20.0, None], "duration": 1.0}],
                 objective="time")
    run = run_online(s, method)
    done = _done(run)
    path = run.bodies[0].path
    arrived = {(x, y): t for t, x, y in reversed(path)}  # first time at each point
    # drives 5 to 'work', works 2.5 there; then 4 to 'late', waits for 20 and works 1
    assert done["work"][1] == pytest.approx(arrived[(3.0, 4.0)] + 2.5)
    assert arrived[(3.0, 0.0)] < 20.0 and done["late"][1] == pytest.approx(21.0)
    leaving = min(t for t, x, y in path if t > arrived[(3.0, 4.0)] and (x, y) != (3.0, 4.0))
    assert leaving > done["work"][1] - 1e-9  # it held at the task until the finish


@pytest.mark.parametrize("method", METHODS)
def test_a_robot_drives_at_its_own_speed(method):
    s = scenario([{"id": 0, "start": [0, 0], "speed": 2.5}],
                 [{"id": "far", "position": [30, 40]}])
    run = run_online(s, method)
    (set_off,) = [e["time"] for e in run.events if e["event"] == "started"]
    assert _done(run)["far"] == (0, pytest.approx(set_off + 20.0))  # 50 at 2.5


@pytest.mark.parametrize("method", METHODS)
def test_the_faster_robot_takes_the_far_task_when_time_counts(method):
    s = scenario([{"id": 0, "start": [0, 0]}, {"id": 1, "start": [0, 1], "speed": 4.0}],
                 [{"id": "far", "position": [40, 0]}], objective="time")
    assert _done(run_online(s, method))["far"][0] == 1


@pytest.mark.parametrize("method", METHODS)
def test_capacity_bounds_the_tasks_a_robot_holds_at_once(method):
    # robot 0 is next to all three but holds one at a time; robot 1 is far and may hold
    # any number: capacity splits the work, and what waits for room is still done
    s = scenario([{"id": 0, "start": [0, 0], "capacity": 1}, {"id": 1, "start": [50, 0]}],
                 [{"id": f"t{k}", "position": [k + 1.0, 0]} for k in range(3)])
    run = run_online(s, method)
    held: dict[int, set[str]] = {0: set(), 1: set()}
    peak = 0
    for e in run.events:
        if e["event"] == "assigned":
            for robot in held:
                held[robot].discard(e["task"])
            held[e["robot"]].add(e["task"])
        elif e["event"] == "done":
            held[e["robot"]].discard(e["task"])
        peak = max(peak, len(held[0]))
    assert peak == 1
    figures = summarize(run)
    assert figures["done"] == 3 and figures["lost"] == [] and figures["duplicated"] == 0


def test_a_single_robot_of_capacity_one_does_every_task_in_turn():
    s = scenario([{"id": 0, "start": [0, 0], "capacity": 1}],
                 [{"id": f"t{k}", "position": [k + 1.0, 0]} for k in range(4)])
    for method in METHODS:
        figures = summarize(run_online(s, method))
        assert figures["done"] == 4 and figures["lost"] == [], method


def test_the_time_objective_online_is_priority_times_finish_less_release():
    s = scenario([{"id": 0, "start": [0, 0]}],
                 [{"id": "a", "position": [3, 4], "priority": 2},
                  {"id": "b", "position": [3, 0], "release": 1.0}], objective="time")
    figures = summarize(run_online(s, "greedy"))
    done = {e["task"]: e["time"] for e in run_online(s, "greedy").events
            if e["event"] == "done"}
    assert figures["objective"] == "time"
    assert figures["cost"] == pytest.approx(2 * done["a"] + (done["b"] - 1.0))


def test_generated_runs_never_break_a_capability_and_lose_nothing():
    for index in range(3):
        s = hetero_scenario(5, seed=3, index=index, kills=1, joins=1)
        for method in METHODS:
            figures = summarize(run_online(s, method))
            assert figures["capability_violations"] == [], (s.name, method)
            assert figures["lost"] == [] and figures["duplicated"] == 0, (s.name, method)
            assert figures["objective"] == s.objective


def test_epoch_worlds_count_from_the_first_free_robot_and_keep_every_rule():
    busy = StartReport(0, (0.0, 0.0), ("k",), (), ready=14.0, profile=Profile(2.0))
    idle = StartReport(1, (5.0, 0.0), (), (), ready=10.0,
                       profile=Profile(1.0, frozenset({"lift"}), 2))
    tasks = [Task("a", (4.0, 0.0), window=(12.0, 30.0), duration=1.0),
             Task("b", (6.0, 0.0), requires=frozenset({"lift"}))]
    world = epoch_world((3, 1), [busy, idle], tasks, "time")
    assert not plain_epoch([busy, idle], tasks, "time")
    assert world.window.tolist() == [[2.0, 20.0], [0.0, math.inf]]
    # robot 0 is free 4 s late: 8 of its (speed 2) distance on top of its 4 to 'a'
    assert world.agent_dist[0].tolist() == [12.0, 14.0]
    assert world.capacity == (None, 2) and world.capabilities[1] == {"lift"}
    assert allocation_problems(world, [[1], []]) == ["robot 0 lacks 'lift' for task 1"]
    plain = epoch_world((3, 1), [busy, StartReport(1, (5.0, 0.0), (), ())],
                        [Task("c", (1.0, 1.0))])
    assert plain.homogeneous and plain.agent_dist[0, 0] == pytest.approx(math.sqrt(2))


def test_a_robot_is_done_only_after_the_work():
    robot = OnlineRobot(0, (0.0, 0.0))
    robot.task_released(Task("w", (0.0, 0.0), duration=3.0), 0.0)
    robot._set_route(["w"], 0.0)
    robot.pose((0.0, 0.0), 1.0)
    assert robot.route() == ["w"] and robot.work_finish() == 4.0
    assert robot.expected_finishes(2.0) == {"w": 4.0}
    robot.pose((0.0, 0.0), 4.0)
    assert robot.route() == [] and [e["time"] for e in robot.drain_events()
                                    if e["event"] == "done"] == [4.0]


# --------------------------------------------------------------------- contract

def test_hetero_fields_round_trip_and_joins_bring_their_profile():
    data = {"name": "h", "objective": "makespan", "speed": 1.5,
            "robots": [{"id": 0, "start": [0, 0]},
                       {"id": 1, "start": [1, 1], "speed": 2.0, "capabilities": ["lift"],
                        "capacity": 2}],
            "tasks": [{"id": "a", "position": [1, 2], "release": 0.0},
                      {"id": "b", "position": [3, 4], "release": 2.0, "requires": ["lift"],
                       "duration": 4.0, "window": [5.0, None], "priority": 2.0}],
            "events": [{"time": 3.0, "join": {"id": 5, "start": [2, 2],
                                              "capabilities": ["cold"]}}]}
    s = scenario_from_dict(data)
    assert s.profile(0) == Profile(1.5) and s.profile(1) == Profile(2.0, frozenset({"lift"}), 2)
    assert s.profile(5) == Profile(1.5, frozenset({"cold"}))
    assert s.task_by_id["b"].window == (5.0, math.inf) and not s.homogeneous
    again = scenario_from_json(dump_scenarios([s]))
    assert again == s and again.to_dict() == s.to_dict()
    world = hindsight_world(s)
    assert world.objective == "makespan" and world.n_agents == 2 and world.duration[1] == 4.0


def test_a_paper_scenario_reads_and_writes_as_before():
    s = random_scenario(5, seed=2, index=1, kills=1, joins=1)
    assert s.homogeneous and not s.profiles
    text = dump_scenarios([s])
    assert not {"objective", "capabilities", "requires", "duration", "window"} & set(
        key for line in [json.loads(text)] for part in (line, *line["robots"], *line["tasks"])
        for key in part)
    assert scenario_from_json(text) == s


@pytest.mark.parametrize("change, field", [
    ({"objective": "fastest"}, "'objective'"),
    ({"robots": [{"id": 0, "start": [0, 0], "speed": 0}]}, "'robots[0].speed'"),
    ({"robots": [{"id": 0, "start": [0, 0], "capabilities": "lift"}]},
     "'robots[0].capabilities'"),
    ({"robots": [{"id": 0, "start": [0, 0], "capabilities": [3]}]},
     "'robots[0].capabilities[0]'"),
    ({"robots": [{"id": 0, "start": [0, 0], "capacity": 0}]}, "'robots[0].capacity'"),
    ({"tasks": [{"id": "a", "position": [0, 0], "duration": -1}]}, "'tasks[0].duration'"),
    ({"tasks": [{"id": "a", "position": [0, 0], "window": [5, 2]}]}, "'tasks[0].window'"),
    ({"tasks": [{"id": "a", "position": [0, 0], "window": [5]}]}, "'tasks[0].window'"),
    ({"tasks": [{"id": "a", "position": [0, 0], "priority": -2}]}, "'tasks[0].priority'"),
    ({"tasks": [{"id": "a", "position": [0, 0], "requires": [""]}]},
     "'tasks[0].requires[0]'"),
    ({"events": [{"time": 1, "join": {"id": 4, "start": [0, 0], "speed": -1}}]},
     "'events[0].join.speed'"),
])
def test_bad_hetero_fields_are_refused_naming_the_field(change, field):
    data = {"name": "bad", "robots": [{"id": 0, "start": [0, 0]}],
            "tasks": [{"id": "a", "position": [1, 1]}], **change}
    with pytest.raises(ScenarioError, match=field.replace("[", r"\[").replace("]", r"\]")):
        scenario_from_dict(data)


def test_generated_hetero_scenarios_are_seeded_and_documented():
    a, b = hetero_scenario(10, seed=4, index=2), hetero_scenario(10, seed=4, index=2)
    assert a == b and a.name == "hetero-makespan-a10-s4-0002" and a.objective == "makespan"
    base = random_scenario(10, seed=4, index=2)
    assert [t.position for t in a.tasks] == [t.position for t in base.tasks]
    assert [t.release for t in a.tasks] == [t.release for t in base.tasks]
    profiles = [a.profile(r) for r, _ in a.robots]
    assert all(0.5 <= p.speed <= 1.5 for p in profiles)
    assert all(p.capacity is None or 2 <= p.capacity <= 4 for p in profiles)
    held = set().union(*(p.capabilities for p in profiles))
    assert {"lift", "cold"} <= held
    windowed = [t for t in a.tasks if math.isfinite(t.window[1])]
    assert windowed and all(t.release <= t.window[0] <= t.release + 30 for t in windowed)


def test_the_schedule_allocator_keeps_a_feasible_previous_plan_when_it_is_better():
    from gaca_ros.core.online.epoch import incumbent, schedule_allocator
    from gaca_ros.core.schedule import allocation_key

    reports = [StartReport(0, (0.0, 0.0), (), (), plan=("x", "gone", "y")),
               StartReport(1, (10.0, 0.0), (), (), plan=("y", "z"),
                           profile=Profile(1.0, frozenset({"lift"})))]
    tasks = [Task(t, p, requires=frozenset({"lift"}) if t == "z" else frozenset())
             for t, p in (("x", (1.0, 0.0)), ("y", (9.0, 0.0)), ("z", (11.0, 0.0)))]
    assert incumbent(reports, ["x", "y", "z"]) == [[0, 1], [2]]  # 'y' once; 'gone' is done
    world = epoch_world((1, 0), reports, tasks, "time")
    fresh = [schedule_allocator(world, k).route() for k in range(2)]
    again = epoch_world((2, 0), reports, tasks, "time")
    warm = [schedule_allocator(again, k, incumbent(reports, ["x", "y", "z"])).route()
            for k in range(2)]
    assert allocation_problems(again, warm) == []
    assert allocation_key(again, warm) <= allocation_key(world, fresh)


# ------------------------------------------------------------------------- wire

def test_task_fields_profiles_plans_and_finishes_cross_the_wire():
    from gaca_ros.wire import fleet as wire

    task = Task("w", (1.0, 2.0), requires=frozenset({"lift"}), duration=3.0,
                window=(4.0, math.inf), priority=2.0)
    (back,) = wire.decode_tasks(wire.encode_tasks([task]), now=7.0)
    assert back == Task("w", (1.0, 2.0), 7.0, task.requires, 3.0, task.window, 2.0)
    robot = OnlineRobot(3, (0.0, 0.0), profile=Profile(2.0, frozenset({"lift"}), 4))
    robot.task_released(task, 0.0)
    for k in range(4):
        state = robot.tick(0.05 * k)
        robot.receive([state], 0.05 * k)
    assert robot.spec is not None  # alone, it proposed an epoch
    decoded = wire.decode_state(wire.encode_state(state))
    assert decoded.knowledge.tasks["w"] == task
    assert decoded.reports == state.reports and decoded.reports[3].profile == robot.profile
    report = StartReport(1, (0.0, 0.0), ("k",), (), ready=5.5, profile=Profile(0.5),
                         plan=("a", "b"))
    assert wire._decode_report(wire._encode_report(report)) == report
    status = wire.TaskStatus("w", "active", 3, 2, 1.0, 3, expected_finish=9.5)
    assert wire.decode_status(wire.encode_status(status)) == status
    old = '{"kind": "task_status", "v": 1, "id": "w", "status": "done", "robot": 3, ' \
          '"epoch": null, "time": 2.0, "by": 3}'
    assert wire.decode_status(old).finish is None  # a message without them is still valid


@pytest.mark.parametrize("item, field", [
    ({"window": [5, 2]}, "window"), ({"window": [None, 2]}, "window[0]"),
    ({"duration": -1}, "duration"), ({"requires": [""]}, "requires")])
def test_bad_task_fields_on_the_wire_are_refused(item, field):
    from gaca_ros.wire import fleet as wire
    from gaca_ros.wire.codec import CodecError

    text = json.dumps({"kind": "task", "v": 1,
                       "tasks": [{"id": "a", "position": [0, 0], **item}]})
    with pytest.raises(CodecError, match=field.replace("[", r"\[").replace("]", r"\]")):
        wire.decode_tasks(text, now=0.0)


@pytest.mark.parametrize("method", METHODS)
def test_a_task_waiting_for_room_is_never_reported_unassignable(method):
    # only robot 0 can lift, one task at a time; the epoch that 'late' starts finds it
    # full with 'a': 'b' waits for room (not a deadline nobody meets) and is done after
    s = scenario([{"id": 0, "start": [0, 0], "capabilities": ["lift"], "capacity": 1},
                  {"id": 1, "start": [0, 5]}],
                 [{"id": "a", "position": [10, 0], "requires": ["lift"]},
                  {"id": "b", "position": [12, 0], "requires": ["lift"]},
                  {"id": "late", "position": [0, 8], "release": 3.0}])
    run = run_online(s, method)
    assert [e for e in run.events if e["event"] == "unassignable"] == []
    figures = summarize(run)
    assert figures["done"] == 3 and figures["lost"] == [] and figures["unassignable"] == {}
    assert {_done(run)[t][0] for t in ("a", "b")} == {0}


def test_a_heterogeneous_epoch_runs_the_exchange_after_gaca():
    # a generated world as a one-epoch scenario (every task released at 0): GACA alone
    # drives 91.2, its exchange finds the MILP's proven optimum 69.1298 (test_objective_
    # moves has the same world); options may still turn the exchange off
    world = hetero_world(3, "distance", seed=0, index=9, name="stuck")
    s = scenario_from_dict(world.to_dict())
    alone = summarize(run_online(s, "gaca", options={"exchange": False}))
    traded = summarize(run_online(s, "gaca"))
    assert alone["done"] == traded["done"] == world.n_tasks
    assert traded["cost"] == pytest.approx(69.129811, abs=1e-5)
    assert alone["cost"] > traded["cost"] + 10.0
