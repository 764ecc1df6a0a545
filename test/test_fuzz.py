"""Fuzzing the receive path: the codec's state decoding, the round synchroniser, a real node.

Mutations start from valid states of a real run (every algorithm) and break them the ways a
buggy, stale or hostile peer would: truncated or non-JSON text, wrong types and lengths,
NaN/inf bids, another world's or algorithm's id, spoofed senders (out of range, not a
neighbour, claiming to be the receiver), replayed and future rounds, duplicates, forged
final states, deeply nested and oversized messages, and schema-valid states that mean
nothing in the world (owners, orders and group ids out of range, inconsistent lists:
``semantics``, see ``core.state_checks``). Whatever arrives, no exception may
escape, every drop is counted under a reason, and the robot allocates the next valid world
exactly as the simulator does. Generation is seeded (``derandomize``), so runs repeat.
"""

from __future__ import annotations

import json
import random
from collections import Counter
from typing import Any, Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gaca_ros.wire import codec
from gaca_ros.wire.codec import REASONS, CodecError, StateMessage, WorldMessage
from gaca_ros.core.algorithms import ALGORITHMS
from gaca_ros.core.state_checks import StateError, check_state
from gaca_ros.core.generate import random_world
from gaca_ros.core.simulator import simulate
from gaca_ros.core.topology import diameter, world_adjacency
from gaca_ros.ros.protocol.rounds import DROP_REASONS, RoundSync, RoundTiming, start_world

WORLD = random_world(5, 8, seed=2, name="fuzz")
TOPOLOGY = "ring"  # robot 0 hears 1 and 4 only: 2 and 3 are strangers to it
WORLD_ID = "fuzz:1"
RECEIVER = 0
N, M = WORLD.n_agents, WORLD.n_tasks
ADJACENCY = world_adjacency(WORLD, TOPOLOGY)
DEPTH = diameter(ADJACENCY)
NEIGHBOURS = ADJACENCY[RECEIVER]
#: Message limit of the codec-level fuzz: small, so oversized messages stay cheap to make.
MAX_BYTES = 64 * 1024
#: Examples of the hypothesis fuzz; each sends KINDS mutated states per algorithm.
EXAMPLES = 1100
KINDS = 4


def templates(algorithm: str) -> list[dict[str, Any]]:
    """Valid wire states (as JSON objects) of rounds 1-3 of a real run of ``algorithm``,
    sent by the receiver's neighbours (strangers and the receiver itself are mutations)."""
    captured: list[StateMessage] = []

    def observe(round_, agents, states):
        if round_ <= 3:
            captured.extend(StateMessage(WORLD_ID, round_, s, conv=(round_ == 3,) * DEPTH)
                            for s in states if s.sender in NEIGHBOURS)

    simulate(WORLD, algorithm, topology=TOPOLOGY, observer=observe)
    return [json.loads(codec.encode_state(m, n_agents=N, n_tasks=M)) for m in captured]


TEMPLATES = {algorithm: templates(algorithm) for algorithm in ALGORITHMS}

# ------------------------------------------------------------------- mutations
#
# Each mutation turns a valid wire object into text and names the drop reasons it may
# cause; ``None`` means any outcome is fine, including acceptance (a mutation that happens
# to keep the message valid, or a valid state the synchroniser then judges).

Mutation = Callable[[dict[str, Any], random.Random], str | bytes]

WRONG_VALUES = [None, True, False, 0, -1, 2**63, 1.5, -0.0, "", "x" * 300, [], [None],
                [[1]], {}, {"a": 1}, [1.5] * M, ["1"] * M]


def dumps(obj: Any) -> str:
    return json.dumps(obj, separators=(",", ":"))


def with_field(obj: dict[str, Any], key: str, value: Any) -> str:
    return dumps({**obj, key: value})


def truncate(obj, rng):
    text = dumps(obj)
    return text[:rng.randrange(len(text))]


def garbage(obj, rng):
    return bytes(rng.randrange(256) for _ in range(rng.randrange(1, 64)))


