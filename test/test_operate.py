"""Operating a fleet, the rules (pure core): pinned tasks, drain, pause and resume.

Robots are driven by hand as the ROS node drives them (ticks, every state to everyone), so
these tests say what the online robot does, with no process or clock involved.
"""

from __future__ import annotations

from collections import Counter

import pytest

from gaca_ros.core.online.robot import OnlineRobot
from gaca_ros.core.online.scenario import Task
from gaca_ros.wire import fleet as wire

ROUND = 0.05


def fleet(n: int, tasks: list[Task]) -> list[OnlineRobot]:
    robots = [OnlineRobot(i, (float(10 * i), 0.0)) for i in range(n)]
    for robot in robots:
        for task in tasks:
            robot.task_released(task, 0.0)
    return robots


def rounds(robots: list[OnlineRobot], now: float, seconds: float) -> float:
    """Rounds for ``seconds``: every state goes through the wire codec, as on ROS."""
    until = now + seconds
    while now < until:
        states = [wire.decode_state(wire.encode_state(r.tick(now))) for r in robots]
        for robot in robots:
            robot.receive(states, now)
        now += ROUND
    return now


def drive_all(robots: list[OnlineRobot], now: float) -> Counter:
    """Every robot drives its whole route (announcing each task done); who did what."""
    done: Counter = Counter()
    for robot in robots:
        robot.drain_events()
    for _ in range(50):
        if not any(r.goal() for r in robots):
            break
        for robot in robots:
            if robot.goal() is not None:
                robot.pose(robot.goal(), now)
        now = rounds(robots, now, 0.5)
    for robot in robots:
        done.update((e["task"], e["robot"]) for e in robot.drain_events() if e["event"] == "done")
    return done


TASKS = [Task(f"t{k}", (x, 1.0)) for k, x in enumerate((1.0, 2.0, 9.0, 11.0, 12.0, 19.0, 21.0,
                                                         22.0))]


def test_a_pinned_task_goes_to_its_robot_and_is_never_auctioned():
    pinned = Task("p", (0.5, 0.0), 0.0, robot=2)  # next to robot 0, far from robot 2
    robots = fleet(3, TASKS[:4] + [pinned])
    now = rounds(robots, 0.0, 1.5)
    assert "p" in robots[2].route() and all("p" not in r.route() for r in robots[:2])
    assert all("p" not in r.spec.tasks for r in robots)
    assert any(e["event"] == "assigned" and e["task"] == "p" and e["epoch"] is None
               for e in robots[2].drain_events())
    assert sorted(t for r in robots for t in r.route()) == ["p", "t0", "t1", "t2", "t3"]
    # learnt from a peer's state rather than the task topic: the same
    late = Task("q", (1.0, 0.0), now, robot=1)
    robots[0].task_released(late, now)
    now = rounds(robots, now, 1.0)
    assert "q" in robots[1].route() and all("q" not in r.route() for r in (robots[0], robots[2]))
    done = drive_all(robots, now)
    assert done[("p", 2)] == 1 and done[("q", 1)] == 1
    assert sorted(t for t, _ in done) == ["p", "q", "t0", "t1", "t2", "t3"]


@pytest.mark.parametrize("policy", ["reassign", "finish"])
def test_a_drained_robot_takes_no_new_work_and_its_tasks_are_done_once(policy):
    robots = fleet(3, TASKS)
    now = rounds(robots, 0.0, 1.5)
    held = robots[1].route()
    assert len(held) >= 2  # the test needs a task in progress and one more
    robots[1].set_mode("draining", now, policy)
    now = rounds(robots, now, 1.5)
    kept = held[:1] if policy == "finish" else []
    assert robots[1].route() == kept
    assert all(1 not in r.spec.roster for r in robots)
    others = [t for r in (robots[0], robots[2]) for t in r.route()]
    assert sorted(others + kept) == sorted(t.id for t in TASKS)
    for robot in robots:
        robot.task_released(Task("new", (10.0, 0.0), now), now)  # at robot 1's door
    now = rounds(robots, now, 1.0)
    assert "new" not in robots[1].route()
    done = drive_all(robots, now)
    assert sorted(t for t, _ in done) == sorted([t.id for t in TASKS] + ["new"])
    assert max(Counter(t for t, _ in done).values()) == 1
    assert {t for t, r in done if r == 1} == set(kept)


def test_a_robot_drained_during_an_epoch_leaves_it_for_one_without_itself():
    robots = fleet(3, TASKS)
    now = 0.0
    while robots[1].phase != "alloc" and now < 2.0:
        now = rounds(robots, now, ROUND)
    assert robots[1].phase == "alloc"
    robots[1].set_mode("draining", now)
    now = rounds(robots, now, 1.5)
    assert robots[1].route() == [] and all(1 not in r.spec.roster for r in robots)
    done = drive_all(robots, now)
    assert sorted(t for t, _ in done) == sorted(t.id for t in TASKS)
    assert all(r != 1 for _, r in done)


