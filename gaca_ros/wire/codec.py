"""The one codec for every message on the ROS graph: versioned JSON inside ``std_msgs/String``.

Only common_interfaces types travel (an ament_python package cannot build ``.msg`` files), so
each message kind is a JSON object whose shape is fixed by one schema file in ``msg_schemas/``
(``world.v1.json``, ``state.v1.json``, ``result.v1.json``, ``oracle.v1.json`` and one
``payload.<algorithm>.v1.json`` per algorithm). Those files are the source of truth:
:class:`Codec` compiles them once (:mod:`gaca_ros.wire.schema`) and converts the message types of
:mod:`gaca_ros.wire.messages` to and from their wire form; the module functions below are the
entry point every node uses (one codec per process).

Every decode failure raises :class:`CodecError` whose ``reason`` is one of :data:`REASONS`,
so a node can count drops per reason and never has to parse an error message.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any, Callable, Mapping

try:  # optional speed-ups (the lock installs both); without them the standard library
    import orjson  # parses and the node walk checks, to the same verdicts
except ImportError:  # pragma: no cover
    orjson = None  # type: ignore[assignment]

from gaca_ros.core.interface import AgentState
from gaca_ros.core.world import DEFAULT_MAX_AGENTS, DEFAULT_MAX_TASKS, World
from gaca_ros.wire.messages import (DEFAULT_MAX_BYTES, MESSAGE_KINDS, REASONS, CodecError,
                                    Counters, OracleMessage, ResultMessage, StateMessage,
                                    WorldMessage)
from gaca_ros.wire.schema import (REFUSED, Ctx, Node, compile_schema, default_schema_dir,
                                  json_type, native_decoder)

__all__ = ["DEFAULT_MAX_BYTES", "MESSAGE_KINDS", "REASONS", "Codec", "CodecError", "Counters",
           "OracleMessage", "ResultMessage", "StateMessage", "WorldMessage", "default_codec",
           "decode_oracle", "decode_result", "decode_state", "decode_world",
           "decode_world_within", "encode_oracle", "encode_result", "encode_state",
           "encode_world"]


@dataclass(frozen=True)
class _Kind:
    version: int
    node: Node


class Codec:
    """Encoders and decoders compiled from the schema files of one directory."""

    def __init__(self, directory: str | Path | None = None) -> None:
        self.directory = Path(directory) if directory is not None else default_schema_dir()
        self._kinds: dict[str, _Kind] = {}
        self._payloads: dict[str, Node] = {}
        for path in sorted(self.directory.glob("*.v*.json")):
            spec = json.loads(path.read_text(encoding="utf-8"))
            stem = path.name[: -len(".json")]
            if stem.startswith("payload."):
                algorithm = stem.split(".")[1]
                self._payloads[algorithm] = compile_schema(spec)
                continue
            kind, version = spec["x-kind"], int(spec["x-version"])
            if stem != f"{kind}.v{version}":
                raise ValueError(f"{path}: file name does not match x-kind/x-version")
            if kind not in self._kinds or version > self._kinds[kind].version:
                self._kinds[kind] = _Kind(version, compile_schema(spec))
        missing = [k for k in MESSAGE_KINDS if k not in self._kinds]
        if missing:
            raise FileNotFoundError(f"{self.directory}: no schema for {', '.join(missing)}")

    def version(self, kind: str) -> int:
        return self._kinds[kind].version

    @property
    def payload_algorithms(self) -> tuple[str, ...]:
        """Algorithms with a payload schema of their own (others accept any object)."""
        return tuple(sorted(self._payloads))

    # -- generic ----------------------------------------------------------------------

    def _encode(self, kind: str, data: dict[str, Any], ctx: Ctx) -> str:
        entry = self._kinds[kind]
        wire = entry.node.encode({"kind": kind, "v": entry.version, **data}, ctx)
        try:
            text = json.dumps(wire, separators=(",", ":"), allow_nan=False)
        except (ValueError, TypeError) as exc:
            entry.node.decode(wire, ctx)  # names the field, as a receiver would
            raise CodecError("nan" if isinstance(exc, ValueError) else "schema",
                             str(exc)) from None
        # what we send must pass the receivers' checks: the text the native pass accepts
        # they accept (a third of the node walk's CPU); what it refuses the nodes judge
        if self._native(kind, text, ctx) is None:
            entry.node.decode(wire, ctx)
        return text

    def _parse(self, kind: str, text: str | bytes, max_bytes: int) -> dict[str, Any]:
        check_size(text, max_bytes)
        try:
            data = _loads(text.decode() if isinstance(text, bytes) else text)
        except CodecError:
            raise
        except (ValueError, TypeError, RecursionError) as exc:
            # RecursionError: nesting deeper than the C parser's stack guard ("[[[...")
            raise CodecError("json", f"not JSON ({exc})") from None
        if type(data) is not dict:
            raise CodecError("json", f"a message must be a JSON object, got {json_type(data)}")
        if data.get("kind") != kind:
            raise CodecError("kind", f"expected a '{kind}' message, got {data.get('kind')!r}")
        if data.get("v") != self._kinds[kind].version or type(data.get("v")) is not int:
            raise CodecError("version", f"'{kind}' version {data.get('v')!r} is not "
                             f"supported (this codec reads v{self._kinds[kind].version})")
        return data

    def _check(self, kind: str, data: dict[str, Any], ctx: Ctx) -> dict[str, Any]:
        return self._kinds[kind].node.decode(data, ctx)

    def _native(self, kind: str, text: str | bytes, ctx: Ctx) -> dict[str, Any] | None:
        """``text`` parsed and checked in one native pass (:func:`~gaca_ros.wire.schema.
        native_decoder`), or ``None`` when that pass refuses it or cannot run: then
        :meth:`_parse` and :meth:`_check` decide, and name the reason."""
        decode = native_decoder(self._kinds[kind].node, ctx)
        if decode is None:
            return None
        value = decode(text)
        return None if value is REFUSED else value

    # -- any kind ---------------------------------------------------------------------

    def encode_kind(self, kind: str, data: Mapping[str, Any], ctx: Ctx | None = None) -> str:
        """Encode a message of ``kind`` (any schema in the directory) from its fields;
        for message types that live beside their own nodes (fleet mode)."""
        return self._encode(kind, dict(data), ctx or Ctx())

    def decode_kind(self, kind: str, text: str | bytes, *,
                    ctx: Ctx | Callable[[dict[str, Any]], Ctx] | None = None,
                    max_bytes: int = DEFAULT_MAX_BYTES) -> dict[str, Any]:
        """Validate a message of ``kind``; its fields, converted as the schema says.
        ``ctx`` may be computed from the parsed fields (sizes a message states itself)."""
        if not callable(ctx):
            check_size(text, max_bytes)
            native = self._native(kind, text, ctx or Ctx())
            if native is not None:
                return native
        data = self._parse(kind, text, max_bytes)
        if callable(ctx):
            ctx = ctx(data)
        return self._check(kind, data, ctx or Ctx())

    def checks_natively(self, kind: str, algorithm: str, n_agents: int, n_tasks: int) -> bool:
        """Whether messages of ``kind`` in such a world are checked by the native pass
        (msgspec installed and the schema expressible), not by the node walk alone."""
        ctx = self.payload_ctx(algorithm, n_agents, n_tasks)
        return native_decoder(self._kinds[kind].node, ctx) is not None

    def payload_ctx(self, algorithm: str, n_agents: int | None, n_tasks: int | None) -> Ctx:
        """The context that checks an allocator state of ``algorithm`` and these sizes."""
        return Ctx(agents=n_agents, tasks=n_tasks, payload=self._payloads.get(algorithm))

    # -- world ------------------------------------------------------------------------

    def encode_world(self, msg: WorldMessage) -> str:
        data = {"world_id": msg.world_id, "label": msg.label, "algorithm": msg.algorithm,
                "options": dict(msg.options), "topology": msg.topology,
                "loss": float(msg.loss), "seed": int(msg.seed), "max_rounds": msg.max_rounds,
                "refine": bool(msg.refine), "oracle": bool(msg.oracle), "world": msg.world}
        return self._encode("world", data, Ctx())

    def decode_world(self, text: str | bytes, *, max_agents: int = DEFAULT_MAX_AGENTS,
                     max_tasks: int = DEFAULT_MAX_TASKS,
                     max_bytes: int = DEFAULT_MAX_BYTES) -> WorldMessage:
        data = self._parse("world", text, max_bytes)
        d = self._check("world", data, Ctx(max_agents=max_agents, max_tasks=max_tasks))
        return WorldMessage(
            world_id=d["world_id"], world=d["world"], algorithm=d["algorithm"],
            options=d["options"], topology=d["topology"], loss=float(d["loss"]),
            seed=d["seed"], max_rounds=d["max_rounds"], refine=d["refine"],
            oracle=d["oracle"], label=d.get("label", ""))

    # -- state ------------------------------------------------------------------------

    def encode_state(self, msg: StateMessage, *, n_agents: int, n_tasks: int) -> str:
        st = msg.state
        data = {"world_id": msg.world_id, "round": int(msg.round), "final": bool(msg.final),
                "stop": msg.stop, "converged": msg.converged,
                "conv": [bool(c) for c in msg.conv], "algorithm": st.algorithm,
                "sender": int(st.sender), "step": int(st.step), "z": st.z, "y": st.y,
                "s": st.s, "o": st.o, "done": bool(st.done), "payload": st.payload}
        return self._encode("state", data, self.payload_ctx(st.algorithm, n_agents, n_tasks))

    def decode_state(self, text: str | bytes, *, world_id: str, algorithm: str,
                     n_agents: int, n_tasks: int,
                     max_bytes: int = DEFAULT_MAX_BYTES) -> StateMessage:
        """Decode a state of world ``world_id``; cheap checks (world, algorithm, sender)
        come before the full schema, because states of other worlds are routine. A state
        the native pass accepts meets the same checks in the same order, after it."""
        check_size(text, max_bytes)
        ctx = self.payload_ctx(algorithm, n_agents, n_tasks)
        d = self._native("state", text, ctx)
        if d is not None:
            _state_of(d, world_id, algorithm, n_agents)
        else:
            data = self._parse("state", text, max_bytes)
            _state_of(data, world_id, algorithm, n_agents)
            d = self._check("state", data, ctx)
        state = AgentState(algorithm=d["algorithm"], sender=d["sender"], step=d["step"],
                           z=d["z"], y=d["y"], s=d["s"], o=d["o"], done=d["done"],
                           payload=d["payload"])
        return StateMessage(world_id=d["world_id"], round=d["round"], state=state,
                            conv=tuple(d["conv"]), final=d["final"], stop=d["stop"],
                            converged=d["converged"])

    # -- result -----------------------------------------------------------------------

    def encode_result(self, msg: ResultMessage, *, n_tasks: int) -> str:
        c = msg.counters
        data = {"world_id": msg.world_id, "robot": int(msg.robot), "route": list(msg.route),
                "iterations": msg.iterations, "rounds": int(msg.rounds),
                "converged": bool(msg.converged), "cost": float(msg.cost),
                "owners": list(msg.owners), "reason": msg.reason,
                "seconds": float(msg.seconds),
                "counters": {"sent": c.sent, "sent_bytes": c.sent_bytes,
                             "received": c.received, "resends": c.resends,
                             "timeouts": c.timeouts, "catch_ups": c.catch_ups,
                             "lost_peers": list(c.lost_peers), "dropped": dict(c.dropped)}}
        return self._encode("result", data, Ctx(tasks=n_tasks))

    def _decode_for_world(self, kind: str, text: str | bytes, worlds: Mapping[str, World],
                          max_bytes: int) -> tuple[dict[str, Any], World]:
        """A message about one of ``worlds`` (by its ``world_id``), checked against that
        world's sizes; a message about any other world is refused as ``world_id``."""
        data = self._parse(kind, text, max_bytes)
        world = worlds.get(data.get("world_id"))  # type: ignore[arg-type]
        if world is None:
            raise CodecError("world_id", f"{kind} of unknown world {data.get('world_id')!r}")
        return self._check(kind, data, Ctx(agents=world.n_agents, tasks=world.n_tasks)), world

    def decode_result(self, text: str | bytes, *, worlds: Mapping[str, World],
                      max_bytes: int = DEFAULT_MAX_BYTES) -> ResultMessage:
        """Decode a result of one of ``worlds`` (by world id); others are ``world_id``."""
        d, world = self._decode_for_world("result", text, worlds, max_bytes)
        if not d["robot"] < world.n_agents:
            raise CodecError("sender", f"robot {d['robot']} outside 0..{world.n_agents - 1}")
        if d["route"] and (min(d["route"]) < 0 or max(d["route"]) >= world.n_tasks):
            raise CodecError("schema", "route: holds a task outside the world")
        c = d["counters"]
        counters = Counters(sent=c["sent"], sent_bytes=c["sent_bytes"],
                            received=c["received"], resends=c["resends"],
                            timeouts=c["timeouts"], lost_peers=tuple(c["lost_peers"]),
                            catch_ups=c.get("catch_ups", 0), dropped=dict(c["dropped"]))
        return ResultMessage(world_id=d["world_id"], robot=d["robot"],
                             route=tuple(d["route"]), iterations=d["iterations"],
                             rounds=d["rounds"], converged=d["converged"], cost=d["cost"],
                             owners=tuple(d["owners"]), reason=d["reason"],
                             seconds=d["seconds"], counters=counters)

    # -- oracle -----------------------------------------------------------------------

    def encode_oracle(self, msg: OracleMessage) -> str:
        data = {"world_id": msg.world_id, "world": msg.world,
                "cost": None if msg.cost is None else float(msg.cost),
                "optimal": bool(msg.optimal),
                "gap": None if msg.gap is None else float(msg.gap),
                "routes": [list(r) for r in msg.routes], "seconds": float(msg.seconds),
                "solver": msg.solver, "error": msg.error}
        return self._encode("oracle", data, Ctx())

    def decode_oracle(self, text: str | bytes, *, worlds: Mapping[str, World],
                      max_bytes: int = DEFAULT_MAX_BYTES) -> OracleMessage:
        d, world = self._decode_for_world("oracle", text, worlds, max_bytes)
        routes = tuple(tuple(r) for r in d["routes"])
        if d["cost"] is not None and len(routes) != world.n_agents:
            raise CodecError("length", f"routes: {len(routes)} routes for "
                             f"{world.n_agents} agents")
        if any(t < 0 or t >= world.n_tasks for r in routes for t in r):
            raise CodecError("schema", "routes: hold a task outside the world")
        return OracleMessage(world_id=d["world_id"], world=d["world"], cost=d["cost"],
                             optimal=d["optimal"], gap=d["gap"], routes=routes,
                             seconds=d["seconds"], solver=d["solver"], error=d["error"])


