"""GACA: each action type, each conflict type, consensus rules, convergence properties."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gaca_ros.core.gaca import GacaAgent, GacaConfig
from gaca_ros.core.gaca.actions import Action, CandidateTable, Kind, apply_action
from gaca_ros.core.gaca.allocation import Allocation
from gaca_ros.core.gaca import consensus
from gaca_ros.core.gaca.consensus import (Delta, Proposal, conflict_components,
                                          conflict_types, conflicts, resolve)
from gaca_ros.core.gaca.engine import commit_iteration, groups_of, validate
from gaca_ros.core.generate import random_world
from gaca_ros.core.metrics import allocation_problems
from gaca_ros.core.simulator import simulate
from gaca_ros.core.world import make_world

CONFIG = GacaConfig()


def initial(world) -> Allocation:
    return Allocation.initial(groups_of(world), world.n_agents, world.n_tasks)


def table(world, alloc: Allocation, config: GacaConfig = CONFIG) -> CandidateTable:
    return CandidateTable(world, groups_of(world), alloc, config)


def after(world, alloc: Allocation, action: Action, config: GacaConfig = CONFIG):
    return Allocation(*apply_action(world, groups_of(world), alloc, action, config),
                      world.n_agents)


def proposal(world, alloc: Allocation, action: Action | None, sender: int) -> Proposal:
    if action is None:
        return Proposal(sender, alloc)
    lists = apply_action(world, groups_of(world), alloc, action, CONFIG)
    return Proposal(sender, alloc, action, Delta.between(alloc, *lists))


LINE = [(float(x), 0.0) for x in range(5)]  # one preprocessing group 0-1-2-3-4


def test_full_group_claim_enters_at_the_nearer_endpoint():
    world = make_world([(5.0, 0.0)], LINE)
    config = GacaConfig(split_from_endpoint=False)
    action = table(world, initial(world), config).best_action(0)
    assert action.kind is Kind.FULL_CLAIM
    assert action.block == (4, 3, 2, 1, 0) and action.bid == pytest.approx(1.0)
    new = after(world, initial(world), action)
    assert new.routes[0] == (4, 3, 2, 1, 0) and not new.runs
    assert new.y[4] == pytest.approx(1.0) and new.y[0] == pytest.approx(1.0)


def test_split_claim_from_an_endpoint_stops_inside_the_group():
    world = make_world([(5.0, 0.0)], LINE)
    action = table(world, initial(world)).best_action(0)
    assert action.kind is Kind.SPLIT_CLAIM and action.root == 4 and action.block[-1] != 0
    new = after(world, initial(world), action)
    assert new.routes[0] == action.block and len(new.runs) == 1


def test_split_claim_from_an_interior_root_leaves_a_canonical_residual():
    world = make_world([(2.0, 0.4)], LINE)
    alloc = initial(world)
    action = table(world, alloc).best_action(0)
    assert action.kind is Kind.SPLIT_CLAIM and action.root == 2
    # c_split = reconnect (no other group: 0) minus the severed unit edge
    assert action.bid == pytest.approx(0.4 - 1.0)
    new = after(world, alloc, action)
    residual = [t for t in range(5) if t not in action.block]
    assert new.runs == {-(1 + min(residual)): tuple(residual)}
    assert new.o[residual].tolist() == list(range(len(residual)))


def test_full_steal_takes_a_whole_route_when_the_stealer_connects_cheaper():
    world = make_world([(40.0, 0.0), (-1.0, 0.0)], [(0.0, 0.0), (1.0, 0.0)])
    alloc = initial(world)
    far = Action(Kind.FULL_CLAIM, 0, (1, 0), -1, -1, 39.0, 39.0)
    alloc = after(world, alloc, far)
    action = table(world, alloc).best_action(1)
    assert action.kind is Kind.FULL_STEAL and action.source == 0 and action.cut == 1
    assert action.block == (0, 1)  # entered at the nearer end, order inverted
    new = after(world, alloc, action)
    assert new.routes == ((), (0, 1))
    assert new.phi(world, "true") < alloc.phi(world, "true")


def test_split_steal_takes_the_tail_from_an_interior_task():
    world = make_world([(0.0, -1.0), (30.0, 1.0)],
                       [(0.0, 0.0), (1.0, 0.0), (30.0, 0.0), (31.0, 0.0)])
    alloc = initial(world)
    for block, bid in (((0, 1), 1.0), ((2, 3), 29.0)):
        alloc = after(world, alloc, Action(Kind.FULL_CLAIM, 0, block,
                                           int(alloc.z[block[0]]), -1, bid, bid))
    assert alloc.routes[0] == (0, 1, 2, 3)
    action = table(world, alloc).best_action(1)
    assert action.kind is Kind.SPLIT_STEAL and action.cut == 2 and action.block[0] == 2
    new = after(world, alloc, action)
    assert new.routes == ((0, 1), (2, 3))


def test_steals_must_beat_the_stored_bid():
    world = make_world([(-1.0, 0.0), (5.0, 0.0)], [(0.0, 0.0), (1.0, 0.0)])
    alloc = initial(world)
    alloc = after(world, alloc, Action(Kind.FULL_CLAIM, 0, (0, 1), -1, -1, 1.0, 1.0))
    bids, connection, valid = table(world, alloc).score(1)
    assert not valid.any()  # agent 1 (4 away) cannot beat agent 0's entry bid of 1
    assert table(world, alloc).best_action(1) is None


def two_claims(world):
    alloc = initial(world)
    tab = table(world, alloc)
    return alloc, tab


def test_claim_conflict_and_lowest_phi_wins():
    world = make_world([(-1.0, 0.0), (-3.0, 0.0)], [(0.0, 0.0), (1.0, 0.0)])
    alloc, tab = two_claims(world)
    a, b = tab.best_action(0), tab.best_action(1)
    pa, pb = proposal(world, alloc, a, 0), proposal(world, alloc, b, 1)
    assert conflict_types(pa, pb) == {"claim", "ordering"}
    z, o, y, winners = resolve(world, alloc, [pa, pb], CONFIG)
    assert winners == [0] and set(np.flatnonzero(z == 0)) == {0, 1}


def test_prerequisite_conflict_between_a_steal_and_the_victims_own_claim():
    world = make_world([(40.0, 0.0), (-1.0, 0.0)],
                       [(0.0, 0.0), (1.0, 0.0), (60.0, 0.0), (61.0, 0.0)])
    alloc = initial(world)
    alloc = after(world, alloc, Action(Kind.FULL_CLAIM, 0, (1, 0), -2, -1, 39.0, 39.0))
    tab = table(world, alloc)
    steal = tab.best_action(1)
    claim = tab.match(0, (2, 3), int(alloc.z[2]))
    assert steal.kind is Kind.FULL_STEAL and claim is not None
    ps, pc = proposal(world, alloc, steal, 1), proposal(world, alloc, claim, 0)
    assert "prerequisite" in conflict_types(ps, pc)
    # one component; the steal lowers total cost, the claim raises it: the steal wins
    assert len(conflict_components([ps, pc])) == 1
    assert resolve(world, alloc, [ps, pc], CONFIG)[3] == [1]


def test_donation_conflict_between_split_claims_on_one_group():
    world = make_world([(1.0, 0.3), (3.0, 0.3)], LINE)
    alloc = initial(world)
    tab = table(world, alloc)
    left = tab.match(0, (1, 0), int(alloc.z[0]))       # split at 1 towards 0: leaves 2-4
    right = tab.match(1, (3, 4), int(alloc.z[0]))      # split at 3 towards 4: leaves 0-2
    assert left.kind is Kind.SPLIT_CLAIM and right.kind is Kind.SPLIT_CLAIM
    pl, pr = proposal(world, alloc, left, 0), proposal(world, alloc, right, 1)
    assert not (pl.claimed & pr.claimed)
    assert "donation" in conflict_types(pl, pr)
    assert len(resolve(world, alloc, [pl, pr], CONFIG)[3]) == 1


def test_ordering_conflict_alone_is_resolved_by_lowest_phi():
    world = make_world([(0.0, 5.0), (4.0, 5.0)], LINE)
    alloc = initial(world)
    gid = int(alloc.z[0])
    reversed_o = Delta((0, 1, 2, 3, 4), (gid,) * 5, (4, 3, 2, 1, 0), (np.inf,) * 5)
    shifted = Delta((0, 1), (gid, gid), (1, 0), (np.inf, np.inf))
    pa, pb = Proposal(0, alloc, None, reversed_o), Proposal(1, alloc, None, shifted)
    assert conflict_types(pa, pb) == {"ordering"}
    z, o, y, winners = resolve(world, alloc, [pa, pb], CONFIG)
    assert winners == [0] and o[:5].tolist() == [4, 3, 2, 1, 0]  # equal Phi: lower id


def test_independent_components_are_all_granted():
    world = make_world([(-1.0, 0.0), (101.0, 0.0)],
                       [(0.0, 0.0), (1.0, 0.0), (100.0, 0.0), (99.0, 0.0)])
    alloc, tab = two_claims(world)
    pa = proposal(world, alloc, tab.best_action(0), 0)
    pb = proposal(world, alloc, tab.best_action(1), 1)
    assert conflict_types(pa, pb) == set()
    assert resolve(world, alloc, [pa, pb], CONFIG)[3] == [0, 1]


def test_uncontested_values_every_sender_reports_are_propagated():
    world = make_world([(0.0, 5.0), (4.0, 5.0)], LINE)
    alloc = initial(world)
    gid = int(alloc.z[0])
    same = Delta((0, 1), (gid, gid), (1, 0), (np.inf, np.inf))
    z, o, _, winners = resolve(world, alloc, [Proposal(0, alloc, None, same),
                                              Proposal(1, alloc, None, same)], CONFIG)
    assert o[:2].tolist() == [1, 0]


def test_greedy_winners_grant_independent_actions_inside_one_component():
    # agent 0 steals agent 1's far-entered route while 1 and 2 both claim group (2, 3):
    # the component is 0 - 1 - 2 (prerequisite, then claim) but 0 and 2 are independent
    world = make_world([(-1.0, 0.0), (-40.0, 0.0), (5.0, 0.0)],
                       [(0.0, 0.0), (1.0, 0.0), (3.0, 0.0), (3.5, 0.0)])
    alloc = initial(world)
    alloc = after(world, alloc, Action(Kind.FULL_CLAIM, 1, (0, 1), int(alloc.z[0]), -1,
                                       40.0, 40.0))
    tab = table(world, alloc)
    actions = [tab.best_action(k) for k in range(3)]
    assert [a.kind for a in actions] == [Kind.FULL_STEAL, Kind.FULL_CLAIM, Kind.FULL_CLAIM]
    props = [proposal(world, alloc, a, k) for k, a in enumerate(actions)]
    assert len(conflict_components(props)) == 1
    assert conflict_types(props[0], props[2]) == set()
    assert resolve(world, alloc, props, GacaConfig(winners="component"))[3] == [0]
    assert resolve(world, alloc, props, GacaConfig(winners="greedy"))[3] == [0, 2]


def test_forged_proposals_are_rejected_and_counted():
    world = make_world([(-1.0, 0.0), (9.0, 0.0)], LINE)
    alloc = initial(world)
    forged = Delta((2,), (1,), (0,), (0.5,))  # claims one interior task out of order
    assert validate(world, alloc, CONFIG, 1, forged) is None
    outcome = commit_iteration(world, alloc, CONFIG, {0: Delta((), (), (), ()), 1: forged})
    assert outcome.invalid == (1,) and not outcome.changed


def test_zero_and_single_task_worlds():
    empty = simulate(make_world([(0.0, 0.0), (1.0, 1.0)], []), "gaca")
    assert empty.converged and empty.cost == 0.0 and empty.iterations == 1
    one = simulate(make_world([(0.0, 0.0), (3.0, 4.0)], [(3.0, 3.0)]), "gaca")
    assert one.converged and one.routes == [[], [0]] and one.cost == pytest.approx(1.0)


def test_coincident_points_are_deterministic():
    world = make_world([(1.0, 1.0)] * 3, [(1.0, 1.0)] * 4 + [(2.0, 2.0)] * 2)
    first = simulate(world, "gaca")
    assert first.converged and not allocation_problems(world, first.routes)
    assert simulate(world, "gaca").routes == first.routes


def test_iteration_cap_reports_non_convergence():
    result = simulate(random_world(10, 30, seed=2), "gaca", max_rounds=1)
    assert not result.converged and result.cost is None and "within 1 rounds" in result.reason


def test_unknown_options_are_rejected():
    with pytest.raises(ValueError, match="unknown GACA option"):
        GacaAgent(make_world([(0, 0)], []), 0, colour="red")
    with pytest.raises(ValueError, match="c_split"):
        GacaConfig(c_split="nope")


@settings(max_examples=40, deadline=None)
@given(n_agents=st.integers(1, 7), n_tasks=st.integers(0, 22), seed=st.integers(0, 10**6))
def test_converged_allocations_are_conflict_free_and_agreed(n_agents, n_tasks, seed):
    world = random_world(n_agents, n_tasks, seed=seed)
    result = simulate(world, "gaca")
    assert result.converged, result.reason
    assert allocation_problems(world, result.routes) == []
    assert result.cost == pytest.approx(world.allocation_cost(result.routes))
    assert simulate(world, "gaca").routes == result.routes  # same world, same result


@pytest.mark.parametrize("topology", ["line", "ring", "star", "range:18"])
def test_partial_topologies_reach_the_fully_connected_allocation(topology):
    for k in range(3):
        world = random_world(8, seed=5, index=k)
        full = simulate(world, "gaca")
        part = simulate(world, "gaca", topology=topology)
        if part.reason and "disconnected" in part.reason:
            continue
        assert part.converged and part.routes == full.routes
        assert part.iterations >= full.iterations


@pytest.mark.parametrize("loss", [0.1, 0.3])
def test_message_loss_delays_but_never_changes_the_allocation(loss):
    for k in range(4):
        world = random_world(10, seed=9, index=k)
        clean = simulate(world, "gaca")
        lossy = simulate(world, "gaca", loss=loss, seed=k)
        assert lossy.converged and lossy.routes == clean.routes
        assert lossy.iterations >= clean.iterations


def test_the_short_circuit_conflict_test_agrees_with_the_four_types(monkeypatch):
    """``conflicts`` (what the conflict graph and the winners use) stops at the first
    incompatibility: on every pair of proposals of real commits it says what
    ``conflict_types`` says, and some pairs of each verdict were seen."""
    seen = {True: 0, False: 0}
    real = consensus.conflict_components

    def checked(proposals):
        for k, a in enumerate(proposals):
            for b in proposals[k + 1:]:
                verdict = conflicts(a, b)
                assert verdict == bool(conflict_types(a, b)) == conflicts(b, a)
                seen[verdict] += 1
        return real(proposals)

    monkeypatch.setattr(consensus, "conflict_components", checked)
    for seed in range(3):
        world = random_world(6, 18, seed=seed)
        simulate(world, "gaca")
    assert seen[True] and seen[False]
