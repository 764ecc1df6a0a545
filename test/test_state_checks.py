"""Semantic state checks: honest states always pass, states that would corrupt an allocator
never do, and a state that passes never makes an allocator raise."""

from __future__ import annotations

import copy
import dataclasses
import random
import tempfile
from pathlib import Path
from typing import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gaca_ros.core.algorithms import make_allocator
from gaca_ros.core.generate import paper_worlds
from gaca_ros.core.interface import AgentState, readonly
from gaca_ros.core import state_checks
from gaca_ros.core.state_checks import StateError, check_state
from gaca_ros.core.topology import adjacency_from_edges, topology_edges
from gaca_ros.core.world import World
from gaca_ros.wire.trust import Keystore

WORLD = next(iter(paper_worlds(1, sizes=(5,), seed=3)))
OPTIONS = {"gaca": {}, "cbba": {"score": "minsum"}}
Mutation = Callable[[AgentState], AgentState]


def run(world: World, algorithm: str, *, topology: str = "full", loss: float = 0.0,
        seed: int = 0, attacker: int | None = None, mutate: Mutation | None = None,
        checked: bool = True, rounds: int = 200) -> list:
    """A synchronous run in which robot ``attacker``'s states reach the others mutated,
    screened by ``check_state`` when ``checked``. Every honest state is checked too."""
    adj = adjacency_from_edges(world.n_agents, topology_edges(topology, world))
    agents = [make_allocator(algorithm, world, i, adjacency=adj, **OPTIONS[algorithm])
              for i in range(world.n_agents)]
    rng = random.Random(seed)
    for _ in range(rounds):
        for agent in agents:
            agent.local_step()
        states = [agent.outgoing_state() for agent in agents]
        for state in states:
            check_state(state, world.n_agents, world.n_tasks)  # honest: must pass
        seen = list(states)
        if attacker is not None and mutate is not None:
            evil = mutate(states[attacker])
            if checked:
                try:
                    check_state(evil, world.n_agents, world.n_tasks)
                except StateError:
                    evil = states[attacker]  # dropped: as if the honest one had arrived
            seen[attacker] = evil
        for i, agent in enumerate(agents):
            inbox = states if i == attacker else seen
            agent.incoming_states([s for s in inbox if s.sender in adj[i] and
                                   rng.random() >= loss])
        if all(agent.converged() for agent in agents):
            break
    return agents


def with_lists(state: AgentState, **arrays: np.ndarray) -> AgentState:
    dtypes = {"z": np.int64, "o": np.int64, "y": float, "s": float}
    return dataclasses.replace(state, **{k: readonly(v, dtypes[k]) for k, v in arrays.items()})


def z999(state: AgentState) -> AgentState:
    return with_lists(state, z=np.full(state.z.shape, 999))


@pytest.mark.parametrize("algorithm", ["gaca", "cbba"])
@pytest.mark.parametrize("topology, loss", [("full", 0.0), ("ring", 0.2), ("line", 0.1)])
def test_every_honest_state_passes(algorithm: str, topology: str, loss: float) -> None:
    for world in paper_worlds(1, sizes=(5, 10), seed=11):
        agents = run(world, algorithm, topology=topology, loss=loss)
        assert all(agent.converged() for agent in agents)


@pytest.mark.parametrize("algorithm", ["gaca", "cbba"])
def test_owner_999_breaks_an_unchecked_receiver_and_is_dropped_when_checked(
        algorithm: str) -> None:
    with pytest.raises((IndexError, ValueError)):  # what robots did before the check
        run(WORLD, algorithm, attacker=2, mutate=z999, checked=False)
    honest = run(WORLD, algorithm)
    attacked = run(WORLD, algorithm, attacker=2, mutate=z999)
    assert [a.route() for a in attacked] == [a.route() for a in honest]


def _gaca_state() -> AgentState:
    agents = run(WORLD, "gaca", rounds=1)
    agents[1].local_step()
    return agents[1].outgoing_state()


def _edit_payload(state: AgentState, edit: Callable[[dict], None]) -> AgentState:
    payload = copy.deepcopy(dict(state.payload))
    edit(payload)
    return dataclasses.replace(state, payload=payload)


def _swap_orders(state: AgentState) -> AgentState:
    o = np.array(state.o)
    o[o == 0] = 1  # two tasks at position 1 of one route, none at 0
    return with_lists(state, o=o)


