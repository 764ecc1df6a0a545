"""CBBA baseline: consensus table, bundle release, scores, convergence, defensive input."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

from gaca_ros.core.cbba.agent import (_TABLE, Action, _bid_only, CbbaAgent, MinsumDetours,
                                      default_lost_after, discounted_log_gains,
                                      insertion_geometry, merge_senders, minsum_scores, outbids,
                                      outbids_many, table_action, table_actions, win_floors)
from gaca_ros.core.generate import random_world
from gaca_ros.core.interface import UNASSIGNED, AgentState, Allocator, readonly
from gaca_ros.core.metrics import allocation_problems
from gaca_ros.core.simulator import Faults, simulate
from gaca_ros.core.topology import adjacency_from_edges
from gaca_ros.core.world import make_world

N = UNASSIGNED
UPDATE, RESET, LEAVE = Action.UPDATE, Action.RESET, Action.LEAVE

# -- consensus table (Choi et al. 2009, Table 1) -------------------------------------------
# Receiver i = 0, sender k = 1, third parties m = 2 and n = 3.
I, K, M, NN = 0, 1, 2, 3


def act(z_kj: int, y_kj: float, z_ij: int, y_ij: float, *, fresher: tuple[int, ...] = (),
        staler: tuple[int, ...] = (), i: int = I, k: int = K) -> Action:
    """Table action where the sender's news of ``fresher`` agents is newer, ``staler`` older."""
    s_i = [5.0] * 5
    s_k = [6.0 if a in fresher else 4.0 if a in staler else 5.0 for a in range(5)]
    return table_action(i, k, z_kj, y_kj, z_ij, y_ij, s_k, s_i)


@pytest.mark.parametrize("case, expected", [
    # rows 1-4: the sender thinks it holds the task
    (dict(z_kj=K, y_kj=2.0, z_ij=I, y_ij=1.0), UPDATE),
    (dict(z_kj=K, y_kj=1.0, z_ij=I, y_ij=2.0), LEAVE),
    (dict(z_kj=K, y_kj=1.0, z_ij=I, y_ij=1.0), LEAVE),  # tie: receiver 0 < sender 1
    (dict(z_kj=0, y_kj=1.0, z_ij=1, y_ij=1.0, i=1, k=0), UPDATE),  # tie: sender 0 < 1
    (dict(z_kj=K, y_kj=-5.0, z_ij=K, y_ij=3.0), UPDATE),
    (dict(z_kj=K, y_kj=1.0, z_ij=M, y_ij=2.0, fresher=(M,)), UPDATE),
    (dict(z_kj=K, y_kj=3.0, z_ij=M, y_ij=2.0), UPDATE),
    (dict(z_kj=K, y_kj=2.0, z_ij=M, y_ij=2.0), UPDATE),  # tie: sender 1 < m 2
    (dict(z_kj=K, y_kj=1.0, z_ij=M, y_ij=2.0, staler=(M,)), LEAVE),
    (dict(z_kj=K, y_kj=-9.0, z_ij=N, y_ij=0.0), UPDATE),
    # rows 5-8: the sender thinks the receiver holds it
    (dict(z_kj=I, y_kj=9.0, z_ij=I, y_ij=1.0), LEAVE),
    (dict(z_kj=I, y_kj=1.0, z_ij=K, y_ij=1.0), RESET),
    (dict(z_kj=I, y_kj=1.0, z_ij=M, y_ij=1.0, fresher=(M,)), RESET),
    (dict(z_kj=I, y_kj=1.0, z_ij=M, y_ij=1.0), LEAVE),
    (dict(z_kj=I, y_kj=1.0, z_ij=N, y_ij=0.0), LEAVE),
    # rows 9-13: the sender thinks a third party m holds it
    (dict(z_kj=M, y_kj=2.0, z_ij=I, y_ij=1.0, fresher=(M,)), UPDATE),
    (dict(z_kj=M, y_kj=1.0, z_ij=I, y_ij=2.0, fresher=(M,)), LEAVE),
    (dict(z_kj=M, y_kj=2.0, z_ij=I, y_ij=1.0), LEAVE),  # higher bid but not fresher
    (dict(z_kj=M, y_kj=1.0, z_ij=K, y_ij=1.0, fresher=(M,)), UPDATE),
    (dict(z_kj=M, y_kj=1.0, z_ij=K, y_ij=1.0), RESET),
    (dict(z_kj=M, y_kj=3.0, z_ij=M, y_ij=1.0, fresher=(M,)), UPDATE),
    (dict(z_kj=M, y_kj=3.0, z_ij=M, y_ij=1.0), LEAVE),
    (dict(z_kj=M, y_kj=0.5, z_ij=NN, y_ij=2.0, fresher=(M, NN)), UPDATE),
    (dict(z_kj=M, y_kj=3.0, z_ij=NN, y_ij=2.0, fresher=(M,)), UPDATE),
    (dict(z_kj=M, y_kj=2.0, z_ij=NN, y_ij=2.0, fresher=(M,)), UPDATE),  # tie: m 2 < n 3
    (dict(z_kj=M, y_kj=1.0, z_ij=NN, y_ij=2.0, fresher=(M,)), LEAVE),
    (dict(z_kj=M, y_kj=3.0, z_ij=NN, y_ij=2.0, fresher=(NN,), staler=(M,)), RESET),
    (dict(z_kj=M, y_kj=3.0, z_ij=NN, y_ij=2.0, fresher=(NN,)), LEAVE),  # s_km == s_im
    (dict(z_kj=M, y_kj=3.0, z_ij=NN, y_ij=2.0), LEAVE),
    (dict(z_kj=M, y_kj=1.0, z_ij=N, y_ij=0.0, fresher=(M,)), UPDATE),
    (dict(z_kj=M, y_kj=1.0, z_ij=N, y_ij=0.0), LEAVE),
    # rows 14-17: the sender thinks nobody holds it
    (dict(z_kj=N, y_kj=0.0, z_ij=I, y_ij=1.0), LEAVE),
    (dict(z_kj=N, y_kj=0.0, z_ij=K, y_ij=1.0), UPDATE),
    (dict(z_kj=N, y_kj=0.0, z_ij=M, y_ij=1.0, fresher=(M,)), UPDATE),
    (dict(z_kj=N, y_kj=0.0, z_ij=M, y_ij=1.0), LEAVE),
    (dict(z_kj=N, y_kj=0.0, z_ij=N, y_ij=0.0), LEAVE),
])
def test_table_rules(case: dict, expected: Action) -> None:
    assert act(**case) is expected