def test_a_paused_robot_holds_still_keeps_its_route_and_resumes_it():
    robots = fleet(3, TASKS)
    now = rounds(robots, 0.0, 1.5)
    held = robots[1].route()
    assert held
    robots[1].set_mode("paused", now)
    assert robots[1].goal() is None and robots[1].driving() == []
    now = rounds(robots, now, 1.5)
    assert robots[1].route() == held  # kept for later, out of every epoch
    assert all(not set(held) & set(r.route()) for r in (robots[0], robots[2]))
    for robot in robots:
        robot.task_released(Task("new", (10.0, 0.0), now), now)
    now = rounds(robots, now, 1.0)
    assert "new" not in robots[1].route()
    assert [r.route() for r in robots[1:2]] == [held]
    robots[1].set_mode("active", now)
    now = rounds(robots, now, 1.5)
    assert all(1 in r.spec.roster for r in robots) and robots[1].goal() is not None
    done = drive_all(robots, now)
    assert sorted(t for t, _ in done) == sorted([t.id for t in TASKS] + ["new"])
    assert max(Counter(t for t, _ in done).values()) == 1


def test_modes_and_policies_are_checked_and_travel_in_the_state():
    robot = OnlineRobot(0, (0.0, 0.0))
    with pytest.raises(ValueError, match="mode"):
        robot.set_mode("asleep", 0.0)
    with pytest.raises(ValueError, match="policy"):
        robot.set_mode("draining", 0.0, "drop")
    robot.set_mode("paused", 0.0)
    state = wire.decode_state(wire.encode_state(robot.tick(0.0)))
    assert state.mode == "paused"
    assert '"mode"' not in wire.encode_state(OnlineRobot(1, (0.0, 0.0)).tick(0.0))
    control = wire.decode_control(wire.encode_control(wire.RobotControl(3, "drain", "finish")))
    assert (control.robot, control.mode, control.policy) == (3, "draining", "finish")


def test_the_view_keeps_each_tasks_last_holder_and_the_snapshot_draws_routes():
    """Several robots speak of one task; the view answers once (final words win, an old
    pending does not undo an assignment), and the dashboard's snapshot follows it."""
    from gaca_ros.client.view import FleetView
    from gaca_ros.dashboard.server import snapshot

    view = FleetView()
    view.announced([Task("a", (3.0, 4.0)), Task("b", (5.0, 5.0))])
    for word in (wire.TaskStatus("a", "pending", None, None, 1.0, 0),
                 wire.TaskStatus("a", "assigned", 1, 1, 2.0, 1),
                 wire.TaskStatus("a", "pending", None, None, 3.0, 2),  # a slow robot
                 wire.TaskStatus("a", "assigned", 2, 2, 4.0, 2),  # re-assigned
                 wire.TaskStatus("b", "cancelled", None, None, 1.0, 0),
                 wire.TaskStatus("b", "done", 1, None, 2.0, 1)):
        view.status(word)
    assert (view.task("a").status, view.task("a").robot) == ("assigned", 2)
    assert view.task("b").status == "cancelled" and view.task("b").final
    robot = OnlineRobot(2, (1.0, 1.0))
    robot.task_released(Task("a", (3.0, 4.0)), 0.0)
    robot._set_route(["a"], 0.0)
    view.state(wire.decode_state(wire.encode_state(robot.tick(5.0))))
    view.event(0, {"time": 4.0, "event": "robot_lost", "robot": 2, "by": 0})
    assert view.robot(2).state == "active"  # its state is newer than the loss
    view.event(0, {"time": 6.0, "event": "robot_lost", "robot": 2, "by": 0})
    assert view.robot(2).state == "lost"
    snap = snapshot(view, {"resolution": 1.0, "origin": [0, 0], "width": 2, "height": 2,
                           "occupied": [[0, 1]]})
    assert snap["robots"][0]["points"] == [[1.0, 1.0], [3.0, 4.0]]
    assert {t["id"]: t["status"] for t in snap["tasks"]} == {"a": "assigned", "b": "cancelled"}
    assert snap["map"]["occupied"] == [[0, 1]] and snap["events"][0]["time"] == 6.0


def test_a_drain_between_a_round_and_its_states_takes_no_new_work_at_any_round():
    """The operator's word may come at any moment: between a robot's tick and the states
    of that round too, in the round that ends the epoch (the robot then takes the epoch's
    routes effect before it can leave it). It must keep nothing new either way."""
    for drained_at in range(8):
        robots = fleet(3, TASKS)
        now, k = 0.0, 0
        while now < 3.0:
            states = [wire.decode_state(wire.encode_state(r.tick(now))) for r in robots]
            if robots[1].phase in ("alloc", "gather") or k:
                if k == drained_at:
                    robots[1].set_mode("draining", now)
                k += 1
            for robot in robots:
                robot.receive(states, now)
            now += ROUND
        assert robots[1].mode == "draining" and robots[1].route() == [], drained_at
        done = drive_all(robots, now)
        assert sorted(t for t, _ in done) == sorted(t.id for t in TASKS), drained_at
        assert all(r != 1 for _, r in done), drained_at
