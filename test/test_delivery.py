"""Delivery semantics (``core/online/delivery.py``, docs/delivery.md): at most once never
does a task twice under partitions, loss and delay; at least once never lets a task wait on
a silent robot beyond the dropout. In-process, over random fault schedules."""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gaca_ros.core.online import OnlineSettings, random_scenario, run_online, summarize
from gaca_ros.core.online.delivery import Ledger, Seen, Vouch, in_doubt, quorum
from gaca_ros.core.online.network import Cut, Network

DROPOUT = OnlineSettings().dropout
AT_MOST_ONCE = OnlineSettings(delivery="at_most_once")


@st.composite
def faults(draw: st.DrawFn, *, kills: bool = True) -> tuple:
    """A scenario of 3-6 robots and a fault schedule: up to three cuts (any group but the
    whole fleet, one way or both, possibly overlapping), loss and delay until t = 45."""
    n = draw(st.integers(3, 6))
    seed = draw(st.integers(0, 10_000))
    scenario = random_scenario(n, seed=seed, tasks_per_robot=(2, 3),
                               kills=draw(st.integers(0, 1)) if kills else 0)
    ids = [robot for robot, _ in scenario.robots]
    cuts = []
    for _ in range(draw(st.integers(1, 3))):
        group = draw(st.sets(st.sampled_from(ids), min_size=1, max_size=n - 1))
        start = draw(st.floats(0.0, 35.0))
        cuts.append(Cut(start, start + draw(st.floats(0.5, 15.0)), frozenset(group),
                        draw(st.sampled_from(("both", "out", "in")))))
    network = Network(cuts=tuple(cuts), loss=draw(st.sampled_from((0.0, 0.05, 0.3))),
                      delay=draw(st.sampled_from((0.0, 0.2, 1.0))), calm=45.0, seed=seed)
    return scenario, network


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(faults())
def test_at_most_once_never_does_a_task_twice_and_does_all_once_the_faults_stop(case):
    scenario, network = case
    figures = summarize(run_online(scenario, settings=AT_MOST_ONCE, network=network))
    assert figures["duplicated"] == 0
    if not scenario.kills:  # a killed robot may leave the task it stood at in doubt
        assert figures["lost"] == []


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(3, 6), st.integers(0, 10_000), st.floats(1.0, 30.0),
       st.sampled_from(("both", "out")), st.data())