def flip(obj, rng):
    text = bytearray(dumps(obj).encode())
    for _ in range(rng.randint(1, 4)):
        text[rng.randrange(len(text))] = rng.randrange(256)
    return bytes(text)


def not_an_object(obj, rng):
    return rng.choice([dumps(list(obj.values())[:3]), '"state"', "null", "42", "[]", ""])


def deep(obj, rng):
    depth = rng.choice([100, 5_000, 30_000])  # past the C parser's recursion guard, in size
    if rng.random() < 0.5:
        return "[" * depth + "]" * depth
    return dumps(obj)[:-1] + ',"pad":' + "[" * depth + "]" * depth + "}"


def huge(obj, rng):
    return with_field(obj, "payload", {"blob": "x" * (MAX_BYTES + rng.randrange(4096))})


def bad_kind(obj, rng):
    return with_field(obj, "kind", rng.choice(["world", "result", "oracle", "", 1, None]))


def bad_version(obj, rng):
    return with_field(obj, "v", rng.choice([0, 2, 99, "1", 1.0, None, True]))


def other_world(obj, rng):
    return with_field(obj, "world_id", rng.choice(["fuzz:0", "fuzz:2", "", 7, None, [WORLD_ID]]))


def other_algorithm(obj, rng):
    others = [a for a in ALGORITHMS if a != obj["algorithm"]]
    return with_field(obj, "algorithm", rng.choice([*others, "milp", "", 3]))


def sender_outside(obj, rng):
    return with_field(obj, "sender", rng.choice([N, N + 1, 10**9, -1, -(10**9)]))


def sender_mistyped(obj, rng):
    return with_field(obj, "sender", rng.choice([True, 1.0, "1", None, [1]]))


def sender_stranger(obj, rng):
    return with_field(obj, "sender", rng.choice([2, 3]))


def sender_receiver(obj, rng):
    return with_field(obj, "sender", RECEIVER)


def wrong_type(obj, rng):
    return with_field(obj, rng.choice(sorted(obj)), rng.choice(WRONG_VALUES))


def missing_field(obj, rng):
    key = rng.choice(sorted(obj))
    return dumps({k: v for k, v in obj.items() if k != key})


def unknown_field(obj, rng):
    return with_field(obj, rng.choice(["zz", "Round", "__proto__"]), 1)


def wrong_length(obj, rng):
    key = rng.choice([k for k in ("z", "y", "s", "o") if isinstance(obj[k], list)])
    items = list(obj[key])
    if items and rng.random() < 0.5:
        del items[rng.randrange(len(items)):]
    else:
        items.extend(items[:1] * rng.randint(1, 5))
    return with_field(obj, key, items)


def bad_conv(obj, rng):
    return with_field(obj, "conv", [True] * rng.choice([0, DEPTH + 1, DEPTH + 7]))


def too_many_conv(obj, rng):
    return with_field(obj, "conv", [False] * 1001)


def non_finite(obj, rng):
    key = rng.choice(["y", "s"])
    text = with_field(obj, key, ["@"] + obj[key][1:])
    return text.replace('"@"', rng.choice(["NaN", "Infinity", "-Infinity", "1e999",
                                           "-1e999"]))


def null_cost(obj, rng):
    return with_field(obj, "s", [None] + obj["s"][1:])


def replay(obj, rng):
    return with_field(obj, "round", rng.randint(1, 3))


def future(obj, rng):
    return with_field(obj, "round", rng.choice([10**6, 2**62]))


def non_positive_round(obj, rng):
    return with_field(obj, "round", rng.choice([0, -1]))


def forged_final(obj, rng):
    return dumps({**obj, "final": True, "stop": rng.choice([None, 0, 1, 5, 10**6]),
                  "converged": rng.choice([None, True, False])})


def owner_outside(obj, rng):
    return with_field(obj, "z", [rng.choice([N, 999, 10**6])] * M)


def group_outside(obj, rng):
    """A GACA group id (``-(1 + task)``) of a task the world does not have; for CBBA an
    unassigned marker it does not use."""
    return with_field(obj, "z", [-(M + 1 + rng.randrange(1000))] * M)


