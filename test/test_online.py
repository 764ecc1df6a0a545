"""Online allocation: the rules on hand-built scenarios, properties over random ones, the
scenario contract and the two command lines."""

from __future__ import annotations

import json
import math
from collections import Counter

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from gaca_ros.cli import main
from gaca_ros.core.online import (OnlineRobot, OnlineSettings, ScenarioError, random_scenario,
                                  run_online, scenario_from_dict, summarize)
from gaca_ros.core.online.scenario import Task, scenario_from_json

ROUND = OnlineSettings().round_time


def scenario(robots, tasks, events=(), name="hand"):
    """A scenario from compact tuples: robots (id, x, y), tasks (id, x, y, release)."""
    return scenario_from_dict({
        "name": name, "speed": 1.0,
        "robots": [{"id": i, "start": [x, y]} for i, x, y in robots],
        "tasks": [{"id": t, "position": [x, y], "release": r} for t, x, y, r in tasks],
        "events": list(events)})


def of(run, kind):
    return [e for e in run.events if e["event"] == kind]


def done_by(run):
    return {e["task"]: e["robot"] for e in of(run, "done")}


def path_length(body):
    return sum(math.dist(a[1:], b[1:]) for a, b in zip(body.path, body.path[1:]))


# ------------------------------------------------------------------------- rules
@pytest.mark.parametrize("algorithm", ["gaca", "cbba"])
def test_committed_task_is_kept_although_giving_it_away_would_be_cheaper(algorithm):
    # robot 0 sets off for c; then n appears behind it. Unconstrained, the optimum would
    # hand c to robot 1 (10.6 instead of 14.3), but c is in progress and stays robot 0's.
    s = scenario([(0, 0, 0), (1, 10, 0)], [("c", 4.9, 0, 0.0), ("n", -5, 0, 0.5)])
    run = run_online(s, algorithm)
    assert done_by(run) == {"c": 0, "n": 0}
    assert {e["robot"] for e in of(run, "assigned") if e["task"] == "c"} == {0}
    second = [e for e in of(run, "epoch") if "n" in e["tasks"]]
    assert second and second[0]["allocated"] == 1  # c was not up for allocation


def test_lost_robots_tasks_are_released_after_the_dropout_timeout():
    settings = OnlineSettings()
    s = scenario([(0, 0, 0), (1, 20, 0)],
                 [("a", 21, 0, 0.0), ("b", 24, 0, 0.0), ("c", 1, 0, 0.0)],
                 [{"time": 2.0, "kill": 1}])
    run = run_online(s, "gaca", settings=settings)
    assert {e["task"]: e["robot"] for e in of(run, "assigned") if e["task"] == "c"} == {"c": 0}
    assert Counter(e["task"] for e in of(run, "done")) == {"a": 1, "b": 1, "c": 1}
    assert done_by(run)["b"] == 0  # robot 1 died on the way; robot 0 took its work over
    (lost,) = of(run, "robot_lost")
    assert lost["robot"] == 1
    assert 2.0 + settings.dropout - settings.heartbeat <= lost["time"] \
        <= 2.0 + settings.dropout + 2 * ROUND
    assert run.bodies[1].distance <= 2.0 + 1e-9  # it stopped where it was killed


def test_a_joining_robot_gets_work():
    s = scenario([(0, 0, 0)], [("a", 1, 0, 0.0), ("far", 101, 100, 5.0)],
                 [{"time": 2.0, "join": {"id": 7, "start": [100, 100]}}])
    run = run_online(s, "gaca")
    assert done_by(run) == {"a": 0, "far": 7}
    assert [e["robot"] for e in of(run, "robot_joined")] == [7]
    assert any(7 in e["robots"] for e in of(run, "epoch"))


@pytest.mark.parametrize("algorithm", ["gaca", "cbba"])
def test_a_task_released_during_an_epoch_waits_for_the_next(algorithm):
    s = scenario([(0, 0, 0), (1, 10, 10)], [("a", 2, 2, 0.0), ("b", 8, 8, 0.12),
                                            ("c", 3, 9, 0.0)])
    run = run_online(s, algorithm)
    first, *rest = of(run, "epoch")
    assert sorted(first["tasks"]) == ["a", "c"] and first["time"] > 0.12
    assert "b" in rest[0]["tasks"]
    assigned_b = [e for e in of(run, "assigned") if e["task"] == "b"]
    assert assigned_b[0]["epoch"] == rest[0]["id"] and assigned_b[0]["time"] > first["time"]
    # re-planning costs rounds: routes take effect k rounds after the epoch began
    for epoch in of(run, "epoch"):
        assert epoch["seconds"] >= epoch["iterations"] * ROUND - 1e-9
    assert sorted(done_by(run)) == ["a", "b", "c"]