def test_outbids_orders_bids_then_lower_index_and_beats_nobody() -> None:
    assert outbids(2.0, 5, 1.0, 0)
    assert outbids(1.0, 0, 1.0, 5) and not outbids(1.0, 5, 1.0, 0)
    assert outbids(-1e9, 3, 0.0, N)  # negative min-sum scores still beat "nobody"
    assert not outbids(0.0, N, -1.0, 3)


def test_vectorised_outbids_matches_scalar() -> None:
    held_y = np.array([1.0, 1.0, 1.0, 0.0, 2.0])
    held_z = np.array([0, 3, 5, N, 1])
    for bid in (0.5, 1.0, 2.0):
        expected = [outbids(bid, 3, yy, zz) for yy, zz in zip(held_y, held_z)]
        assert outbids_many(bid, 3, held_y, held_z).tolist() == expected


# -- helpers --------------------------------------------------------------------------------


def state(sender: int, z: list[int], y: list[float], s: list[float], step: int = 1,
          algorithm: str = "cbba") -> AgentState:
    return AgentState(algorithm=algorithm, sender=sender, step=step, z=readonly(z, np.int64),
                      y=readonly(y, np.float64), s=readonly(s, np.float64))


def line_world() -> tuple:
    """Agent 0 at the origin with tasks 0..3 at x = 1..4; agents 1, 2 far away."""
    world = make_world([[0, 0], [100, 100], [-100, 100]], [[1, 0], [2, 0], [3, 0], [4, 0]])
    return world, adjacency_from_edges(3, None)


# -- agent-level consensus and bundle release -----------------------------------------------


def test_bundle_is_greedy_with_capped_bids() -> None:
    world, adj = line_world()
    agent = CbbaAgent(world, 0, adjacency=adj)
    agent.local_step()
    assert agent.bundle() == [0, 1, 2, 3] and agent.route() == [0, 1, 2, 3]
    out = agent.outgoing_state()
    # Each task costs 1 more unit of path, but the first bid (-1) caps all later ones.
    assert out.z.tolist() == [0, 0, 0, 0]
    assert out.y.tolist() == [-1.0, -1.0, -1.0, -1.0]


def test_diminishing_gain_cap_binds_when_marginal_score_improves() -> None:
    # Task 0 is 10 away; task 1 sits 1 beyond it, so its marginal cost (1) beats task 0's.
    world = make_world([[0, 0], [50, 50]], [[10, 0], [11, 0]])
    agent = CbbaAgent(world, 0, adjacency=adjacency_from_edges(2, None))
    agent.local_step()
    assert agent.bundle() == [0, 1]
    assert agent.outgoing_state().y.tolist() == [-10.0, -10.0]  # not -1: capped by -10


def test_bids_never_increase_along_bundles_on_random_worlds() -> None:
    for k in range(5):
        world = random_world(6, 18, seed=3, index=k)
        agents = [CbbaAgent(world, i) for i in range(world.n_agents)]
        for _ in range(3):
            for a in agents:
                a.local_step()
            states = [a.outgoing_state() for a in agents]
            for a in agents:
                a.incoming_states(states)
                bids = a.outgoing_state().y[a.bundle()]
                assert np.all(np.diff(bids) <= 0.0)


def test_release_cascade_resets_later_tasks_it_still_holds() -> None:
    world, adj = line_world()
    agent = CbbaAgent(world, 0, adjacency=adj)
    agent.local_step()
    # Agent 1 outbids task 1; agent 2 (fresher news, higher bid) already took task 3.
    agent.incoming_states([
        state(1, [N, 1, N, N], [0, 5.0, 0, 0], [0, 1, 0]),
        state(2, [N, N, N, 2], [0, 0, 0, 7.0], [0, 0, 1]),
    ])
    assert agent.bundle() == [0] and agent.route() == [0]
    out = agent.outgoing_state()
    assert out.z.tolist() == [0, 1, N, 2]  # task 2 released, task 3 stays with agent 2
    assert out.y.tolist() == [-1.0, 5.0, 0.0, 7.0]


def test_reset_and_update_through_incoming_states() -> None:
    world, adj = line_world()
    agent = CbbaAgent(world, 0, adjacency=adj)
    agent.local_step()
    agent.incoming_states([state(1, [1, 1, 1, 1], [9.0] * 4, [0, 1, 0])])  # row 1: update
    assert agent.bundle() == [] and agent.believed_owners().tolist() == [1, 1, 1, 1]
    # Row 15: the sender, the believed owner, now says nobody holds task 0.
    agent.local_step()
    agent.incoming_states([state(1, [N, 1, 1, 1], [0, 9.0, 9.0, 9.0], [0, 2, 0], step=2)])
    assert agent.believed_owners().tolist() == [N, 1, 1, 1]


