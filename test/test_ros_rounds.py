"""The round synchroniser against the in-process simulator, over an adversarial fake bus.

No rclpy here: a bus delivers each published state to every robot in random order, may drop
copies, and advances a fake clock, so reordering, loss, resends, timeouts and dead peers are
all exercised deterministically.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

import pytest

from gaca_ros.wire.codec import StateMessage, WorldMessage
from gaca_ros.core.algorithms import ALGORITHMS
from gaca_ros.core.generate import random_world
from gaca_ros.core.simulator import simulate
from gaca_ros.core.world import World, make_world
from gaca_ros.ros.protocol.rounds import Outcome, RoundSync, RoundTiming, start_world

TIMING = RoundTiming(round_timeout=3.0, dropout_timeout=6.0, resend_period=0.2)


@dataclass
class Bus:
    """Robots sharing one topic. ``drop``: chance each delivery of a copy is lost;
    ``dead``: robots that never run; ``delay``: (sender, round) -> seconds held back;
    ``flood``: (start, end) of a flood of forgeries, during which a delivery is lost
    (drowned in the reader's history) with chance ``drown``, and robots are told so
    (``tick(drowned=True)``, as a robot with a keystore that drops the forgeries) when
    ``told``."""

    world: WorldMessage
    seed: int = 0
    drop: float = 0.0
    dead: frozenset[int] = frozenset()
    delay: dict[tuple[int, int], float] = field(default_factory=dict)
    flood: tuple[float, float] = (0.0, 0.0)
    drown: float = 0.0
    told: bool = True
    now: float = 0.0

    def run(self, max_steps: int = 500_000) -> list[RoundSync | Outcome]:
        rng = random.Random(self.seed)
        n = self.world.world.n_agents
        robots = [None if i in self.dead else start_world(self.world, i, now=0.0,
                                                          timing=TIMING, simulate_loss=True)
                  for i in range(n)]
        live = [r for r in robots if isinstance(r, RoundSync)]
        if len(live) < len(robots) - len(self.dead):
            return robots  # start_world refused the world
        queue: list[tuple[float, StateMessage]] = []

        def post(messages: list[StateMessage]) -> None:
            for m in messages:
                queue.append((self.now + self.delay.get((m.sender, m.round), 0.0), m))

        for robot in live:
            post(robot.start(self.now))
        for _ in range(max_steps):
            if all(r.finished for r in live):
                return robots
            due = [k for k, (at, _) in enumerate(queue) if at <= self.now]
            flooded = self.flood[0] <= self.now < self.flood[1]
            drop = 1 - (1 - self.drop) * (1 - self.drown * flooded)
            if due and rng.random() < 0.9:
                _, msg = queue.pop(rng.choice(due))
                for robot in live:
                    if rng.random() >= drop:
                        post(robot.offer(msg, self.now))
            else:
                self.now += 0.05
                for robot in live:
                    post(robot.tick(self.now, drowned=flooded and self.told))
        raise AssertionError("the bus did not finish")


def outcomes(robots) -> list[Outcome]:
    return [r.outcome if isinstance(r, RoundSync) else r for r in robots if r is not None]


def assert_matches_simulator(world: World, algorithm: str, outs: list[Outcome], **run):
    sim = simulate(world, algorithm, **run)
    assert [list(o.route) for o in outs] == sim.routes
    assert {o.iterations for o in outs} == {sim.iterations}
    assert all(o.converged for o in outs) == sim.converged
    if sim.converged:
        assert len({o.owners for o in outs}) == 1


@pytest.mark.parametrize("algorithm", ALGORITHMS)
@pytest.mark.parametrize("topology", ["full", "line", "ring", "star"])
def test_rounds_reproduce_the_simulator_whatever_the_delivery_order(algorithm, topology):
    for index in range(2):
        world = random_world(5, 10, seed=index)
        msg = WorldMessage("w", world, algorithm, topology=topology)
        for drop in (0.0, 0.25):  # lost copies are resent: same allocation, later
            outs = outcomes(Bus(msg, seed=index, drop=drop).run())
            assert_matches_simulator(world, algorithm, outs, topology=topology)


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_simulated_loss_drops_exactly_the_simulators_messages(algorithm):
    world = random_world(6, 12, seed=4)
    for topology in ("full", "ring"):
        msg = WorldMessage("w", world, algorithm, topology=topology, loss=0.3, seed=11)
        outs = outcomes(Bus(msg, seed=1, drop=0.1).run())
        assert_matches_simulator(world, algorithm, outs, topology=topology, loss=0.3, seed=11)


def test_a_production_robot_refuses_a_world_that_asks_for_simulated_loss():
    """Simulated loss is an experiment's fault: only the fault_robot draws it, and a robot
    that cannot says so instead of running the world without the loss."""
    msg = WorldMessage("w", random_world(3, 6, seed=0), "gaca", loss=0.2, seed=1)
    outcome = start_world(msg, 0, now=0.0, timing=TIMING)
    assert isinstance(outcome, Outcome) and not outcome.converged
    assert "fault_robot" in outcome.reason
    assert isinstance(start_world(msg, 0, now=0.0, timing=TIMING, simulate_loss=True),
                      RoundSync)


def test_rounds_run_d_extra_rounds_to_agree_on_the_stopping_round():
    world = random_world(5, 10, seed=0)
    for topology, extra in (("full", 1), ("line", 4)):
        robots = Bus(WorldMessage("w", world, "cbba", topology=topology)).run()
        for robot in robots:
            assert robot.outcome.rounds == robot.outcome.iterations + extra


def test_round_cap_ends_like_the_simulator():
    world = random_world(5, 10, seed=2)
    outs = outcomes(Bus(WorldMessage("w", world, "cbba", max_rounds=1)).run())
    assert_matches_simulator(world, "cbba", outs, max_rounds=1)
    assert outs[0].reason == "no convergence within 1 rounds"


def test_disconnected_graph_is_refused_like_the_simulator():
    world = make_world([[0, 0], [100, 0], [0, 100]], [[1, 1]], comm=[(0, 1)])
    outs = outcomes(Bus(WorldMessage("w", world, "cbba")).run())
    sim = simulate(world, "cbba")
    assert {o.reason for o in outs} == {sim.reason} and not any(o.converged for o in outs)
    assert {o.iterations for o in outs} == {sim.iterations}


@pytest.mark.parametrize("tasks", [0, 3])
def test_single_agent_and_empty_worlds(tasks):
    for agents in (1, 3):
        world = random_world(agents, tasks, seed=1)
        outs = outcomes(Bus(WorldMessage("w", world, "cbba")).run())
        assert_matches_simulator(world, "cbba", outs)


def test_dead_neighbour_is_reported_lost_and_the_rest_finish():
    world = random_world(4, 8, seed=3)
    robots = Bus(WorldMessage("w", world, "cbba", max_rounds=12), dead=frozenset({3})).run()
    for robot in robots[:3]:
        assert robot.finished
        assert robot.counters.lost_peers == {3}
        assert robot.counters.timeouts >= 1  # the first round waited for it
    assert {r.outcome.iterations for r in robots[:3]} == {12}  # CBBA needs every neighbour


def test_a_late_round_times_out_once_and_the_run_still_finishes():
    world = random_world(4, 8, seed=5)
    slow = {(2, 2): TIMING.round_timeout + 1.0}  # robot 2's round-2 state arrives late
    robots = Bus(WorldMessage("w", world, "gaca"), delay=slow).run()
    assert all(r.finished for r in robots)
    assert sum(r.counters.timeouts for r in robots) >= 1
    assert sum(r.counters.dropped["stale"] for r in robots) >= 1  # the late copy


def test_a_flood_that_drowns_most_states_leaves_the_allocation_the_simulators():
    """Issue 23: a flood of forged states drowns honest ones in the readers' history, 9
    copies in 10 here, for the whole run. Before, robots took the silence for slow or lost
    neighbours (what they still do when not told they are flooded): rounds timed out,
    neighbours were lost, and the allocation was not the simulator's. A robot told it is
    drowned waits, resends on the clock, and once stopped sends its final state on the
    clock until every neighbour has stopped."""
    world = random_world(5, 20, seed=4)
    msg = WorldMessage("w", world, "gaca")
    flood = {"flood": (0.0, math.inf), "drown": 0.9}
    robots = Bus(msg, seed=1, **flood).run()
    assert_matches_simulator(world, "gaca", outcomes(robots))
    assert all(r.counters.timeouts == 0 and not r.counters.lost_peers for r in robots)
    assert sum(r.counters.resends for r in robots) > 50  # on the clock, while drowned
    untold = Bus(msg, seed=1, told=False, **flood).run()
    assert sum(r.counters.timeouts + len(r.counters.lost_peers) for r in untold) > 0
    with pytest.raises(AssertionError):
        assert_matches_simulator(world, "gaca", outcomes(untold))


def test_duplicates_stale_states_and_strangers_are_counted_not_used():
    world = random_world(3, 6, seed=1)
    msg = WorldMessage("w", world, "cbba", topology="line")  # 0 - 1 - 2
    sync = start_world(msg, 0, now=0.0, timing=TIMING)
    peer = start_world(msg, 1, now=0.0, timing=TIMING)
    stranger = start_world(msg, 2, now=0.0, timing=TIMING)
    mine = sync.start(0.0)
    theirs = peer.start(0.0)
    far = stranger.start(0.0)
    assert sync.offer(far[0], 0.0) == []
    assert sync.counters.dropped["not_neighbour"] == 1
    assert sync.offer(mine[0], 0.0) == []  # its own echo is ignored silently
    out = sync.offer(theirs[0], 0.0)
    assert [m.round for m in out] == [2]  # round 1 complete: round 2 published
    assert sync.offer(theirs[0], 0.1) == []
    assert sync.counters.dropped["stale"] == 1
    peer.offer(mine[0], 0.0)
    nxt = peer.offer(out[0], 0.0)  # round 2 of robot 0 buffered (peer is still on round 2)
    assert nxt == []
    assert peer.offer(out[0], 0.0) == []
    assert peer.counters.dropped["duplicate"] == 1


def test_a_robot_stuck_behind_adopts_the_final_decision():
    world = random_world(4, 8, seed=6)
    msg = WorldMessage("w", world, "cbba")
    robots = Bus(msg).run()
    decided = robots[0]
    final = decided.final_message
    assert final.final and final.stop == decided.outcome.iterations and final.converged
    # with most deliveries lost, robots that miss the deciding round's states learn the
    # decision from a neighbour's final state instead, and still report the same round
    late = Bus(msg, seed=3, drop=0.6).run()
    assert {r.outcome.iterations for r in late} == {decided.outcome.iterations}


def test_timing_must_be_positive():
    with pytest.raises(ValueError):
        RoundTiming(round_timeout=0.0)


def test_code_defaults_agree_with_the_parameter_files():
    """``RoundTiming()`` and the codec's limits are what a fleet runner or a library caller
    gets without parameters; they must be the nodes' defaults, which come from config/."""
    from gaca_ros.wire.codec import DEFAULT_MAX_BYTES
    from gaca_ros.core.world import DEFAULT_MAX_AGENTS, DEFAULT_MAX_TASKS
    from gaca_ros.ros.protocol import params

    robot = params.defaults(params.ROBOT)
    assert RoundTiming() == RoundTiming(robot["round_timeout"], robot["dropout_timeout"],
                                        robot["resend_period"])
    assert robot["max_message_bytes"] == DEFAULT_MAX_BYTES
    # a robot decodes what the schema allows and refuses, with a reason, what it would not
    # allocate in time (gaca_ros.ros.protocol.limits), so its limits sit within the codec's
    assert robot["max_agents"] <= DEFAULT_MAX_AGENTS and robot["max_tasks"] <= DEFAULT_MAX_TASKS


def _three_robots() -> tuple[WorldMessage, list[RoundSync]]:
    msg = WorldMessage("w", random_world(3, 6, seed=2), "cbba")
    return msg, [start_world(msg, i, now=0.0, timing=TIMING) for i in range(3)]


def test_a_slow_round_that_keeps_receiving_resends_nothing():
    """Once every neighbour has been heard in the world, states trickling in slower than
    ``resend_period`` are no evidence of a loss: the robot waits instead of publishing its
    states again (it used to resend every period)."""
    _, (me, a, b) = _three_robots()
    r1 = [robot.start(0.0)[0] for robot in (me, a, b)]
    me.offer(r1[1], 0.0)
    mine = me.offer(r1[2], 0.0)
    a2 = a.offer(r1[0], 0.0) + a.offer(r1[2], 0.0)
    b2 = b.offer(r1[0], 0.0) + b.offer(r1[1], 0.0)
    assert [m.round for m in mine + a2 + b2] == [2, 2, 2]
    me.offer(a2[0], 0.18)
    assert me.tick(0.3) == [] and me.tick(0.35) == []  # a's state was news at 0.18
    assert [m.round for m in me.offer(b2[0], 0.36)] == [3]
    assert me.counters.resends == 0


def test_a_robot_resends_on_the_clock_to_a_neighbour_it_never_heard():
    """A neighbour not heard at all in this world may not have matched our writer yet,
    so the round's state goes out on the clock even while others trickle in, each wait
    twice the last (a fleet still starting is not flooded), up to 2 resend periods."""
    _, (me, a, b) = _three_robots()
    me.start(0.0)
    me.offer(a.start(0.0)[0], 0.15)
    assert [m.round for m in me.tick(0.25)] == [1]
    assert me.tick(0.6) == [] and [m.round for m in me.tick(0.66)] == [1]
    resent = [t / 100 for t in range(70, 290) if me.tick(t / 100)]  # before the timeout
    gaps = [b - a for a, b in zip([0.66, *resent], resent)]  # polled every 0.01 s
    assert len(gaps) == 5 and all(0.4 <= gap < 0.42 for gap in gaps)
    assert me.counters.resends == 7


def test_a_stuck_robot_resends_its_previous_state_only_to_help_one_behind():
    """Nothing new for a ``resend_period``: the current state goes out again, and the
    previous round's too while a neighbour the round waits for was last heard before it."""
    _, (me, a, b) = _three_robots()
    me.start(0.0)  # this round-1 state never reaches a or b
    from_a, from_b = a.start(0.0), b.start(0.0)
    me.offer(from_a[0], 0.0)
    assert [m.round for m in me.offer(from_b[0], 0.0)] == [2]
    assert me.tick(0.1) == []
    again = me.tick(0.25)  # a and b are both behind (round 1): rounds 1 and 2 go out
    assert [m.round for m in again] == [1, 2] and me.counters.resends == 1
    a.offer(from_b[0], 0.3)
    a_round2 = a.offer(again[0], 0.3) + a.offer(again[1], 0.3)
    assert [m.round for m in a_round2] == [2]
    me.offer(a_round2[0], 0.3)  # progress: the next resend waits a full period again
    assert me.tick(0.45) == []
    assert [m.round for m in me.tick(0.55)] == [1, 2]  # b is still behind
    b.offer(from_a[0], 0.6)
    b_round2 = b.offer(again[0], 0.6)
    assert [m.round for m in b_round2] == [2]
    assert [m.round for m in me.offer(b_round2[0], 0.6)] == [3]
    assert me.counters.resends == 2


def test_a_neighbour_heard_in_an_earlier_world_gets_no_clock_resends():
    """``matched``: DDS has matched a robot heard in an earlier world, so silence from it
    is a slow start, not a missed publication; only a quiet spell makes us resend."""
    msg, _ = _three_robots()
    me = start_world(msg, 0, now=0.0, timing=TIMING, matched={1, 2})
    a = start_world(msg, 1, now=0.0, timing=TIMING)
    me.start(0.0)
    me.offer(a.start(0.0)[0], 0.15)
    assert me.tick(0.25) == []
    assert [m.round for m in me.tick(0.4)] == [1] and me.counters.resends == 1