def test_at_least_once_no_task_waits_on_a_silent_group_beyond_the_dropout(n, seed, start,
                                                                         direction, data):
    """A minority the others cannot hear, for longer than the dropout: every task one of
    them held is done or given to a robot outside it by an epoch begun within the dropout
    after the cut (plus a heartbeat: the rounds to notice, propose and, when two robots
    propose at once, supersede)."""
    scenario = random_scenario(n, seed=seed, tasks_per_robot=(2, 3))
    ids = [robot for robot, _ in scenario.robots]
    group = frozenset(data.draw(st.sets(st.sampled_from(ids), min_size=1,
                                        max_size=(n - 1) // 2)))
    end = start + 3 * DROPOUT
    run = run_online(scenario, network=Network(cuts=(Cut(start, end, group, direction),)))
    epoch_seconds = {e["id"]: e["seconds"] for e in run.events if e["event"] == "epoch"}
    owner: dict[str, int] = {}
    done: dict[str, float] = {}
    for event in run.events:
        if event["event"] == "assigned" and event["time"] <= start:
            owner[event["task"]] = event["robot"]
        elif event["event"] == "done":
            done.setdefault(event["task"], event["time"])
    bound = start + DROPOUT + OnlineSettings().heartbeat  # a few rounds to agree on it
    held = [task for task, robot in owner.items() if robot in group
            and done.get(task, math.inf) > bound]
    for task in held:
        begun = [e["time"] - epoch_seconds[e["epoch"]] for e in run.events
                 if e["event"] == "assigned" and e["task"] == task
                 and e["robot"] not in group and e["time"] > start]
        assert begun and min(begun) <= bound + 1e-9, (task, begun)
    assert summarize(run)["lost"] == []


def _both_ways(scenario, cut: Cut, *, twice_at_least_once: int):
    """The run at least once does ``twice_at_least_once`` tasks twice; at most once none,
    and all of them: its run, for the rest of the test."""
    at_least_once = run_online(scenario, network=Network(cuts=(cut,)))
    assert summarize(at_least_once)["duplicated"] == twice_at_least_once
    run = run_online(scenario, settings=AT_MOST_ONCE, network=Network(cuts=(cut,)))
    figures = summarize(run)
    assert figures["duplicated"] == 0 and figures["lost"] == []
    return run


def test_a_robot_that_talks_but_is_not_heard_no_longer_doubles_its_task():
    """Before (docs/fleet_mode.md, known limits): robot 0 heard nobody's word that it had
    been dropped, drove on and did a task its peers had given away. At least once still
    does (counted); at most once makes it wait at the task until it is heard again."""
    run = _both_ways(random_scenario(5, seed=1), Cut(5.0, 25.0, frozenset({0}), "out"),
                     twice_at_least_once=1)
    waits = [e for e in run.events if e["event"] == "waiting"]
    assert any(e["reason"] == "quorum" and e["robot"] == 0 for e in waits)
    done_by_0 = [e["time"] for e in run.events if e["event"] == "done" and e["robot"] == 0]
    assert not [t for t in done_by_0 if 5.0 + DROPOUT < t < 25.0]  # nothing while unheard


def test_a_robot_cut_off_both_ways_takes_nothing_new_under_at_most_once():
    """At least once, robot 0 alone proposes epochs of one and gives itself every open task
    (two done twice here); at most once it lacks a quorum, says so and takes nothing."""
    run = _both_ways(random_scenario(5, seed=1, tasks_per_robot=(3, 5), horizon=20),
                     Cut(3.0, 20.0, frozenset({0}), "both"), twice_at_least_once=2)
    assert all(0 not in e["robots"] for e in run.events
               if e["event"] == "epoch" and 3.0 + DROPOUT < e["time"] < 20.0)
    assert any(e["event"] == "waiting" and e["reason"] == "no_quorum" and e["robot"] == 0
               for e in run.events)


def test_a_fleet_of_two_that_loses_a_robot_waits_rather_than_guess():
    """Two robots cannot tell a dead peer from a partition: at most once does nothing the
    quorum (both) has not vouched for, and says so."""
    scenario = random_scenario(2, seed=3, kills=1)
    run = run_online(scenario, settings=AT_MOST_ONCE)
    figures = summarize(run)
    assert figures["duplicated"] == 0 and figures["lost"]
    assert any(e["event"] == "waiting" and e["reason"] == "no_quorum" for e in run.events)


def test_a_voter_vouches_for_nobody_it_voted_out_until_that_robot_starts_afresh():
    ledger = Ledger(0, fleet_size=5)
    assert ledger.quorum == 3 == quorum(5) and quorum(4) == 3 and quorum(1) == 1
    ledger.heard(1, 1.0, Vouch(None, {}), (1, 4), (1, 4))
    ledger.heard(2, 1.0, Vouch("t3", {}), (1, 4), (1, 4))
    assert set(ledger.vouch().heard) == {1, 2} and ledger.owed  # robot 2 waits at t3
    assert ledger.voids((0, 1, 2)) == ()
    ledger.voted((2, 3), (0, 1, 3))  # robot 2 voted out
    ledger.heard(2, 2.0, Vouch("t3", {}), (1, 4), (1, 4))  # still in its old epoch
    assert set(ledger.vouch().heard) == {1} and ledger.voids((0, 1, 2)) == (2,)
    assert ledger.seen((0, 1, 3)) == {2: Seen(2.0, "t3")}
    ledger.heard(2, 3.0, Vouch(None, {}), (3, 1), (3, 1))  # in effect in a later epoch
    assert set(ledger.vouch().heard) == {1, 2} and ledger.voids((0, 1, 2)) == ()


def test_a_robot_does_the_task_it_waits_at_only_with_a_quorum_of_its_epoch():
    ledger = Ledger(0, fleet_size=4)  # quorum 3: itself and two vouchers
    ledger.arrive("t1", 5.0)
    ledger.heard(1, 5.1, Vouch(None, {0: 5.0}), (2, 1), (2, 1))
    ledger.heard(2, 5.1, Vouch(None, {0: 4.9}), (2, 1), (2, 1))  # heard it before it arrived
    ledger.heard(3, 5.1, Vouch(None, {0: 5.0}), (3, 3), (2, 1))  # another epoch
    assert ledger.vouchers((2, 1)) == 2 and not ledger.may_do((2, 1))
    ledger.heard(2, 5.2, Vouch(None, {0: 5.0}), (2, 1), (2, 1))
    assert ledger.may_do((2, 1))


def test_an_epoch_leaves_in_doubt_what_the_freshest_report_saw_a_lost_robot_at():
    old, fresh = {4: Seen(3.0, "t1")}, {4: Seen(5.0, "t2"), 5: Seen(4.0, None)}
    assert in_doubt((0, 1, 2), [old, fresh]) == {"t2": 4}
    assert in_doubt((0, 1, 2, 4), [old, fresh]) == {}  # back in the roster: it reports


def test_at_most_once_states_cross_the_wire_unchanged():
    from gaca_ros.core.online import sim
    from gaca_ros.wire import fleet as wire

    scenario = random_scenario(4, seed=2)
    fleet = sim.RobotFleet("gaca", OnlineSettings(delivery="at_most_once", fleet_size=4),
                           network=Network(cuts=(Cut(4.0, 12.0, frozenset({1}), "both"),)))
    checked = {"vouch": 0, "seen": 0}
    deliver = fleet._deliver

    def through_the_wire(states, now):
        for state in states:
            back = wire.decode_state(wire.encode_state(state))
            assert back.vouch.doing == state.vouch.doing
            assert back.vouch.heard == dict(state.vouch.heard)
            checked["vouch"] += 1
            for robot, report in state.reports.items():
                assert back.reports[robot] == report
                checked["seen"] += bool(report.seen)
        deliver(states, now)

    fleet._deliver = through_the_wire
    sim.simulate_online(scenario, fleet)
    assert checked["vouch"] > 100 and checked["seen"] > 0


@pytest.mark.parametrize("field, value", [("delivery", "exactly_once"), ("fleet_size", -1)])
def test_bad_delivery_settings_are_refused_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        OnlineSettings(**{field: value})
    with pytest.raises(ValueError, match="fleet_size"):
        Ledger(0, fleet_size=0)
