"""The codec: round trips of every message kind and one rejection per reason code."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gaca_ros.wire import codec
from gaca_ros.wire.codec import (CodecError, Counters, OracleMessage, ResultMessage, StateMessage,
                                 WorldMessage)
from gaca_ros.core.algorithms import make_allocator
from gaca_ros.core.generate import random_world
from gaca_ros.core.interface import AgentState, readonly

SCHEMAS = Path(__file__).resolve().parents[1] / "msg_schemas"
WORLD = random_world(4, 9, seed=3, name="codec-world")
N_AGENTS, N_TASKS = WORLD.n_agents, WORLD.n_tasks
CTX = {"world_id": "w", "algorithm": "gaca", "n_agents": N_AGENTS, "n_tasks": N_TASKS}


def gaca_state(sender: int = 1) -> AgentState:
    """A real GACA state after one local step (bids include +inf)."""
    agent = make_allocator("gaca", WORLD, sender)
    agent.local_step()
    return agent.outgoing_state()


def state_text(**changes) -> dict:
    """The wire form of a valid GACA state, as a dict to break field by field."""
    msg = StateMessage("w", 2, gaca_state(), conv=(True,))
    data = json.loads(codec.encode_state(msg, n_agents=N_AGENTS, n_tasks=N_TASKS))
    data.update(changes)
    return data


def decode(data: dict | str) -> StateMessage:
    text = data if isinstance(data, str) else json.dumps(data)
    return codec.decode_state(text, **CTX)


def assert_reason(reason: str, data: dict | str) -> CodecError:
    with pytest.raises(CodecError) as info:
        decode(data)
    assert info.value.reason == reason, str(info.value)
    return info.value


# ------------------------------------------------------------------ round trips

def test_every_schema_file_compiles_and_names_its_kind():
    files = sorted(SCHEMAS.glob("*.json"))
    assert {f.name for f in files} >= {"world.v1.json", "state.v1.json", "result.v1.json",
                                       "oracle.v1.json", "payload.gaca.v1.json",
                                       "payload.cbba.v1.json"}
    for path in files:
        codec.compile_schema(json.loads(path.read_text()))
    assert codec.default_codec().directory.resolve() == SCHEMAS
    assert set(codec.default_codec().payload_algorithms) >= {"cbba", "gaca"}


@pytest.mark.parametrize("algorithm", ["gaca", "cbba"])
def test_state_round_trip_is_exact(algorithm):
    agents = [make_allocator(algorithm, WORLD, i) for i in range(N_AGENTS)]
    for agent in agents:
        agent.local_step()
    original = agents[2].outgoing_state()
    msg = StateMessage("w", 3, original, conv=(True, False), final=True, stop=2,
                       converged=True)
    text = codec.encode_state(msg, n_agents=N_AGENTS, n_tasks=N_TASKS)
    back = codec.decode_state(text, world_id="w", algorithm=algorithm, n_agents=N_AGENTS,
                              n_tasks=N_TASKS)
    assert (back.round, back.conv, back.final, back.stop, back.converged) == \
        (3, (True, False), True, 2, True)
    got = back.state
    for name in ("z", "y", "s", "o"):
        want, have = getattr(original, name), getattr(got, name)
        if want is None:
            assert have is None
            continue
        assert have.dtype == want.dtype and np.array_equal(have, want)
        assert not have.flags.writeable  # shared between receivers, like in-process
    assert (got.algorithm, got.sender, got.step, got.done) == \
        (original.algorithm, original.sender, original.step, original.done)
    assert got.payload == original.payload


def test_inf_bids_travel_as_null_and_come_back_as_inf():
    state = gaca_state()
    assert np.isinf(state.y).any()
    data = json.loads(codec.encode_state(StateMessage("w", 1, state, conv=(False,)),
                                         n_agents=N_AGENTS, n_tasks=N_TASKS))
    assert None in data["y"] and "Infinity" not in json.dumps(data)
    assert np.array_equal(decode(data).state.y, state.y)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.one_of(st.floats(allow_nan=False, allow_infinity=False, width=64),
                          st.just(math.inf)), min_size=N_TASKS, max_size=N_TASKS))
def test_any_finite_or_inf_bid_list_round_trips(bids):
    base = gaca_state()
    state = AgentState("gaca", 1, 1, base.z, readonly(bids, float), base.s, o=base.o,
                       payload=base.payload)
    text = codec.encode_state(StateMessage("w", 1, state, conv=(True,)), n_agents=N_AGENTS,
                              n_tasks=N_TASKS)
    assert decode(text).state.y.tolist() == bids


def test_world_round_trip():
    msg = WorldMessage("run:0:gaca", WORLD, "gaca", options={"c_split": "zero"},
                       topology="ring", loss=0.25, seed=9, max_rounds=40, refine=True,
                       oracle=True, label="gaca+refine")
    back = codec.decode_world(codec.encode_world(msg))
    assert back.world.to_dict() == WORLD.to_dict()
    assert (back.world_id, back.algorithm, dict(back.options), back.topology, back.loss,
            back.seed, back.max_rounds, back.refine, back.oracle, back.label) == \
        ("run:0:gaca", "gaca", {"c_split": "zero"}, "ring", 0.25, 9, 40, True, True,
         "gaca+refine")


def test_result_round_trip():
    msg = ResultMessage("w", 2, (3, 1), 4, 5, True, 12.5, tuple(range(N_TASKS)),
                        reason=None, seconds=0.25,
                        counters=Counters(sent=7, sent_bytes=900, received=20, resends=1,
                                          timeouts=0, lost_peers=(3,),
                                          dropped={"stale": 2}))
    text = codec.encode_result(msg, n_tasks=N_TASKS)
    assert codec.decode_result(text, worlds={"w": WORLD}) == msg


def test_oracle_round_trip():
    routes = tuple(tuple(r) for r in ([0, 1], [2], [], list(range(3, N_TASKS))))
    msg = OracleMessage("w", WORLD.name, 42.0, True, 0.0, routes, 1.5, "cbc")
    assert codec.decode_oracle(codec.encode_oracle(msg), worlds={"w": WORLD}) == msg
    failed = OracleMessage("w", WORLD.name, None, False, None, (), 0.0, "cbc", error="boom")
    assert codec.decode_oracle(codec.encode_oracle(failed), worlds={"w": WORLD}) == failed


# ------------------------------------------------------------------- rejections

def test_rejects_text_that_is_not_json():
    assert_reason("json", "{not json")
    assert_reason("json", "[1, 2]")
    with pytest.raises(CodecError) as info:
        codec.decode_state(b"\xff\xfe", **CTX)
    assert info.value.reason == "json"


def test_rejects_oversized_messages():
    with pytest.raises(CodecError) as info:
        codec.decode_state(json.dumps(state_text()), max_bytes=100, **CTX)
    assert info.value.reason == "size"
    too_big = codec.encode_world(WorldMessage("w", WORLD, "gaca"))
    with pytest.raises(CodecError) as info:
        codec.decode_world(too_big, max_agents=2)
    assert info.value.reason == "size"


def test_rejects_other_kinds_and_versions():
    assert_reason("kind", state_text(kind="result"))
    assert_reason("version", state_text(v=2))
    assert_reason("version", state_text(v="1"))


def test_rejects_schema_violations_and_names_the_field():
    data = state_text()
    del data["payload"]
    assert "payload" in str(assert_reason("schema", data))
    assert_reason("schema", state_text(extra_field=1))
    assert_reason("schema", state_text(round="2"))
    assert_reason("schema", state_text(round=True))  # a bool is not an integer
    assert_reason("schema", state_text(z=[0.5] * N_TASKS))
    assert_reason("schema", state_text(z=[True] * N_TASKS))
    assert_reason("schema", state_text(round=0))  # minimum 1
    payload = state_text()["payload"]
    payload["undo"]["tasks"] = [N_TASKS]  # not a task index
    err = assert_reason("schema", state_text(payload=payload))
    assert "payload.undo.tasks" in str(err)


def test_rejects_invalid_worlds():
    bad = json.loads(codec.encode_world(WorldMessage("w", WORLD, "gaca")))
    bad["world"]["agents"] = [[0.0, 0.0], [1.0]]
    with pytest.raises(CodecError) as info:
        codec.decode_world(json.dumps(bad))
    assert info.value.reason == "world"


def test_rejects_states_of_another_world_algorithm_or_sender():
    assert_reason("world_id", state_text(world_id="other"))
    assert_reason("algorithm", state_text(algorithm="cbba"))
    assert_reason("sender", state_text(sender=N_AGENTS))
    assert_reason("sender", state_text(sender=-1))
    assert_reason("schema", state_text(sender=True))


def test_rejects_lists_that_do_not_fit_the_world():
    assert_reason("length", state_text(z=[0] * (N_TASKS + 1)))
    assert_reason("length", state_text(s=[0.0] * (N_AGENTS - 1)))
    assert_reason("length", state_text(o=[0] * 2))


def with_s(literal: str) -> str:
    """A state whose list ``s`` starts with a raw JSON literal (json.dumps cannot)."""
    rest = ",".join(["0.0"] * (N_AGENTS - 1))
    return json.dumps(state_text(s="@S@")).replace('"@S@"', f"[{literal},{rest}]")


def test_rejects_nan_nulls_and_non_finite_numbers():
    assert_reason("nan", with_s("NaN"))
    assert_reason("nan", with_s("-Infinity"))
    assert_reason("nan", with_s("1e999"))  # parses as inf: no non-finite number passes
    assert_reason("nan", state_text(s=[None] * N_AGENTS))  # only y may hold +inf
    decode(with_s("1.5"))  # the helper itself builds valid states
    with pytest.raises(CodecError) as info:
        codec.decode_result('{"kind":"result","v":1,"world_id":"w","cost":Infinity}',
                            worlds={"w": WORLD})
    assert info.value.reason == "nan"


def _parsed(loads, text: str) -> tuple[str, str | None]:
    try:
        return "ok", repr(loads(text))
    except (CodecError, ValueError, RecursionError) as exc:
        return "refused", getattr(exc, "reason", None)


@pytest.mark.parametrize("text", [
    "[12345678901234567890]", "[-9223372036854775809]", "[18446744073709551616, 1.5]",
    "[1e999]", '{"a":NaN}', "[-Infinity]", '"\\ud800"', "[" * 3000 + "]" * 3000,
    '{"a":1,"a":2}', "[1e-400, -0.0, 0.1, 1E5]", "\ufeff{}", "{}\f", '"\t"'])
def test_the_fast_parser_reads_exactly_what_the_standard_one_reads(text):
    """``_loads`` is orjson where it agrees with the standard decoder, and the standard
    decoder where it may not (integers beyond 64 bits, non-finite literals, lone
    surrogates, deep nesting): same values, same refusals."""
    assert _parsed(codec._loads, text) == _parsed(codec._DECODER.decode, text)


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_the_fast_parser_agrees_on_damaged_states(data):
    text = list(json.dumps(state_text(z=[12345678901234567890] + [0] * (N_TASKS - 1))))
    for _ in range(data.draw(st.integers(1, 3))):
        at = data.draw(st.integers(0, len(text) - 1))
        text[at] = data.draw(st.sampled_from('{}[]",:0123456789-+.eE tfnul\\ \u00e9'))
    damaged = "".join(text)
    assert _parsed(codec._loads, damaged) == _parsed(codec._DECODER.decode, damaged)


def test_encoder_refuses_what_it_could_not_send():
    state = gaca_state()
    for bad in (np.nan, -np.inf):
        y = state.y.copy()
        y[0] = bad
        broken = AgentState("gaca", 1, 1, state.z, y, state.s, o=state.o,
                            payload=state.payload)
        with pytest.raises(CodecError) as info:
            codec.encode_state(StateMessage("w", 1, broken, conv=(True,)),
                               n_agents=N_AGENTS, n_tasks=N_TASKS)
        assert info.value.reason == "nan"
    with pytest.raises(CodecError) as info:  # s may not carry +inf at all
        s = state.s.copy()
        s[0] = np.inf
        codec.encode_state(StateMessage("w", 1, AgentState("gaca", 1, 1, state.z, state.y,
                                                           s, o=state.o,
                                                           payload=state.payload),
                                        conv=(True,)), n_agents=N_AGENTS, n_tasks=N_TASKS)
    assert info.value.reason == "nan"


def test_every_reason_is_documented_and_distinct():
    assert len(set(codec.REASONS)) == len(codec.REASONS)
    with pytest.raises(ValueError):
        CodecError("not-a-reason", "x")


def test_schema_compiler_refuses_unknown_keywords():
    with pytest.raises(ValueError, match="unsupported"):
        codec.compile_schema({"type": "object", "patternProperties": {}})
    with pytest.raises(ValueError, match="x-ndarray"):
        codec.compile_schema({"type": "array", "x-ndarray": {"dtype": "int64", "bad": 1}})


def test_a_codec_reads_its_schemas_from_the_directory_given(tmp_path):
    for path in SCHEMAS.glob("*.json"):
        (tmp_path / path.name).write_text(path.read_text())
    spec = json.loads((tmp_path / "payload.cbba.v1.json").read_text())
    spec["required"] = ["marker"]
    (tmp_path / "payload.cbba.v1.json").write_text(json.dumps(spec))
    strict = codec.Codec(tmp_path)
    agent = make_allocator("cbba", WORLD, 0)
    agent.local_step()
    with pytest.raises(CodecError) as info:  # the edited file, not a built-in copy, rules
        strict.encode_state(StateMessage("w", 1, agent.outgoing_state(), conv=(True,)),
                            n_agents=N_AGENTS, n_tasks=N_TASKS)
    assert info.value.reason == "schema"


@pytest.mark.parametrize("ndarray", [
    {"dtype": "float64", "inf": True, "numpy": True}, {"dtype": "float64"},
    {"dtype": "int64", "below": "tasks"}, {"dtype": "int64", "numpy": True}])
def test_short_numeric_lists_are_checked_exactly_as_long_ones(ndarray, monkeypatch):
    """Lists up to ``SMALL_LIST`` long are checked in plain Python: same values, types,
    read-only arrays and refusal reasons as the vectorised path."""
    from gaca_ros.wire import schema

    node = schema.compile_schema({"type": "array", "x-ndarray": ndarray})
    values = [[], [1, 2.5], [None, 1.0], [float("inf")], [10**400], [10**300, 1], [2**63],
              [-2**63], [2**63 - 1], [-1, 3], [0, 4], [True], [1.5], [None], ["1"]]

    def outcome(value):
        try:
            got = node.decode(list(value), schema.Ctx(agents=3, tasks=4))
        except CodecError as exc:
            return "refused", exc.reason
        if isinstance(got, np.ndarray):
            return "array", got.dtype, got.tolist(), got.flags.writeable
        return type(got), got

    short = [outcome(v) for v in values]
    monkeypatch.setattr(schema, "SMALL_LIST", -1)
    assert short == [outcome(v) for v in values]