def order_outside(obj, rng):
    if obj["o"] is None:  # CBBA has no order list: a winner it cannot have instead
        return with_field(obj, "z", [-2 - rng.randrange(M)] * M)
    return with_field(obj, "o", [M + rng.randrange(1000)] + obj["o"][1:])


def order_clash(obj, rng):
    """Two tasks at one position of a route (every value in range)."""
    if obj["o"] is None:
        return with_field(obj, "s", [-3.0] * N)  # CBBA: timestamps before time began
    return dumps({**obj, "z": [obj["sender"]] * M, "o": [0] * M})


def inconsistent_lists(obj, rng):
    """GACA's undo record with lists of different lengths (CBBA's payload has no fields:
    any field breaks its schema)."""
    return with_field(obj, "payload", {**obj["payload"], "undo": {
        "tasks": [0, 1], "z": [0], "o": [], "y": [0.0, 0.0, 0.0]}})


def valid(obj, rng):
    return dumps(obj)


#: What a state the codec accepts may become at the synchroniser.
JUDGED = frozenset({"stale", "duplicate", "accepted", "finished"})
MUTATIONS: dict[str, tuple[Mutation, frozenset[str] | None]] = {
    "truncate": (truncate, frozenset({"json"})),
    "garbage": (garbage, None),
    "flip": (flip, None),
    "not_an_object": (not_an_object, frozenset({"json"})),
    "deep": (deep, frozenset({"json", "schema"})),
    "huge": (huge, frozenset({"size"})),
    "bad_kind": (bad_kind, frozenset({"kind"})),
    "bad_version": (bad_version, frozenset({"version"})),
    "other_world": (other_world, frozenset({"world_id"})),
    "other_algorithm": (other_algorithm, frozenset({"algorithm"})),
    "sender_outside": (sender_outside, frozenset({"sender"})),
    "sender_mistyped": (sender_mistyped, frozenset({"schema"})),
    "sender_stranger": (sender_stranger, frozenset({"not_neighbour"})),
    "sender_receiver": (sender_receiver, frozenset({"spoofed"})),
    "wrong_type": (wrong_type, None),
    "missing_field": (missing_field, frozenset(REASONS) - {"stale"}),
    "unknown_field": (unknown_field, frozenset({"schema"})),
    "wrong_length": (wrong_length, frozenset({"length"})),
    "bad_conv": (bad_conv, frozenset({"length"})),
    "too_many_conv": (too_many_conv, frozenset({"length"})),
    "non_finite": (non_finite, frozenset({"nan"})),
    "null_cost": (null_cost, frozenset({"nan"})),
    "replay": (replay, JUDGED),
    "future": (future, frozenset({"future"})),
    "non_positive_round": (non_positive_round, frozenset({"schema"})),
    "forged_final": (forged_final, frozenset({"accepted", "finished"})),
    "owner_outside": (owner_outside, frozenset({"semantics"})),
    "group_outside": (group_outside, frozenset({"semantics"})),
    "order_outside": (order_outside, frozenset({"semantics"})),
    "order_clash": (order_clash, frozenset({"semantics"})),
    "inconsistent_lists": (inconsistent_lists, frozenset({"semantics", "schema"})),
    "valid": (valid, JUDGED),
}
#: Every reason the receive path has, and the receiver-side ones besides the codec's.
ALL_REASONS = (set(REASONS) - {"world", "stale"}) | set(DROP_REASONS) | {"spoofed",
                                                                         "semantics"}