@pytest.mark.parametrize("s_k2, owner", [(0.0, N), (1.0, 2)])
def test_third_party_row_uses_timestamps_through_incoming_states(s_k2: float,
                                                                 owner: int) -> None:
    """Row m/k: the sender relays that m holds the task; only fresh news is believed."""
    world, adj = line_world()
    agent = CbbaAgent(world, 0, adjacency=adj)
    agent.local_step()
    agent.incoming_states([state(1, [1, 1, 1, 1], [9.0] * 4, [0, 1, 0])])
    agent.local_step()
    agent.incoming_states([state(1, [2, 1, 1, 1], [9.5, 9, 9, 9], [0, 2, s_k2], step=2)])
    assert agent.believed_owners()[0] == owner


def test_every_sender_of_a_round_is_judged_against_the_start_of_round_stamps() -> None:
    """Receiver 4 holds agent 0's stale claim, tied with agent 1's (both 1 from the task,
    so 0 wins the tie). Sender 2 has fresher news of 1 only: Table 1 leaves the claim.
    Sender 3 has fresher news of both 0 and 1 than 4 had when the round began and must
    dislodge it; had sender 2's stamps been merged first, 3 would look fresher about 1 no
    more and the stale claim would stay for good (the range:30 deadlock)."""
    world = make_world([[1, 0], [-1, 0], [0, 5], [0, -5], [100, 100]], [[0, 0]])
    adj = adjacency_from_edges(5, [(4, 2), (4, 3), (2, 1), (3, 0), (3, 1)])
    agent = CbbaAgent(world, 4, adjacency=adj)
    agent.local_step()
    agent.incoming_states([state(2, [0], [-1.0], [9, 8, 10, 0, 9], step=10)])
    assert agent.believed_owners().tolist() == [0]
    agent.local_step()  # round 11
    agent.incoming_states([state(2, [1], [-1.0], [9, 10, 11, 10, 10], step=11),
                           state(3, [1], [-1.0], [10, 10, 10, 11, 10], step=11)])
    assert agent.believed_owners().tolist() == [1]
    assert agent.outgoing_state().s.tolist() == [10.0, 10.0, 11.0, 11.0, 11.0]


def test_minsum_converges_on_the_range_graph_that_deadlocked() -> None:
    """paper-a15-0007 on range:30 once hit the round cap (1148 rounds) on exactly that."""
    world = random_world(15, seed=0, index=7, name="paper-a15-0007")
    result = simulate(world, "cbba", options={"score": "minsum"}, topology="range:30")
    assert result.converged, result.reason
    assert allocation_problems(world, result.routes) == []
    assert result.routes == simulate(world, "cbba", options={"score": "minsum"}).routes


def test_consensus_ignores_arrival_order_and_duplicates() -> None:
    world = random_world(5, 14, seed=2, index=1)
    agents = [CbbaAgent(world, i) for i in range(5)]
    for a in agents:
        a.local_step()
    states = [a.outgoing_state() for a in agents]
    forward, backward = CbbaAgent(world, 0), CbbaAgent(world, 0)
    for twin in (forward, backward):
        twin.local_step()
    forward.incoming_states(states[1:])
    backward.incoming_states(list(reversed(states[1:])) + states[1:3])
    assert forward.outgoing_state().z.tolist() == backward.outgoing_state().z.tolist()
    assert forward.route() == backward.route()


# -- defensive input ------------------------------------------------------------------------


def test_states_from_non_neighbours_self_and_other_algorithms_are_ignored() -> None:
    world, _ = line_world()
    line = adjacency_from_edges(3, [(0, 1), (1, 2)])
    agent = CbbaAgent(world, 0, adjacency=line)
    agent.local_step()
    before = agent.outgoing_state()
    grab = [2, 2, 2, 2], [9.0] * 4, [0, 0, 1]
    agent.incoming_states([state(2, *grab), state(0, *grab), state(1, *grab, algorithm="gaca")])
    after = agent.outgoing_state()
    assert after.z.tolist() == before.z.tolist() and after.y.tolist() == before.y.tolist()
    assert after.s.tolist() == before.s.tolist()
    assert agent.bundle() == [0, 1, 2, 3]


def test_malformed_neighbour_states_raise() -> None:
    world, adj = line_world()
    agent = CbbaAgent(world, 0, adjacency=adj)
    agent.local_step()
    with pytest.raises(ValueError, match="shape"):
        agent.incoming_states([state(1, [N, N], [0, 0], [0, 1, 0])])
    with pytest.raises(ValueError, match="winner"):
        agent.incoming_states([state(1, [7, N, N, N], [0] * 4, [0, 1, 0])])
    with pytest.raises(ValueError, match="non-finite"):
        agent.incoming_states([state(1, [1, N, N, N], [math.inf, 0, 0, 0], [0, 1, 0])])


def test_received_states_are_not_mutated() -> None:
    world = random_world(4, 12, seed=5, index=0)
    agents = [CbbaAgent(world, i) for i in range(4)]
    for a in agents:
        a.local_step()
    states = [a.outgoing_state() for a in agents]
    copies = [(s.z.copy(), s.y.copy(), s.s.copy()) for s in states]
    for a in agents:
        a.incoming_states(states)
    for st, (z, y, s) in zip(states, copies):
        assert np.array_equal(st.z, z) and np.array_equal(st.y, y) and np.array_equal(st.s, s)


