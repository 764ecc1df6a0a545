"""The decentralized exchange phase: move pricing, commit rule, the wrapper under loss and
partial topologies, and the states through the codec."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gaca_ros.wire import codec
from gaca_ros.wire.codec import StateMessage
from gaca_ros.core.algorithms import make_allocator
from gaca_ros.core.exchange import (ExchangeAgent, Move, digest, propose, resolve, saving)
from gaca_ros.core.generate import random_world
from gaca_ros.core.metrics import allocation_problems
from gaca_ros.core.simulator import simulate
from gaca_ros.core.topology import world_adjacency
from gaca_ros.core.world import make_world

ALL = frozenset({0, 1})


def test_a_task_beside_another_robot_is_relocated() -> None:
    # robot 0 at the origin holds tasks 0 (near it) and 1 (next to robot 1's start)
    world = make_world([[0.0, 0.0], [10.0, 0.0]], [[1.0, 0.0], [9.0, 1.0], [11.0, 0.0]])
    routes = ((0, 1), (2,))
    (move,) = propose(world, routes, 0, ALL)
    assert move.partner == 1
    assert move.mine == (0,) and sorted(move.theirs) == [1, 2]
    assert saving(world, routes, move) == pytest.approx(
        world.allocation_cost(routes) - world.route_cost(0, (0,))
        - world.route_cost(1, move.theirs))


def test_the_idle_robot_proposes_to_take_over_a_far_segment() -> None:
    world = make_world([[0.0, 0.0], [20.0, 0.0]],
                       [[1.0, 0.0], [19.0, 0.0], [21.0, 0.0]])
    routes = ((0, 1, 2), ())
    (move,) = propose(world, routes, 1, ALL)
    assert move.agent == 1 and move.partner == 0
    assert move.theirs == (0,) and sorted(move.mine) == [1, 2]


def test_two_crossing_routes_exchange_tails() -> None:
    # two robots side by side whose routes cross to the far side: swapping tails uncrosses
    world = make_world([[0.0, 0.0], [0.0, 10.0]],
                       [[1.0, 0.0], [2.0, 10.0], [1.0, 10.0], [2.0, 0.0]])
    routes = ((0, 1), (2, 3))
    (move,) = propose(world, routes, 0, ALL)
    new = resolve(world, routes, {0: (move,), 1: ()}, ALL)[0]
    assert world.allocation_cost(new) == pytest.approx(4.0)
    assert sorted(new[0]) == [0, 3] and sorted(new[1]) == [1, 2]


def test_a_locally_optimal_allocation_gets_no_proposal() -> None:
    world = make_world([[0.0, 0.0], [10.0, 0.0]], [[1.0, 0.0], [11.0, 0.0]])
    assert propose(world, ((0,), (1,)), 0, ALL) == ()
    assert propose(world, ((0,), (1,)), 1, ALL) == ()


@pytest.mark.parametrize("move", [
    Move(0, 1, (0,), (1,)),  # task 2 vanished
    Move(0, 1, (0, 2), (1, 2)),  # task 2 twice
    Move(0, 0, (0, 1, 2), ()),  # a robot with itself
    Move(0, 1, (0, 1), (2,)),  # changes nothing: no saving
    Move(0, 1, (2,), (0, 1)),  # valid but longer
])
def test_invalid_or_useless_moves_are_refused(move: Move) -> None:
    world = make_world([[0.0, 0.0], [10.0, 0.0]], [[1.0, 0.0], [2.0, 0.0], [11.0, 0.0]])
    routes = ((0, 1), (2,))
    assert saving(world, routes, move) is None
    assert resolve(world, routes, {0: (move,), 1: ()}, ALL) == (routes, [])


def test_one_winner_per_touched_route_best_saving_first_ties_to_the_lower_proposer() -> None:
    # robots at 0, 10 and 20; robot 1 idle between task 0 (at 9, robot 0's) and task 1
    # (at 12, robot 2's): both would go to robot 1, but only one move may touch it
    world = make_world([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]], [[9.0, 0.0], [12.0, 0.0]])
    routes = ((0,), (), (1,))
    big = Move(1, 0, (0,), ())  # saves 9 - 1
    small = Move(2, 1, (), (1,))  # saves 8 - 2
    assert saving(world, routes, big) > saving(world, routes, small) > 0
    everyone = frozenset({0, 1, 2})
    new, accepted = resolve(world, routes, {0: (), 1: (big,), 2: (small,)}, everyone)
    assert accepted == [big] and new == ((), (0,), (1,))
    # the same move proposed by both robots it touches: equal savings, the lower one wins
    twin = Move(0, 1, (), (0,))
    _, accepted = resolve(world, routes, {0: (twin,), 1: (big,), 2: ()}, everyone)
    assert accepted == [twin]


def test_a_robot_whose_best_move_loses_gets_its_second_choice() -> None:
    world = make_world([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]], [[9.0, 0.0], [12.0, 0.0]])
    routes = ((0,), (), (1,))
    everyone = frozenset({0, 1, 2})
    first = Move(2, 1, (), (1,))  # saves 6, but robot 1 is taken by a better move
    second = Move(2, 0, (), (0, 1))  # hypothetical, saves 9 + 8 - 12 = 5: touches 0 too
    best = Move(1, 0, (0,), ())  # saves 8
    alone = Move(2, 2, (), ())  # invalid: a robot with itself
    _, accepted = resolve(world, routes, {1: (best,), 2: (first, second, alone)}, everyone)
    assert accepted == [best]  # 0 and 1 are touched: both second choices lose too
    third = Move(2, 1, (), (1,))
    _, accepted = resolve(world, routes, {0: (), 1: (), 2: (alone, third)}, everyone)
    assert accepted == [third]


def test_moves_naming_a_non_participant_are_ignored() -> None:
    world = make_world([[0.0, 0.0], [10.0, 0.0]], [[1.0, 0.0], [9.0, 0.0]])
    routes = ((0, 1), ())
    move = Move(0, 1, (0,), (1,))
    assert resolve(world, routes, {0: (move,)}, frozenset({0}))[1] == []


def test_digest_names_routes_and_participants() -> None:
    assert digest(((0,), (1,)), ALL) != digest(((1,), (0,)), ALL)
    assert digest(((0,), (1,)), ALL) != digest(((0,), (1,)), frozenset({0}))


@pytest.mark.parametrize("algorithm", ["gaca", "cbba"])
def test_exchange_never_lengthens_and_keeps_iterations_moderate(algorithm: str) -> None:
    for index in range(6):
        world = random_world(10, seed=31, index=index)
        plain = simulate(world, algorithm)
        traded = simulate(world, algorithm, options={"exchange": True})
        assert traded.converged, traded.reason
        assert not allocation_problems(world, traded.routes)
        assert traded.cost <= plain.cost + 1e-9
        assert plain.iterations < traded.iterations <= 3 * plain.iterations


def test_exchange_improves_on_average() -> None:
    worlds = [random_world(10, seed=32, index=k) for k in range(8)]
    plain = sum(simulate(w, "gaca").cost for w in worlds)
    traded = sum(simulate(w, "gaca", options={"exchange": True}).cost for w in worlds)
    assert traded < plain * 0.995


TOPOLOGIES = ["full", "ring", "line", "star"]


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(agents=st.integers(2, 7), extra=st.integers(0, 12), seed=st.integers(0, 10_000),
       topology=st.sampled_from(TOPOLOGIES), loss=st.sampled_from([0.0, 0.1, 0.3]),
       algorithm=st.sampled_from(["gaca", "cbba"]))
def test_no_conflict_under_loss_and_partial_topologies(agents: int, extra: int, seed: int,
                                                      topology: str, loss: float,
                                                      algorithm: str) -> None:
    """Every robot ends with the same conflict-free allocation, never longer than the inner
    algorithm's on the same graph; for GACA, whose inner allocation does not depend on the
    graph, the exchanged allocation is the fully connected lossless one."""
    world = random_world(agents, agents + extra, seed=seed)
    run = simulate(world, algorithm, options={"exchange": True}, topology=topology,
                   loss=loss, seed=seed)
    assert run.converged, run.reason  # includes "every robot believes the same owners"
    assert not allocation_problems(world, run.routes)
    inner = simulate(world, algorithm, topology=topology, loss=loss, seed=seed)
    assert run.cost <= inner.cost + 1e-9
    if algorithm == "gaca":
        assert run.routes == simulate(world, algorithm, options={"exchange": True}).routes


def test_every_robot_holds_the_same_routes_every_round_of_the_phase() -> None:
    world = random_world(8, 24, seed=5)
    seen: list[set[tuple[tuple[int, ...], ...]]] = []

    def observe(round_, agents, states) -> None:
        phase = [a for a in agents if a._routes is not None]
        at = {(a._iteration, a._routes) for a in phase}
        seen.append({routes for it, routes in at
                     if all(b._iteration == it for b in phase)})

    run = simulate(world, "gaca", options={"exchange": True}, topology="ring", loss=0.2,
                   seed=3, observer=observe)
    assert run.converged
    assert all(len(s) <= 1 for s in seen)


def test_states_survive_the_codec_and_the_run_matches_the_simulator() -> None:
    """The ROS path: every state encoded to JSON and decoded by each receiver."""
    world = random_world(6, 18, seed=10)  # the phase accepts pair and three-route moves
    adj = world_adjacency(world, "ring")
    agents = [make_allocator("gaca", world, i, adjacency=adj, exchange=True)
              for i in range(world.n_agents)]
    for round_ in range(1, 200):
        for agent in agents:
            agent.local_step()
        texts = [codec.encode_state(StateMessage("w", round_, a.outgoing_state()),
                                    n_agents=world.n_agents, n_tasks=world.n_tasks)
                 for a in agents]
        for agent in agents:
            heard = [codec.decode_state(texts[k], world_id="w", algorithm="gaca",
                                        n_agents=world.n_agents, n_tasks=world.n_tasks).state
                     for k in sorted(adj[agent.agent_id])]
            agent.incoming_states(heard)
        if all(a.converged() for a in agents):
            break
    sim = simulate(world, "gaca", options={"exchange": True}, topology="ring")
    assert [a.route() for a in agents] == sim.routes and round_ == sim.iterations
    accepted = [m for a in agents if isinstance(a, ExchangeAgent) for _, m in a.accepted]
    assert any(m.others for m in accepted)  # a three-route move crossed the wire too


def test_exchange_option_is_checked() -> None:
    world = random_world(3, 6, seed=1)
    with pytest.raises(ValueError, match="exchange must be a bool"):
        make_allocator("gaca", world, 0, exchange="yes")
    assert isinstance(make_allocator("cbba", world, 0, exchange=True), ExchangeAgent)
    assert np.array_equal(make_allocator("gaca", world, 0, exchange=True).believed_owners(),
                          make_allocator("gaca", world, 0).believed_owners())


@pytest.mark.parametrize("algorithm", ["gaca", "cbba"])
@pytest.mark.parametrize("topology", ["full", "ring"])
def test_robot_round_protocol_reproduces_the_simulator(algorithm: str, topology: str) -> None:
    """The ROS robot's round synchroniser (out of order, lost and resent copies) on the
    phase, with the options a world message carries."""
    from test_ros_rounds import Bus, assert_matches_simulator, outcomes

    from gaca_ros.wire.codec import WorldMessage

    world = random_world(6, 18, seed=10)
    options = {"exchange": True}
    msg = WorldMessage("w", world, algorithm, options=options, topology=topology)
    outs = outcomes(Bus(msg, seed=2, drop=0.2).run())
    assert_matches_simulator(world, algorithm, outs, options=options, topology=topology)


def test_short_pairs_are_reoptimised_exactly() -> None:
    """Against brute force over every division and order of two 3-task routes."""
    from itertools import combinations, permutations

    from gaca_ros.core.exchange import _best_split

    for seed in range(6):
        world = random_world(2, 6, seed=seed)
        mine, theirs = (0, 1, 2), (3, 4, 5)
        delta, (new_mine, new_theirs) = _best_split(world, 0, mine, 1, theirs)
        best = min(world.route_cost(0, p) + world.route_cost(1, q)
                   for k in range(7) for part in combinations(range(6), k)
                   for p in permutations(part)
                   for q in permutations([t for t in range(6) if t not in part]))
        got = world.route_cost(0, new_mine) + world.route_cost(1, new_theirs)
        assert sorted(new_mine + new_theirs) == list(range(6))
        assert got == pytest.approx(best, abs=1e-9)
        assert delta == pytest.approx(got - world.allocation_cost([mine, theirs]), abs=1e-9)


def test_three_small_routes_are_reoptimised_exactly() -> None:
    """Against brute force over every division of six tasks between three robots, each
    part in its best order."""
    from itertools import permutations, product

    from gaca_ros.core.exchange import _best_triple

    for seed in range(3):
        world = random_world(3, 6, seed=seed)
        routes = ((0, 1), (2, 3), (4, 5))
        delta, new = _best_triple(world, (0, 1, 2), routes)
        best_order = {}
        for agent in range(3):
            for subset in product((False, True), repeat=6):
                part = tuple(t for t in range(6) if subset[t])
                best_order[agent, part] = min(world.route_cost(agent, p)
                                              for p in permutations(part))
        best = min(sum(best_order[g, tuple(t for t in range(6) if owner[t] == g)]
                       for g in range(3)) for owner in product(range(3), repeat=6))
        got = sum(world.route_cost(g, r) for g, r in enumerate(new))
        assert sorted(t for r in new for t in r) == list(range(6))
        assert got == pytest.approx(best, abs=1e-9)
        assert delta == pytest.approx(got - world.allocation_cost(routes), abs=1e-9)


def test_a_pairwise_optimal_allocation_trades_around_three_robots() -> None:
    # no two of these routes improve together; robot 0 handing task 3 to robot 1 while
    # robot 1 hands task 2 to robot 2 does
    world = random_world(3, 6, seed=5)
    routes = ((4, 1, 0, 3), (2,), (5,))
    everyone = frozenset({0, 1, 2})
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr("gaca_ros.core.exchange.EXACT_TRIPLE", 0)
        assert all(propose(world, routes, a, everyone) == () for a in range(3))
    (move,) = propose(world, routes, 2, everyone)
    assert move.robots() == (2, 0, 1)
    gain = saving(world, routes, move)
    new, accepted = resolve(world, routes, {a: propose(world, routes, a, everyone)
                                            for a in range(3)}, everyone)
    assert len(accepted) == 1 and sorted(accepted[0].robots()) == [0, 1, 2]
    assert world.allocation_cost(new) == pytest.approx(world.allocation_cost(routes) - gain)
    assert new == ((4, 0, 1), (3,), (5, 2))
    # a triple naming a robot twice, losing a task, or naming a non-participant is refused
    for bad in (Move(2, 0, (5, 2), (4, 0, 1), ((0, (3,)),)),
                Move(2, 0, (5, 2), (4, 0, 1), ((1, ()),)),
                Move(2, 0, (5, 2), (4, 0, 1), ((7, (3,)),))):
        assert saving(world, routes, bad) is None
    assert resolve(world, routes, {2: (move,)}, frozenset({0, 2}))[1] == []