class Receiver:
    """Robot 0's receive path without ROS: decode as the node does, then offer to the
    synchroniser (a fresh one whenever a forged final state has ended the last)."""

    def __init__(self, algorithm: str) -> None:
        self.algorithm = algorithm
        self.now = 0.0
        self.sync = self._fresh()

    def _fresh(self) -> RoundSync:
        sync = start_world(WorldMessage(WORLD_ID, WORLD, self.algorithm, topology=TOPOLOGY),
                           RECEIVER, now=self.now, timing=RoundTiming(round_timeout=1e9,
                                                                      dropout_timeout=1e9))
        assert isinstance(sync, RoundSync)
        sync.start(self.now)
        return sync

    def receive(self, text: str | bytes) -> str:
        """What became of one message: a drop reason, ``accepted`` or ``finished`` (the
        robot had stopped; the state only earns a rate-limited reply)."""
        self.now += 0.01
        try:
            msg = codec.decode_state(text, world_id=WORLD_ID, algorithm=self.algorithm,
                                     n_agents=N, n_tasks=M, max_bytes=MAX_BYTES)
            check_state(msg.state, N, M)
        except CodecError as exc:
            return exc.reason
        except StateError:
            return "semantics"
        if msg.sender == RECEIVER:
            return "spoofed"  # what the node does with a state that is not its echo
        if self.sync.finished:
            self.sync = self._fresh()
        before = Counter(self.sync.counters.dropped)
        self.sync.offer(msg, self.now)
        self.sync.tick(self.now)
        dropped = self.sync.counters.dropped - before
        assert sum(dropped.values()) <= 1
        if dropped:
            return next(iter(dropped))
        return "finished" if self.sync.finished else "accepted"


def test_every_mutation_is_dropped_for_its_reason_and_nothing_escapes():
    receivers = {algorithm: Receiver(algorithm) for algorithm in ALGORITHMS}
    tally: Counter[str] = Counter()
    names = sorted(MUTATIONS)

    @settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None)
    @given(kinds=st.lists(st.sampled_from(names), min_size=KINDS, max_size=KINDS),
           seed=st.integers(0, 2**32 - 1))
    def fuzz(kinds: list[str], seed: int) -> None:
        rng = random.Random(seed)
        for algorithm, receiver in receivers.items():
            for kind in kinds:
                mutate, expected = MUTATIONS[kind]
                template = rng.choice(TEMPLATES[algorithm])
                outcome = receiver.receive(mutate(template, rng))
                assert outcome in ALL_REASONS | {"accepted", "finished"}, (kind, outcome)
                assert expected is None or outcome in expected, (kind, outcome)
                tally[outcome] += 1

    fuzz()
    assert sum(tally.values()) == EXAMPLES * KINDS * len(ALGORITHMS)
    assert ALL_REASONS <= set(tally), sorted(ALL_REASONS - set(tally))
    assert tally["accepted"] > 0


# ------------------------------------------- the native decoder against the node walk

#: Values a nested mutation puts anywhere in a state: beside WRONG_VALUES, the edges where
#: msgspec and the nodes could disagree (64-bit bounds, integers where floats go and the
#: reverse, huge and negative-zero floats, multi-byte text at the length limits).
EDGE_VALUES = [*WRONG_VALUES, 2**63 - 1, -2**63, -2**63 - 1, 10**400, 1e308, -1e-300, 7,
               7.0, -7, "\u00e9" * 128, "\u00e9" * 129, "x" * 256, "x" * 257, [0] * M,
               [0.5] * M, [None] * M, [2**63] * M, [7] * N, list(range(M))]


def nested_mutation(obj: Any, rng: random.Random) -> str:
    """A state with one value deep inside it (payload, relay entries, list items) replaced,
    removed or joined by an unknown key: the native types check every level."""
    obj = json.loads(dumps(obj))
    node, key = obj, None
    while True:  # walk down to a random value
        keys = list(node) if isinstance(node, dict) else list(range(len(node)))
        if not keys:
            break
        key = rng.choice(keys)
        child = node[key]
        if not isinstance(child, (dict, list)) or not child or rng.random() < 0.3:
            break
        node = child
    action = rng.random()
    if isinstance(node, dict) and action < 0.15:
        node.pop(key, None)
    elif isinstance(node, dict) and action < 0.25:
        node["unknown"] = 1
    elif key is not None:
        node[key] = rng.choice(EDGE_VALUES)
    return dumps(obj)