def test_outgoing_state_is_readonly_finite_and_stamped_with_the_round() -> None:
    world = random_world(3, 9, seed=1, index=0)
    agents = [CbbaAgent(world, i, score="discounted") for i in range(3)]
    for rnd in (1, 2):
        for a in agents:
            a.local_step()
        states = [a.outgoing_state() for a in agents]
        for a in agents:
            a.incoming_states(states)
    out = agents[0].outgoing_state()
    assert isinstance(agents[0], Allocator)
    assert out.algorithm == "cbba" and out.sender == 0 and out.step == 2
    assert out.z.dtype == np.int64 and out.y.dtype == np.float64 and out.s.dtype == np.float64
    assert not (out.z.flags.writeable or out.y.flags.writeable or out.s.flags.writeable)
    assert np.all(np.isfinite(out.y))
    assert out.s.tolist() == [2.0, 2.0, 2.0]  # round indices, not wall-clock time


@pytest.mark.parametrize("options, message", [
    (dict(score="greedy"), "unknown CBBA score"),
    (dict(max_bundle=0), "max_bundle"),
    (dict(max_bundle=2.5), "max_bundle"),
    (dict(max_bundle="3"), "max_bundle"),
    (dict(lam=0.9), "only apply"),
    (dict(score="discounted", lam=1.0), "lam"),
    (dict(score="discounted", speed=0.0), "speed"),
    (dict(score="discounted", task_value=math.nan), "task_value"),
    (dict(adjacency=adjacency_from_edges(2, None)), "adjacency"),
    (dict(lost_after=0), "lost_after"),
    (dict(lost_after=2.5), "lost_after"),
    (dict(lost_after=True), "lost_after"),
])
def test_bad_options_raise_clear_errors(options: dict, message: str) -> None:
    world, _ = line_world()
    with pytest.raises(ValueError, match=message):
        CbbaAgent(world, 0, **options)


def test_bad_agent_id_raises() -> None:
    world, _ = line_world()
    with pytest.raises(ValueError, match="agent_id"):
        CbbaAgent(world, 3)


# -- dropout and restart ---------------------------------------------------------------------


def test_default_lost_after_follows_the_diameter() -> None:
    world, _ = line_world()
    assert CbbaAgent(world, 0).lost_after == default_lost_after(1) == 12
    line = adjacency_from_edges(3, [(0, 1), (1, 2)])
    assert CbbaAgent(world, 0, adjacency=line).lost_after == default_lost_after(2) == 16
    assert CbbaAgent(world, 0, lost_after=3).lost_after == 3


def test_a_dead_robots_tasks_are_released_exactly_lost_after_rounds_on() -> None:
    """Robot 2 last speaks in round 2; with ``lost_after=3`` its news is too old in round 6."""
    world = random_world(5, 15, seed=1)
    held_by_2: dict[int, bool] = {}

    def watch(rnd: int, agents, _states) -> None:
        held_by_2[rnd] = any(2 in a.believed_owners() for a in agents if a.agent_id != 2)

    result = simulate(world, "cbba", options={"lost_after": 3}, faults=Faults(kill={2: 3}),
                      observer=watch)
    assert result.converged and result.extra["lost"] == [2]
    assert allocation_problems(world, result.routes) == [] and result.routes[2] == []
    assert held_by_2[5] and not held_by_2[6]


def test_claims_naming_a_gone_agent_are_ignored_until_its_news_is_fresh() -> None:
    world, adj = line_world()
    agent = CbbaAgent(world, 0, adjacency=adj, lost_after=2)
    for _ in range(4):  # alone: it holds every task
        agent.local_step()
        agent.incoming_states([])
    agent.local_step()
    # Round 5: agent 1 relays a claim of agent 2 it last heard of in round 1. Table 1 alone
    # would take it (fresher news than the receiver's, higher bid), but 2 is long gone.
    agent.incoming_states([state(1, [2, N, N, N], [9.0, 0, 0, 0], [0, 5, 1], step=5)])
    assert agent.believed_owners().tolist() == [0, 0, 0, 0]
    agent.local_step()  # round 6: agent 1 has just heard from agent 2 (say, a restart)
    agent.incoming_states([state(1, [2, N, N, N], [9.0, 0, 0, 0], [0, 6, 5], step=6)])
    assert agent.believed_owners().tolist() == [2, N, N, N] and agent.bundle() == []


def test_a_restarted_robot_takes_over_the_round_clock() -> None:
    world, adj = line_world()
    fresh = CbbaAgent(world, 0, adjacency=adj, lost_after=2)
    fresh.local_step()
    fresh.incoming_states([state(1, [1, N, N, N], [9.0, 0, 0, 0], [0, 40, 39], step=40)])
    out = fresh.outgoing_state()
    assert out.step == 40 and out.s.tolist() == [40.0, 40.0, 39.0]


def test_a_new_instance_gives_agents_it_never_heard_of_lost_after_rounds() -> None:
    """Agent 2 is silent: the restarted agent 0 waits for it 2 rounds after joining in
    round 40, although on the shared clock it has had no news of 2 since round 0."""
    world, adj = line_world()
    fresh = CbbaAgent(world, 0, adjacency=adj, lost_after=2)
    for rnd in range(40, 44):
        fresh.local_step()
        fresh.incoming_states([state(1, [0, 0, 0, 0], [-1.0] * 4, [0, rnd, 0], step=rnd)])
        assert fresh.converged() == (rnd >= 42)