@pytest.mark.parametrize("mutate, message", [
    (z999, r"state\.z: value 999 outside"),
    (lambda s: with_lists(s, z=np.full(s.z.shape, -10_000)), "outside"),
    (lambda s: with_lists(s, o=np.full(s.o.shape, 10_000)), r"state\.o"),
    (_swap_orders, "does not number a route"),
    (lambda s: with_lists(s, y=np.full(s.y.shape, -1.0)), "non-negative"),
    (lambda s: with_lists(s, s=np.full(s.s.shape, -3.0)), "timestamps"),
    (lambda s: dataclasses.replace(s, o=None), "order list"),
    (lambda s: _edit_payload(s, lambda p: p["undo"].update(tasks=[0, 0], z=[0, 0], o=[0, 1],
                                                          y=[1.0, 1.0])), "listed twice"),
    (lambda s: _edit_payload(s, lambda p: p["undo"].update(tasks=[0], z=[], o=[], y=[])),
     "differ in length"),
    (lambda s: _edit_payload(s, lambda p: p["undo"].update(tasks=[0], z=[77], o=[0],
                                                          y=[1.0])), r"undo\.z"),
    (lambda s: _edit_payload(s, lambda p: p.update(relay=[{
        "agent": 0, "iteration": 1, "digest": "x", "tasks": [1], "z": [0], "o": [99],
        "y": [0.0], "lost": False, "joins": []}])), r"relay\[0\]\.o"),
    (lambda s: _edit_payload(s, lambda p: p.pop("undo")), "payload"),
])
def test_semantically_bad_gaca_states_are_refused(mutate: Mutation, message: str) -> None:
    with pytest.raises(StateError, match=message):
        check_state(mutate(_gaca_state()), WORLD.n_agents, WORLD.n_tasks)


def test_cbba_states_with_foreign_winners_or_nan_bids_are_refused() -> None:
    state = run(WORLD, "cbba", rounds=1)[0].outgoing_state()
    with pytest.raises(StateError, match="winner outside"):
        check_state(z999(state), WORLD.n_agents, WORLD.n_tasks)
    with pytest.raises(StateError, match="non-finite bid"):
        check_state(with_lists(state, y=np.full(state.y.shape, np.nan)), WORLD.n_agents,
                    WORLD.n_tasks)
    with pytest.raises(StateError, match="shape"):
        check_state(with_lists(state, z=np.zeros(3)), WORLD.n_agents, WORLD.n_tasks)


@st.composite
def in_range_mutation(draw: st.DrawFn) -> Mutation:
    """A change that keeps every value in range but need not make sense."""
    n, m = WORLD.n_agents, WORLD.n_tasks
    field = draw(st.sampled_from(["z", "o", "y", "undo", "relay", "iteration"]))
    task = draw(st.integers(0, m - 1))
    owner = draw(st.integers(-m, n - 1))
    order = draw(st.integers(0, m - 1))
    bid = draw(st.sampled_from([0.0, 3.5, 1e9, float("inf")]))
    shift = draw(st.integers(-1, 1))  # further ahead needs keys (see the test below)

    def mutate(state: AgentState) -> AgentState:
        z, o, y = np.array(state.z), np.array(state.o), np.array(state.y)
        if field in ("z", "o", "y"):
            {"z": z, "o": o, "y": y}[field][task] = {"z": owner, "o": order, "y": bid}[field]
            return with_lists(state, z=z, o=o, y=y)

        def edit(payload: dict) -> None:
            if field == "undo":
                payload["undo"] = {"tasks": [task], "z": [owner], "o": [order], "y": [bid]}
            elif field == "relay":
                payload["relay"] = [{"agent": owner % n, "iteration": payload["iteration"],
                                     "digest": payload["digest"], "tasks": [task],
                                     "z": [owner], "o": [order], "y": [bid], "lost": False,
                                     "joins": []}]
            else:
                payload["iteration"] = max(0, payload["iteration"] + shift)
        return _edit_payload(state, edit)
    return mutate


@settings(max_examples=60, deadline=None)
@given(mutate=in_range_mutation(), seed=st.integers(0, 10_000))
def test_a_state_that_passes_never_makes_gaca_raise_or_conflict(mutate: Mutation,
                                                                seed: int) -> None:
    agents = run(WORLD, "gaca", attacker=2, mutate=mutate, seed=seed, loss=0.1)
    honest = [agent for agent in agents if agent.agent_id != 2]
    routes = [task for agent in honest for task in agent.route()]
    assert len(routes) == len(set(routes))  # no task in two honest robots' routes


def _conflicts(agents: list, attacker: int) -> bool:
    """Whether two honest robots hold the same task."""
    routes = [task for agent in agents if agent.agent_id != attacker for task in agent.route()]
    return len(routes) != len(set(routes))


def _ahead(shift: int) -> Mutation:
    return lambda state: _edit_payload(state, lambda p: p.update(
        iteration=p["iteration"] + shift))