def test_two_tasks_at_the_same_point_are_both_done_once():
    s = scenario([(0, 0, 0), (1, 30, 0)], [("p", 3, 4, 0.0), ("q", 3, 4, 0.0),
                                           ("r", 3, 4, 1.0)])
    run = run_online(s, "gaca")
    done = of(run, "done")
    assert Counter(e["task"] for e in done) == {"p": 1, "q": 1, "r": 1}
    assert run.bodies[0].distance == pytest.approx(5.0) and run.bodies[1].distance == 0.0


def test_greedy_inserts_cheapest_and_never_reassigns():
    s = scenario([(0, 0, 0), (1, 10, 0)], [("c", 4.9, 0, 0.0), ("n", -5, 0, 0.5)])
    run = run_online(s, "greedy")
    assert done_by(run) == {"c": 0, "n": 0}
    assert summarize(run)["reassignments"] == 0 and summarize(run)["epochs"] == 0


def test_greedy_releases_a_lost_robots_tasks_on_the_exact_expiry():
    # regression: the loss check once compared `now - since` against the dropout, which
    # float rounding kept below it at the very wake-up time: the run never ended
    run = run_online(random_scenario(5, seed=0, index=1, kills=1, joins=1), "greedy")
    figures = summarize(run)
    assert figures["lost"] == [] and figures["duplicated"] == 0
    assert len(of(run, "robot_lost")) == 1


def test_reallocation_off_keeps_routes_and_allocates_new_tasks_only():
    s = random_scenario(4, seed=3, index=0)
    run = run_online(s, "gaca", settings=OnlineSettings(reallocate=False))
    figures = summarize(run)
    assert figures["reassignments"] == 0 and not figures["lost"]
    assert figures["duplicated"] == 0 and figures["method"] == "gaca-no-reallocation"


def test_robot_logic_is_pure_messages_in_and_out():
    """Two robots driven by hand, as the ROS node will: no simulator involved."""
    robots = [OnlineRobot(i, (float(10 * i), 0.0)) for i in range(2)]
    for r in robots:
        r.task_released(Task("x", (1.0, 0.0)), 0.0)
        r.task_released(Task("y", (9.0, 0.0)), 0.0)
    now = 0.0
    while any(not r.route() for r in robots) and now < 2.0:
        states = [r.tick(now) for r in robots]
        for r in robots:
            r.receive(states, now)
        now += ROUND
    assert [r.route() for r in robots] == [["x"], ["y"]]
    assert robots[0].goal() == (1.0, 0.0)
    robots[0].pose((1.0, 0.0), now)
    assert robots[0].route() == [] and [e["event"] for e in robots[0].drain_events()
                                        if e["event"] == "done"] == ["done"]


def test_a_robot_silent_past_the_dropout_gives_up_its_route_and_rejoins():
    """A stopped process (SIGSTOP, a hung computer) resumes after its peers dropped it and
    took its committed task: it must not drive on to that task, and it must come back."""
    robots = [OnlineRobot(i, (float(10 * i), 0.0)) for i in range(2)]
    for r in robots:
        r.task_released(Task("x", (1.0, 0.0)), 0.0)
        r.task_released(Task("y", (9.0, 0.0)), 0.0)

    def rounds(members, now, until):
        while now < until:
            states = [r.tick(now) for r in members]
            for r in members:
                r.receive(states, now)
            now += ROUND
        return now

    now = rounds(robots, 0.0, 1.0)
    assert [r.route() for r in robots] == [["x"], ["y"]]
    stopped_at = now
    now = rounds(robots[:1], now, now + OnlineSettings().dropout + 1.0)  # robot 1 stopped
    assert robots[0].route() == ["x", "y"]  # robot 1 was dropped, its task handed over
    robots[1].pose((9.0, 0.0), now)  # it resumes where the task is (it drove on, say)
    resumed = robots[1].drain_events()
    assert robots[1].route() == []
    assert [e["task"] for e in resumed if e["event"] == "done"] == []
    assert [e["seconds"] >= now - stopped_at - ROUND for e in resumed
            if e["event"] == "silent"] == [True]
    robots[1].task_released(Task("z", (12.0, 0.0)), now)
    now = rounds(robots, now, now + 2.0)
    assert robots[0].spec is not None and 1 in robots[0].spec.roster  # back in the fleet
    events = robots[0].drain_events()
    for r in robots:
        while r.route():
            r.pose(r.goal(), now)
        events += r.drain_events()
    done = Counter(e["task"] for e in events if e["event"] == "done")
    assert done == {"x": 1, "y": 1, "z": 1}