def test_agreement_counts_once_every_neighbour_was_heard_across_rounds() -> None:
    """Under loss a round rarely hears every neighbour; hearing each once is enough."""
    world = make_world([[0, 0], [10, 0], [20, 0]], [[1, 0], [11, 0], [21, 0]])
    agents = [CbbaAgent(world, i) for i in range(3)]
    for heard_by_0 in ([0, 1, 2], [1], [2]):  # round 1 settles the plan, so it counts not
        for a in agents:
            a.local_step()
        states = [a.outgoing_state() for a in agents]
        for a in agents:
            a.incoming_states(states if a.agent_id else [states[k] for k in heard_by_0])
        assert agents[0].converged() == (heard_by_0 == [2])
    assert agents[0].believed_owners().tolist() == [0, 1, 2]


# -- scores ---------------------------------------------------------------------------------


def test_minsum_score_hand_computed() -> None:
    # Start (0,0), path [A=(3,0)]; B=(3,4): before A costs 5+4-3=6, after A costs 4.
    world = make_world([[0, 0]], [[3, 0], [3, 4]])
    scores, positions = minsum_scores(world.agent_dist[0], world.task_dist, [0])
    assert scores[1] == pytest.approx(-4.0) and positions[1] == 1


def test_discounted_score_hand_computed() -> None:
    # lam = 0.5 per unit time, speed 1, value 1; start (0,0), path [A=(1,0)].
    world = make_world([[0, 0]], [[1, 0], [2, 0], [0.5, 0]])
    gains, positions = discounted_log_gains(world.agent_dist[0], world.task_dist, [0],
                                            lam=0.5, speed=1.0, task_value=1.0)
    # B=(2,0): appending earns 0.5**2; in front it would delay A by 2 and lose.
    assert gains[1] == pytest.approx(math.log(0.25)) and positions[1] == 1
    # C=(0.5,0) in front of A costs no detour: gain 0.5**0.5, A keeps its reward.
    assert gains[2] == pytest.approx(math.log(math.sqrt(0.5))) and positions[2] == 0


def _linear_gain(world, path, task, pos, lam, speed, value) -> float:
    def reward(p: list[int]) -> float:
        legs = [world.agent_dist[0, p[0]]] + [world.task_dist[a, b] for a, b in zip(p, p[1:])]
        return sum(value * lam ** (t / speed) for t in np.cumsum(legs)) if p else 0.0
    return reward(path[:pos] + [task] + path[pos:]) - reward(path)


def test_discounted_log_gain_matches_linear_gain_at_moderate_distances() -> None:
    world = random_world(1, 9, seed=4, index=0)
    path = [3, 0, 5, 7]
    gains, positions = discounted_log_gains(world.agent_dist[0], world.task_dist, path,
                                            lam=0.9, speed=2.0, task_value=100.0)
    for task in set(range(world.n_tasks)) - set(path):
        linear = [_linear_gain(world, path, task, n, 0.9, 2.0, 100.0)
                  for n in range(len(path) + 1)]
        assert int(positions[task]) == int(np.argmax(linear))
        assert gains[task] == pytest.approx(math.log(max(linear)), rel=1e-9)


def test_minsum_geometry_matches_brute_force() -> None:
    world = random_world(1, 8, seed=6, index=0)
    path = [2, 6, 1]
    _, detour, _ = insertion_geometry(world.agent_dist[0], world.task_dist, path)
    for task in (0, 3, 4, 5, 7):
        for n in range(len(path) + 1):
            longer = path[:n] + [task] + path[n:]
            brute = world.route_cost(0, longer) - world.route_cost(0, path)
            assert detour[n, task] == pytest.approx(brute, abs=1e-9)


def test_discounted_score_survives_underflow_at_large_distances() -> None:
    # lam = e^-1 per unit at speed 1 (the keep9oing setting) over thousands of units: every
    # lam ** t is 0.0 in floating point, yet the log gains stay finite and exact.
    world = make_world([[0, 0]], [[1000, 0], [2000, 0], [0, 3000]])
    gains, _ = discounted_log_gains(world.agent_dist[0], world.task_dist, [0],
                                    lam=math.exp(-1.0), speed=1.0, task_value=1.0)
    assert math.exp(-1.0) ** 1000 == 0.0
    assert gains[1] == pytest.approx(-2000.0)  # appended: log(lam ** 2000)
    # Task 2 in front would delay task 0 by 5162 units and lose, so it is appended too.
    assert gains[2] == pytest.approx(-(1000.0 + math.hypot(1000.0, 3000.0)))


def test_discounted_allocation_is_scale_invariant_despite_underflow() -> None:
    # Scaling the world by 1000 and the speed by 1000 leaves every arrival time unchanged;
    # with linear-space rewards the scaled run would see only zeros and tie everywhere.
    world = random_world(4, 12, seed=7, index=0)
    big = make_world(world.agents * 1000, world.tasks * 1000)
    small_run = simulate(world, "cbba", options=dict(score="discounted", lam=math.exp(-1),
                                                     speed=1.0))
    big_run = simulate(big, "cbba", options=dict(score="discounted", lam=math.exp(-1),
                                                 speed=1000.0))
    assert small_run.converged and big_run.converged
    assert small_run.routes == big_run.routes


# -- convergence on random worlds -----------------------------------------------------------


@pytest.mark.parametrize("score", ["minsum", "discounted"])
@pytest.mark.parametrize("topology", ["full", "line", "ring", "star"])
@pytest.mark.parametrize("loss", [0.0, 0.1, 0.3])
def test_converges_conflict_free(score: str, topology: str, loss: float) -> None:
    for k in range(3):
        world = random_world(6, 12 + 2 * k, seed=11, index=k)
        result = simulate(world, "cbba", options={"score": score}, topology=topology,
                          loss=loss, seed=k)
        assert result.converged, result.reason
        assert allocation_problems(world, result.routes) == []