def test_a_state_claiming_a_later_iteration_is_stopped_by_keys_not_by_checks() -> None:
    """Why this stays open without a keystore (it was a strict xfail: found 2026-12-16).

    A state whose ``iteration`` is 2-3 ahead of its sender's, with lists consistent with
    its digest, passes ``check_state`` and makes honest receivers adopt its lists and skip
    ahead (``GacaAgent._adopt``); under 10 % loss only some of them get it, and in a few
    seeds two honest robots then hold the same task (measured: shift 2 in 22 of 300 seeds,
    shift 3 in 3 of 300). No check on the state alone can refuse it, because it is exactly
    what an honest robot ahead sends, and adopting that is how a restarted or late robot
    (or the smaller side of a healed partition) rejoins: below, a robot restarted at
    iteration 1 rejoins only by adopting a neighbour's state three or more iterations
    ahead. A rule against states ahead would lock such robots out; a quorum of senders
    would not help either, since without keys one forger speaks under every id. What
    stops it is a keystore: a state under robot 2's id that robot 2 did not seal is
    dropped before it is decoded. (Robot 2 itself, holding its keys, could still lie: the
    algorithms assume honest robots, see docs/trust.md.)"""
    from gaca_ros.wire import codec
    from gaca_ros.wire.codec import StateMessage
    from gaca_ros.wire.trust import Trust, TrustError, create_keystore

    # 1. an honest robot ahead: a restarted robot adopts it (the behaviour a check would break)
    world = next(iter(paper_worlds(1, sizes=(10,), seed=3)))  # 7 rounds: time to restart
    adj = adjacency_from_edges(world.n_agents, topology_edges("full", world))
    agents = [make_allocator("gaca", world, i, adjacency=adj) for i in range(world.n_agents)]
    for round_ in range(30):
        if round_ == 3:
            agents[0] = make_allocator("gaca", world, 0, adjacency=adj)  # restarted
        for agent in agents:
            agent.local_step()
        states = [agent.outgoing_state() for agent in agents]
        if round_ == 3:
            behind = states[0].payload["iteration"]
            ahead = [s.payload["iteration"] - behind for s in states[1:]]
            assert min(ahead) >= 2  # every state it hears is ahead
            for state in states:
                check_state(state, world.n_agents, world.n_tasks)  # and passes
        for i, agent in enumerate(agents):
            agent.incoming_states([s for s in states if s.sender in adj[i]])
        if all(agent.converged() for agent in agents):
            break
    assert agents[0].counters.get("adopted", 0) >= 1 and not _conflicts(agents, -1)
    # 2. the forged state ahead passes the same checks and, without keys, can still win
    conflicted = [seed for seed in range(40) if _conflicts(
        run(WORLD, "gaca", attacker=2, mutate=_ahead(2), seed=seed, loss=0.1), 2)]
    assert conflicted, "the attack no longer works: update this test and docs/trust.md"
    # 3. with a keystore the forger's state never reaches the checks
    keys_dir = create_keystore(Path(tempfile.mkdtemp()) / "keys", robots=WORLD.n_agents)
    keys = Keystore.load(keys_dir)
    forged = _ahead(2)(run(WORLD, "gaca", rounds=1)[2].outgoing_state())
    text = codec.encode_state(StateMessage("w", 1, forged, conv=()),
                              n_agents=WORLD.n_agents, n_tasks=WORLD.n_tasks)
    receiver = Trust(keys, "robot/0")
    with pytest.raises(TrustError, match="unsigned"):  # an outsider: no seal at all
        receiver.open(text)
    signer, _ = receiver.open(Trust(keys, "robot/1").seal_to_robots(text, range(5)))
    with pytest.raises(TrustError, match="not_allowed"):  # an insider, not robot 2
        receiver.admit(signer, "state", {"sender": 2})


def _numbers_every_run(z: list[int], o: list[int]) -> bool:
    """The rule of ``o`` spelled out: each owner's (or unassigned run's) orders are
    0..k-1 once each, and an unassigned run's id names its smallest task."""
    runs: dict[int, list[int]] = {}
    for label, order in zip(z, o):
        runs.setdefault(label, []).append(order)
    return all(sorted(orders) == list(range(len(orders))) for orders in runs.values()) and \
        all(z.index(label) == -1 - label for label in runs if label < 0)


@settings(max_examples=400, deadline=None)
@given(st.integers(1, 8).flatmap(lambda m: st.tuples(
    st.lists(st.integers(-m, 2), min_size=m, max_size=m),
    st.lists(st.integers(0, m - 1), min_size=m, max_size=m))))
def test_the_vectorised_order_check_is_the_rule_it_states(lists):
    z, o = lists
    try:
        state_checks._gaca_encoding("lists", np.array(z), np.array(o))
        passed = True
    except StateError:
        passed = False
    assert passed == _numbers_every_run(z, o)