# -------------------------------------------------------------------- properties
@st.composite
def scenarios(draw):
    n = draw(st.integers(1, 4))
    faulty = draw(st.booleans()) and n > 1
    return random_scenario(n, seed=draw(st.integers(0, 10_000)), index=draw(st.integers(0, 3)),
                           tasks_per_robot=(1, 3), horizon=draw(st.floats(1.0, 30.0)),
                           kills=int(faulty), joins=int(faulty))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(s=scenarios(), algorithm=st.sampled_from(["gaca", "cbba", "greedy", "gaca-off"]))
def test_every_task_done_once_in_time_order_and_distance_is_what_was_driven(s, algorithm):
    off = algorithm.endswith("-off")
    run = run_online(s, algorithm.removesuffix("-off"),
                     settings=OnlineSettings(reallocate=not off))
    counts = Counter(e["task"] for e in of(run, "done"))
    assert counts == {t.id: 1 for t in s.tasks}
    times = [e["time"] for e in run.events]
    assert times == sorted(times)
    figures = summarize(run)
    for robot, body in run.bodies.items():
        assert body.distance == pytest.approx(path_length(body), abs=1e-6)
        assert figures["distance"]["per_robot"][str(robot)] == pytest.approx(body.distance,
                                                                            abs=1e-5)
    for e in of(run, "done"):  # a task is done where it is, by a robot that was there
        assert math.dist(e["position"], s.task_by_id[e["task"]].position) <= 1e-6
    killed = {e["robot"]: e["time"] for e in of(run, "killed")}
    assert all(e["time"] <= killed.get(e["robot"], math.inf) for e in of(run, "done"))


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 1000), algorithm=st.sampled_from(["gaca", "cbba", "greedy"]))
def test_same_seed_same_events(seed, algorithm):
    def events():
        run = run_online(random_scenario(3, seed=seed, kills=1, joins=1), algorithm)
        return [{k: v for k, v in e.items() if k != "cpu"} for e in run.events]

    assert events() == events()


# -------------------------------------------------------------------- the contract
GOOD = {"name": "s", "robots": [{"id": 0, "start": [0, 0]}, {"id": 1, "start": [1, 1]}],
        "tasks": [{"id": "t0", "position": [2, 2], "release": 0.0}]}


@pytest.mark.parametrize("change, message", [
    ({"robots": []}, "'robots' must not be empty"),
    ({"robots": [{"id": 0, "start": [0, 0]}, {"id": 0, "start": [1, 1]}]},
     "'robots[1].id' repeats robot id 0"),
    ({"robots": [{"id": -1, "start": [0, 0]}]}, "'robots[0].id' must be a non-negative"),
    ({"robots": [{"id": 0, "start": [0, float("nan")]}]}, "'robots[0].start' is not finite"),
    ({"tasks": [{"id": "a", "position": [0, 0]}, {"id": "a", "position": [1, 0]}]},
     "'tasks[1].id' repeats task id 'a'"),
    ({"tasks": [{"id": "a", "position": [0, 0], "release": -1}]},
     "'tasks[0].release' must not be negative"),
    ({"tasks": [{"id": "a", "position": [0]}]}, "'tasks[0].position' must be an [x, y]"),
    ({"tasks": [{"id": 3, "position": [0, 0]}]}, "'tasks[0].id' must be a non-empty string"),
    ({"speed": 0}, "'speed' must be positive"),
    ({"events": [{"time": 1, "kill": 9}]}, "'events[0].kill' names robot 9"),
    ({"events": [{"time": -1, "kill": 0}]}, "'events[0].time' must not be negative"),
    ({"events": [{"time": 1, "kill": 0}, {"time": 2, "kill": 0}]}, "'events[1].kill'"),
    ({"events": [{"time": 1, "join": {"id": 1, "start": [0, 0]}}]},
     "'events[0].join.id' reuses robot id 1"),
    ({"events": [{"time": 1, "join": {"id": 5}}]}, "'events[0].join.start' must be"),
    ({"events": [{"time": 1}]}, "'events[0]' must hold exactly one"),
    ({"tasks": "x"}, "'tasks' must be a list"),
])
def test_bad_scenarios_are_refused_with_the_field_named(change, message):
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict({**GOOD, **change})
    assert message in str(err.value) and "scenario 's'" in str(err.value)