def test_invariants_hold_every_round() -> None:
    """Own tasks are exactly the bundle, the path is a permutation of it, owners agree."""
    def check(_rnd: int, agents, _states) -> None:
        for a in agents:
            z = a.believed_owners()
            assert sorted(np.flatnonzero(z == a.agent_id).tolist()) == sorted(a.bundle())
            assert sorted(a.route()) == sorted(a.bundle())

    world = random_world(8, 20, seed=12, index=0)
    assert simulate(world, "cbba", topology="ring", loss=0.2, observer=check).converged


def test_fully_connected_agents_converge_in_the_same_round() -> None:
    firsts: dict[int, int] = {}

    def record(rnd: int, agents, _states) -> None:
        for a in agents:
            if a.converged():
                firsts.setdefault(a.agent_id, rnd)

    world = random_world(10, 30, seed=13, index=2)
    result = simulate(world, "cbba", observer=record)
    assert result.converged and set(firsts.values()) == {result.iterations}


def test_missing_neighbours_hold_the_count_and_a_change_revokes_convergence() -> None:
    world = make_world([[0, 0], [10, 0]], [[1, 0], [9, 0]])
    agents = [CbbaAgent(world, i) for i in range(2)]
    for _ in range(3):
        for a in agents:
            a.local_step()
        states = [a.outgoing_state() for a in agents]
        for a, other in zip(agents, reversed(states)):
            a.incoming_states([other])
    assert all(a.converged() for a in agents)
    agents[0].local_step()
    agents[0].incoming_states([])  # a lost message: neither resets nor counts
    assert agents[0].converged()
    agents[0].local_step()
    stolen = state(1, [1, 1], [5.0, -1.0], [0, 99], step=99)
    agents[0].incoming_states([stolen])
    assert not agents[0].converged() and agents[0].route() == []


def test_line_topology_needs_diameter_rounds_of_agreement() -> None:
    world = random_world(5, 12, seed=14, index=0)
    last_disagreement = [0]

    def track(rnd: int, _agents, states) -> None:
        if any(not np.array_equal(s.z, states[0].z) or not np.array_equal(s.y, states[0].y)
               for s in states):
            last_disagreement[0] = rnd

    result = simulate(world, "cbba", topology="line", observer=track)
    assert result.converged
    # The line's diameter is 4: agreement must hold that long before everyone stops.
    assert result.iterations - last_disagreement[0] >= 4


def test_deterministic_and_topology_independent_without_loss() -> None:
    world = random_world(8, 24, seed=15, index=3)
    runs = [simulate(world, "cbba", topology=t) for t in ("full", "full", "line", "star")]
    assert all(r.converged for r in runs)
    assert all(r.routes == runs[0].routes for r in runs)


def test_max_bundle_caps_every_bundle() -> None:
    world = random_world(6, 12, seed=16, index=0)
    result = simulate(world, "cbba", options={"max_bundle": 2})
    assert result.converged, result.reason
    assert all(len(r) == 2 for r in result.routes)
    short = simulate(world, "cbba", options={"max_bundle": 1})
    assert not short.converged and "unassigned" in short.reason


def test_degenerate_worlds_converge() -> None:
    alone = simulate(make_world([[0, 0]], [[1, 1], [2, 2]]), "cbba")
    assert alone.converged and alone.routes == [[0, 1]]
    idle = simulate(make_world([[0, 0], [5, 5]], []), "cbba", options={"score": "discounted"})
    assert idle.converged and idle.routes == [[], []] and idle.cost == 0.0


REFERENCE = json.loads((Path(__file__).parent / "data" / "cbba_reference.json").read_text())


@pytest.mark.parametrize("case", REFERENCE["cases"],
                         ids=lambda c: f"{c['name']}-{c['score']}-{c['topo']}")
def test_allocations_match_the_recorded_reference(case: dict) -> None:
    """The cached insertion table and the vectorised consensus change no allocation: routes,
    costs and round counts as the straightforward implementation produced them."""
    world = random_world(case["agents"], seed=case["seed"], index=case["index"])
    result = simulate(world, "cbba", options={"score": case["score"]},
                      topology=case["topo"], loss=case["loss"], seed=1)
    assert result.routes == case["routes"]
    assert result.iterations == case["iters"]
    assert round(result.cost, 9) == case["cost"]


def test_cached_detours_equal_the_full_table_bit_for_bit() -> None:
    world = random_world(8, 40, seed=21, index=0)
    rng = np.random.default_rng(5)
    for agent in range(3):
        start = world.agent_dist[agent]
        path = [int(t) for t in rng.choice(40, 4, replace=False)]
        cache = MinsumDetours(start, world.task_dist, path)
        for _ in range(25):
            rest = np.array([t for t in range(40) if t not in path])
            scores, positions = cache.scores(rest)
            want_scores, want_positions = minsum_scores(start, world.task_dist, path, rest)
            assert np.array_equal(scores, want_scores)
            assert np.array_equal(positions, want_positions)
            pick = int(rng.integers(rest.size))
            position = int(rng.integers(len(path) + 1))  # anywhere, not only the best place
            cache.insert(position, int(rest[pick]))
            path.insert(position, int(rest[pick]))
            assert cache.path == path