def _state_of(data: Mapping[str, Any], world_id: str, algorithm: str, n_agents: int) -> None:
    """Refuse a state of another world (``world_id``) or algorithm, or from a sender
    outside the world, before its schema is looked at."""
    if data.get("world_id") != world_id:
        raise CodecError("world_id", f"state of world {data.get('world_id')!r}")
    if data.get("algorithm") != algorithm:
        raise CodecError("algorithm", f"state of algorithm {data.get('algorithm')!r}, "
                         f"the world runs '{algorithm}'")
    sender = data.get("sender")
    if type(sender) is int and not 0 <= sender < n_agents:
        raise CodecError("sender", f"sender {sender} outside 0..{n_agents - 1}")


def check_size(text: str | bytes, max_bytes: int) -> None:
    """Refuse (``size``) a text longer than ``max_bytes``, before any work is spent on it."""
    if len(text) > max_bytes:
        raise CodecError("size", f"{len(text)} bytes > limit {max_bytes}")


def _reject_constant(name: str) -> Any:
    """JSON decoder hook for the non-standard NaN/Infinity literals Python would accept."""
    raise CodecError("nan", f"non-finite literal {name}")


#: One decoder for every message: building one per call costs more than small messages.
_DECODER = json.JSONDecoder(parse_constant=_reject_constant)
#: A run of this many digits may be an integer beyond 64 bits, which orjson reads as a
#: float where the standard library keeps it an int (the schema must see the int).
_LONG_NUMBER = b"0" * 19
#: ``bytes.translate`` table: digits to ``0``, every other byte to a space, so one
#: substring search finds a long run of digits (a regex takes longer than the parse).
_DIGITS = bytes(48 if 48 <= b <= 57 else 32 for b in range(256))