def test_static_world_file_is_a_scenario_with_everything_at_zero():
    s = scenario_from_json(json.dumps([{"name": "w", "agents": [[0, 0], [5, 5]],
                                        "tasks": [[1, 1], [4, 4]]}]))
    assert [t.release for t in s.tasks] == [0.0, 0.0] and not s.kills and not s.joins
    assert [t.id for t in s.tasks] == ["t0", "t1"]
    with pytest.raises(ScenarioError, match="'agents' must not be empty"):
        scenario_from_dict({"name": "w", "agents": [], "tasks": []})


def test_generator_follows_the_protocol_and_round_trips():
    s = random_scenario(10, seed=1, index=2, kills=1, joins=1)
    assert 30 <= len(s.tasks) <= 40 and 25 <= s.side <= 55
    assert sum(t.release == 0 for t in s.tasks) == round(len(s.tasks) / 2)
    assert all(0 <= t.release <= 40 for t in s.tasks)
    assert len(s.kills) == 1 and s.joins[0].robot == 10
    assert scenario_from_dict(json.loads(json.dumps(s.to_dict()))) == s
    assert random_scenario(10, seed=1, index=2).tasks == s.tasks  # faults do not move tasks


# ----------------------------------------------------------------------- the CLI
def test_cli_generates_and_runs_a_scenario_end_to_end(tmp_path, capsys):
    assert main(["scenarios", "--robots", "4", "-n", "2", "--faulty", "1",
                 "--out", str(tmp_path / "sc")]) == 0
    files = sorted((tmp_path / "sc").glob("*.json"))
    assert len(files) == 2
    assert main(["scenarios", "--robots", "4", "-n", "2", "--out", str(tmp_path / "sc")]) == 2
    out = tmp_path / "run"
    assert main(["online", str(files[0]), "--out", str(out), "--time-limit", "5"]) == 0
    printed = capsys.readouterr().out
    assert "greedy" in printed and "hindsight" in printed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["lost"] == [] and summary["duplicated"] == 0
    assert summary["done"] == summary["tasks"] == len(json.loads(files[0].read_text())["tasks"])
    assert set(summary["baselines"]) == {"greedy", "no_reallocation", "hindsight"}
    hindsight = summary["baselines"]["hindsight"]
    assert hindsight["distance"] <= summary["distance"]["total"] + 1e-6
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    assert [e["time"] for e in events] == sorted(e["time"] for e in events)
    kinds = {e["event"] for e in events}
    assert {"released", "assigned", "started", "done", "epoch", "robot_lost",
            "robot_joined"} <= kinds
    for name in ("trajectories.png", "timeline.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    (out / "mine.txt").write_text("not gaca's")
    assert main(["online", str(files[0]), "--out", str(out), "--no-milp"]) == 2
    assert (out / "mine.txt").read_text() == "not gaca's"


def test_cli_refuses_a_bad_scenario_with_the_field_named(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**GOOD, "events": [{"time": 1, "kill": 4}]}))
    assert main(["online", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "'events[0].kill' names robot 4" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_time_a_robot_spends_computing_is_not_its_peers_silence():
    """A driver whose Compute takes time (a fleet robot's heterogeneous epoch, seconds of
    ROS time): the state sent after it carries the later time, and the peer, whose states
    waited unread meanwhile, is not lost for it."""
    taken = {"seconds": 0.0}

    def compute(work, now):
        return work(), now + taken["seconds"]

    rules = OnlineSettings(dropout=2.0, heartbeat=0.5)
    a = OnlineRobot(0, (0.0, 0.0), settings=rules, compute=compute)
    b = OnlineRobot(1, (5.0, 0.0), settings=rules)
    for robot in (a, b):
        robot.task_released(Task("t", (1.0, 0.0)), 0.0)
    now = 0.0
    while a.phase != "alloc" and now < 5.0:
        now += 0.05
        states = [a.tick(now), b.tick(now)]
        a.receive(states, now)
        b.receive(states, now)
    assert a.phase == "alloc"
    taken["seconds"] = 5.0
    state = a.tick(now + 0.05)
    assert state.time == pytest.approx(now + 5.05)
    assert a.peers(state.time + 0.1) == (0, 1)
    assert a.peers(now + 2.1 + 5.0) == (0,)  # silent past the dropout besides that time