def _greedy_bundle(world, agent: int, z: np.ndarray, y: np.ndarray,
                   max_bundle: int | None) -> tuple[list[int], list[int], np.ndarray]:
    """Phase 1 as first written: the whole insertion table rescored for every bid."""
    floor, y = win_floors(agent, y, z), y.copy()
    path: list[int] = []
    bundle: list[int] = []
    while max_bundle is None or len(bundle) < max_bundle:
        cap = y[bundle[-1]] if bundle else np.inf
        scores, positions = minsum_scores(world.agent_dist[agent], world.task_dist, path)
        bids = np.minimum(scores, cap)
        winning = np.where(bids > floor, scores, -np.inf)
        best = int(np.argmax(winning))
        if winning[best] == -np.inf:
            break
        path.insert(int(positions[best]), best)
        bundle.append(best)
        y[best], floor[best] = bids[best], np.inf
    return bundle, path, y


@pytest.mark.parametrize("grid", [False, True], ids=["random", "integer-grid"])
@pytest.mark.parametrize("max_bundle", [None, 6])
def test_bundles_equal_the_full_table_greedy_bit_for_bit(grid: bool, max_bundle) -> None:
    """Bundle, path and every bid of phase 1 against :func:`_greedy_bundle`, from held
    claims a neighbour passed on (floors: nobody, other robots, ties, bids the cap binds
    at); on the integer grid many tasks coincide or line up, so detours tie exactly."""
    rng = np.random.default_rng(8)
    for trial in range(12):
        if grid:
            world = make_world(rng.integers(0, 5, (4, 2)).astype(float),
                               rng.integers(0, 5, (45, 2)).astype(float))
        else:
            world = random_world(4, 45, seed=trial, index=0)
        agent = CbbaAgent(world, 0, adjacency=adjacency_from_edges(4, None),
                          max_bundle=max_bundle)
        z = rng.choice([N, N, 1, 2, 3], world.n_tasks)
        y = np.where(z != N, -rng.choice([0.0, 0.5, 1.0, 2.0, 3.0, 6.0], world.n_tasks), 0.0)
        y[z != N] -= rng.random(int((z != N).sum())) * (trial % 2)  # distinct bids too
        agent.incoming_states([state(1, z.tolist(), y.tolist(), [0, 1, 1, 1])])
        held = agent.outgoing_state()
        assert held.z.tolist() == z.tolist()  # the claims were taken over as sent
        want_bundle, want_path, want_y = _greedy_bundle(world, 0, held.z, held.y, max_bundle)
        agent.local_step()
        assert agent.bundle() == want_bundle and agent.route() == want_path
        assert agent.outgoing_state().y.tobytes() == want_y.tobytes()