def _loads(text: str) -> Any:
    """``text`` parsed as the standard library's decoder parses it, five times faster.

    orjson reads the JSON the robots exchange to the very same values; whatever it does
    not take (non-finite literals, lone surrogates, deep nesting, numbers beyond 64 bits
    or ``float`` range) goes to the standard decoder, which accepts or refuses it with the
    same reasons as before. The states of every round are most of a robot's receive CPU.
    """
    if orjson is None:
        return _DECODER.decode(text)
    raw = text.encode("utf-8", "surrogatepass")  # a lone surrogate fails orjson either way
    if _LONG_NUMBER not in raw.translate(_DIGITS):
        try:
            return orjson.loads(raw)  # the bytes encoded once, for the scan and the parse
        except orjson.JSONDecodeError:
            pass
    return _DECODER.decode(text)


@cache
def default_codec() -> Codec:
    """The codec of the installed schema files, compiled once per process."""
    return Codec()


def encode_world(msg: WorldMessage) -> str:
    return default_codec().encode_world(msg)


def decode_world(text: str | bytes, **limits: int) -> WorldMessage:
    return default_codec().decode_world(text, **limits)


def decode_world_within(text: str | bytes, limits: Any) -> WorldMessage:
    """:func:`decode_world` under a node's size limits: ``limits`` has ``max_agents``,
    ``max_tasks`` and ``max_message_bytes`` (the parameters every world reader declares)."""
    return decode_world(text, max_agents=limits.max_agents, max_tasks=limits.max_tasks,
                        max_bytes=limits.max_message_bytes)


def encode_state(msg: StateMessage, *, n_agents: int, n_tasks: int) -> str:
    return default_codec().encode_state(msg, n_agents=n_agents, n_tasks=n_tasks)


def decode_state(text: str | bytes, *, world_id: str, algorithm: str, n_agents: int,
                 n_tasks: int, max_bytes: int = DEFAULT_MAX_BYTES) -> StateMessage:
    return default_codec().decode_state(text, world_id=world_id, algorithm=algorithm,
                                        n_agents=n_agents, n_tasks=n_tasks,
                                        max_bytes=max_bytes)


def encode_result(msg: ResultMessage, *, n_tasks: int) -> str:
    return default_codec().encode_result(msg, n_tasks=n_tasks)


def decode_result(text: str | bytes, *, worlds: Mapping[str, World]) -> ResultMessage:
    return default_codec().decode_result(text, worlds=worlds)


def encode_oracle(msg: OracleMessage) -> str:
    return default_codec().encode_oracle(msg)


def decode_oracle(text: str | bytes, *, worlds: Mapping[str, World]) -> OracleMessage:
    return default_codec().decode_oracle(text, worlds=worlds)