def decoded(text: str | bytes, algorithm: str) -> tuple[Any, ...]:
    """What the codec makes of a state: its reason and message, or its every field (arrays
    with dtype and writability)."""
    try:
        msg = codec.decode_state(text, world_id=WORLD_ID, algorithm=algorithm, n_agents=N,
                                 n_tasks=M, max_bytes=MAX_BYTES)
    except CodecError as exc:
        return ("refused", exc.reason, str(exc))

    def plain(value: Any) -> Any:
        if isinstance(value, np.ndarray):
            return ("array", value.dtype.str, value.tolist(), value.flags.writeable)
        if isinstance(value, dict):
            return {k: plain(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return (type(value).__name__, [plain(v) for v in value])
        return (type(value).__name__, value)

    state = msg.state
    return ("accepted", msg.world_id, msg.round, msg.conv, msg.final, msg.stop,
            msg.converged, plain({"algorithm": state.algorithm, "sender": state.sender,
                                  "step": state.step, "z": state.z, "y": state.y,
                                  "s": state.s, "o": state.o, "done": state.done,
                                  "payload": state.payload}))


def test_states_are_checked_natively_for_every_algorithm():
    for algorithm in ALGORITHMS:
        assert codec.default_codec().checks_natively("state", algorithm, N, M), algorithm


def test_the_native_decoder_gives_every_state_the_node_walks_verdict(monkeypatch):
    """Over every mutation above and nested ones at the native types' edges, decoding with
    the native pass gives what the node walk alone gives: the same reason and message for
    a refusal, the same values, types and arrays for an acceptance."""
    rng = random.Random(13)
    cases = []
    for algorithm in ALGORITHMS:
        for _ in range(600):
            template = rng.choice(TEMPLATES[algorithm])
            if rng.random() < 0.5:
                text = nested_mutation(template, rng)
            else:
                text = MUTATIONS[rng.choice(sorted(MUTATIONS))][0](template, rng)
            cases.append((text, algorithm))
    native = [decoded(text, algorithm) for text, algorithm in cases]
    monkeypatch.setattr(codec, "native_decoder", lambda node, ctx: None)
    walked = [decoded(text, algorithm) for text, algorithm in cases]
    for (text, _), got, want in zip(cases, native, walked):
        assert got == want, text
    verdicts = Counter(outcome[0] for outcome in walked)
    assert verdicts["accepted"] > 100 and verdicts["refused"] > 100, verdicts


# ----------------------------------------------------------------- a real node

rclpy = pytest.importorskip("rclpy")

from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from gaca_ros.ros.nodes import qos  # noqa: E402
from gaca_ros.ros.protocol import topics  # noqa: E402
from gaca_ros.ros.nodes.robot import RobotNode  # noqa: E402

#: Mutated states pushed through the node.
NODE_MESSAGES = 1500
#: Codec reasons the node batch must produce (the protocol's are the synchroniser's).
NODE_REASONS = {"json", "size", "kind", "version", "schema", "world_id", "algorithm",
                "sender", "length", "nan", "spoofed", "semantics"}
#: Rounds of the after-fuzz world for which forged, semantically bad states wait in the
#: robots' inboxes (a state of a later round is buffered, and used unless checked first).
FORGED_ROUNDS = range(2, 9)


def test_a_real_node_survives_the_flood_and_then_allocates_like_the_simulator(ros_context,
                                                                               wait_until):
    """Robot 0 of a 5-robot world whose other robots never come (the fuzzer stands in for
    their endpoints, so the robot starts round 1 at once, and is the only other publisher);
    the fuzzer floods the state topic, then robot 1 joins for a 2-robot world, which must
    run exactly as in the simulator although each robot finds schema-valid states with
    owner 999 under the other's id waiting for its later rounds (before the semantic
    check both robots raised IndexError and gave the world up)."""
    executor = SingleThreadedExecutor(context=ros_context)
    slow = [Parameter(k, value=v) for k, v in (
        ("round_timeout", 30.0), ("dropout_timeout", 60.0), ("resend_period", 5.0),
        ("max_message_bytes", MAX_BYTES), ("fleet_size", N))]
    target = RobotNode(0, context=ros_context, parameter_overrides=slow)
    fuzzer = rclpy.create_node("fuzzer", context=ros_context)
    results: list[String] = []
    fuzzer.create_subscription(String, topics.RESULT, results.append, qos.result())
    world_pub = fuzzer.create_publisher(String, topics.WORLD, qos.world())
    state_pub = fuzzer.create_publisher(String, topics.STATE, qos.state(N))
    for _ in range(N - 1):
        fuzzer.create_publisher(String, topics.STATE, qos.state(N))
        fuzzer.create_subscription(String, topics.STATE, lambda _: None, qos.state(N))
    for node in (target, fuzzer):
        executor.add_node(node)

    def spin_until(done: Callable[[], bool]) -> None:
        wait_until(done, step=lambda: executor.spin_once(timeout_sec=0.02),
                   what="the nodes to get there")

    try:
        world_pub.publish(String(data=codec.encode_world(
            WorldMessage(WORLD_ID, WORLD, "cbba", topology=TOPOLOGY))))
        spin_until(lambda: target.status().round >= 1)
        rng = random.Random(11)
        names = sorted(MUTATIONS)
        sent = 0
        while sent < NODE_MESSAGES:
            for _ in range(min(8, NODE_MESSAGES - sent)):  # a burst the history holds
                kind = rng.choice(names)
                text = MUTATIONS[kind][0](rng.choice(TEMPLATES["cbba"]), rng)
                data = text.decode(errors="replace") if isinstance(text, bytes) else text
                state_pub.publish(String(data=data))
                sent += 1
            spin_until(lambda: target.status().received >= sent)
        assert target.status().received == NODE_MESSAGES
        dropped = target.status().dropped
        assert NODE_REASONS <= set(dropped), sorted(NODE_REASONS - set(dropped))
        assert set(dropped) <= ALL_REASONS

        second = RobotNode(1, context=ros_context, parameter_overrides=slow)
        executor.add_node(second)
        pair = random_world(2, 5, seed=3, name="after-fuzz")
        world_pub.publish(String(data=codec.encode_world(WorldMessage("fuzz:3", pair,
                                                                      "gaca"))))
        robots = (target, second)
        spin_until(lambda: all(r.status().world == "fuzz:3" for r in robots))
        forged = forged_states(pair, "fuzz:3")
        for text in forged:
            state_pub.publish(String(data=text))
        # each robot drops the states under the other's id as semantics, its own as spoofed
        spin_until(lambda: all(r.status().dropped.get("semantics") == len(forged) // 2 and
                               r.status().dropped.get("spoofed") == len(forged) // 2
                               for r in robots))
        spin_until(lambda: len([m for m in results if '"fuzz:3"' in m.data]) == 2)
        sim = simulate(pair, "gaca")
        got = sorted((codec.decode_result(m.data, worlds={"fuzz:3": pair})
                      for m in results if '"fuzz:3"' in m.data), key=lambda r: r.robot)
        assert [list(r.route) for r in got] == sim.routes
        assert all(r.converged and r.iterations == sim.iterations for r in got)
    finally:
        for node in executor.get_nodes():
            node.destroy_node()
        executor.shutdown()


def forged_states(world, world_id: str) -> list[str]:
    """Schema-valid GACA states of ``world`` with every owner 999, under each robot's id,
    for rounds :data:`FORGED_ROUNDS`."""
    captured: dict[int, StateMessage] = {}

    def observe(round_, agents, states):
        if round_ == 1:
            captured.update((s.sender, StateMessage(world_id, 1, s, conv=(False,)))
                            for s in states)

    simulate(world, "gaca", observer=observe)
    out = []
    for sender, msg in sorted(captured.items()):
        obj = json.loads(codec.encode_state(msg, n_agents=world.n_agents,
                                            n_tasks=world.n_tasks))
        out.extend(dumps({**obj, "round": r, "z": [999] * world.n_tasks})
                   for r in FORGED_ROUNDS)
    return out