def test_cached_detours_break_ties_to_the_earliest_position() -> None:
    # coincident tasks: task 2 ties at detour 0 before 0, between 0 and 1 and between 1
    # and 3, and the new rows made by insertions must not win those ties
    world = make_world([[0.0, 0.0]], [[1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    cache = MinsumDetours(world.agent_dist[0], world.task_dist, [0])
    cache.insert(1, 3)
    cache.insert(1, 1)
    scores, positions = cache.scores(np.array([2]))
    want = minsum_scores(world.agent_dist[0], world.task_dist, [0, 1, 3], np.array([2]))
    assert scores[0] == want[0][0] == 0.0 and positions[0] == want[1][0] == 0


def test_vectorised_table_equals_the_rules_cell_by_cell() -> None:
    """Every combination of holders, bids and freshness for a 5-agent team."""
    rng = np.random.default_rng(3)
    holders = np.arange(-1, 5)
    z_k, z_i = (a.ravel() for a in np.meshgrid(holders, holders))
    for _ in range(30):
        y_k = rng.choice([1.0, 2.0], z_k.size)
        y_i = rng.choice([1.0, 2.0], z_k.size)
        s_k, s_i = rng.choice([4.0, 5.0, 6.0], 5), rng.choice([4.0, 5.0, 6.0], 5)
        codes = table_actions(0, 1, z_k, y_k, z_i, y_i, s_k, s_i)
        for j in range(z_k.size):
            want = _literal_table(0, 1, int(z_k[j]), y_k[j], int(z_i[j]), y_i[j], s_k, s_i)
            assert [LEAVE, UPDATE, RESET][codes[j]] is want


def _literal_table(i: int, k: int, z_kj: int, y_kj: float, z_ij: int, y_ij: float,
                   s_k: np.ndarray, s_i: np.ndarray) -> Action:
    """Choi et al. Table 1 transcribed row by row, independent of the module's encoding."""
    fresh = lambda a: s_k[a] > s_i[a]  # noqa: E731
    if z_kj == k:
        if z_ij == i:
            return UPDATE if outbids(y_kj, k, y_ij, i) else LEAVE
        if z_ij in (k, N):
            return UPDATE
        return UPDATE if fresh(z_ij) or outbids(y_kj, k, y_ij, z_ij) else LEAVE
    if z_kj == i:
        if z_ij == k:
            return RESET
        if z_ij in (i, N):
            return LEAVE
        return RESET if fresh(z_ij) else LEAVE
    if z_kj == N:
        if z_ij == k:
            return UPDATE
        if z_ij in (i, N):
            return LEAVE
        return UPDATE if fresh(z_ij) else LEAVE
    m = z_kj
    if z_ij == i:
        return UPDATE if fresh(m) and outbids(y_kj, m, y_ij, i) else LEAVE
    if z_ij == k:
        return UPDATE if fresh(m) else RESET
    if z_ij in (m, N):
        return UPDATE if fresh(m) else LEAVE
    n = z_ij
    if fresh(m) and (fresh(n) or outbids(y_kj, m, y_ij, n)):
        return UPDATE
    if fresh(n) and s_i[m] > s_k[m]:
        return RESET
    return LEAVE


def _load_script(name: str):
    path = Path(__file__).resolve().parents[1] / "scripts" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


REPLAY = json.loads((Path(__file__).parent / "data" / "cbba_replay.json").read_text())


@pytest.mark.parametrize("case", REPLAY["cases"], ids=lambda c: (
    f"{c['size']}-{c['score']}-{c['topo']}-loss{c['loss']}-delay{c['delay']}"))
def test_replays_the_runs_recorded_before_the_fused_consensus_state_for_state(case):
    """Recorded at edb22fc (``scripts/replay_cbba.py record``): the fused consensus and the
    incremental bundle building send the same bytes every round, lossy and late included."""
    got = _load_script("replay_cbba").replay(case)
    assert {key: got[key] for key in ("routes", "cost", "iters", "converged")} == {
        key: case[key] for key in ("routes", "cost", "iters", "converged")}
    assert got["digest"] == case["digest"]


def _merge_sender_by_sender(i, senders, z_k, y_k, s_k, z, y, before, gone):
    """The consensus as it was (one :func:`table_actions` per sender on the tasks that
    differ), the reference :func:`merge_senders` must equal."""
    for n, k in enumerate(senders):
        differ = np.flatnonzero((z_k[n] != z) | (y_k[n] != y))
        zk, yk = z_k[n][differ], y_k[n][differ]
        code = table_actions(i, k, zk, yk, z[differ], y[differ], s_k[n], before)
        code[(zk != UNASSIGNED) & gone[np.maximum(zk, 0)]] = 0
        update, reset = differ[code == 1], differ[code == 2]
        z[update] = zk[code == 1]
        y[update] = np.where(z[update] != UNASSIGNED, yk[code == 1], 0.0)
        z[reset], y[reset] = UNASSIGNED, 0.0


@pytest.mark.parametrize("claims", [False, True], ids=["any-views", "round-1-claims"])
@pytest.mark.parametrize("passes_up_to", [0, 40], ids=["in-turn", "in-passes"])
def test_fused_consensus_equals_table_1_sender_by_sender(passes_up_to, claims):
    """Random views of a 6-agent team over 40 tasks, with few distinct bids (ties), few
    distinct timestamps (freshness both ways), agents gone and unassigned claims; both
    ways through the senders (one at a time, all at once in passes). With ``claims``, as
    in round 1, every sender claims many tasks for itself, often with no sender fresher
    than the receiver, so the bids alone decide (``_bid_only``) as well as not."""
    rng = np.random.default_rng(11)
    n_agents, n_tasks = 6, 40
    by_bids = 0
    for trial in range(400):
        i = int(rng.integers(n_agents))
        senders = sorted(rng.choice([a for a in range(n_agents) if a != i],
                                    int(rng.integers(1, n_agents)), replace=False).tolist())
        z_k = rng.integers(-1, n_agents, (len(senders), n_tasks))
        if claims:
            z_k[:, rng.random(n_tasks) < 0.7] = np.array(senders)[:, None]
        y_k = np.where(z_k >= 0, rng.choice([-2.0, -1.0, 0.0], z_k.shape), 0.0)
        s_k = rng.choice([3.0, 4.0, 5.0], (len(senders), n_agents))
        z = rng.integers(-1, n_agents, n_tasks)
        y = np.where(z >= 0, rng.choice([-2.0, -1.0, 0.0], n_tasks), 0.0)
        copy = rng.random(n_tasks) < 0.3  # some tasks where a sender and receiver agree
        z[copy], y[copy] = z_k[0][copy], y_k[0][copy]
        before = rng.choice([3.0, 4.0, 5.0], n_agents)
        if claims and trial % 2:
            s_k = np.minimum(s_k, before)  # nobody fresher: round 1
        gone = rng.random(n_agents) < (0.2 if trial % 4 else 0.0)
        by_bids += _bid_only(i, np.array(senders), z_k, s_k, z, before, gone).sum()
        want_z, want_y = z.copy(), y.copy()
        _merge_sender_by_sender(i, senders, z_k, y_k, s_k, want_z, want_y, before, gone)
        merge_senders(i, senders, z_k, y_k, s_k, z, y, before, gone, passes_up_to)
        assert np.array_equal(z, want_z) and np.array_equal(y, want_y)
        assert np.array_equal(np.signbit(y), np.signbit(want_y))
    assert (by_bids > 1000) == claims  # the shortcut was taken where it applies


def test_no_cell_reads_the_beats_bit_where_a_holder_is_nobody():
    """What lets :func:`merge_senders` skip masking it: sender classes I and NONE and
    receiver classes K and NONE decide the same whichever way the bit falls."""
    for sender in range(4):
        for receiver in range(5):
            if sender in (1, 2) or receiver in (0, 2):
                cell = _TABLE[sender * 5 + receiver]
                assert np.array_equal(cell[0::2], cell[1::2]), (sender, receiver)


def test_a_bid_wins_exactly_above_its_floor():
    rng = np.random.default_rng(2)
    values = np.array([-3.0, -1.0, -0.0, 0.0, 2.0, np.nextafter(-1.0, -np.inf)])
    for _ in range(200):
        agent = int(rng.integers(4))
        z = rng.integers(-1, 4, 30)
        y = np.where(z >= 0, rng.choice(values, 30), 0.0)
        bids = rng.choice(values, 30)
        want = (z != agent) & outbids_many(bids, agent, y, z)
        assert np.array_equal(bids > win_floors(agent, y, z), want)
