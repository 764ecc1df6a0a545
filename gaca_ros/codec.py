"""The one codec for every message on the ROS graph: versioned JSON inside ``std_msgs/String``.

Only common_interfaces types travel (an ament_python package cannot build ``.msg`` files), so
each message kind is a JSON object whose shape is fixed by a schema file in ``msg_schemas/``
(``world.v1.json``, ``state.v1.json``, ``result.v1.json``, ``oracle.v1.json`` and one
``payload.<algorithm>.v1.json`` per algorithm). Those files are the source of truth: this
module compiles them once into validators, and ``msg_schemas/README.md`` documents the
JSON Schema subset and the ``x-`` extensions they use.

A generic JSON Schema validator per message would not keep up with 20 robots exchanging 20
states a round on two cores, so the compiled validators check fields with exact type tests
and check numeric lists in one vectorised numpy pass (lengths against the message's world,
NaN rejected, ``+inf`` allowed where the schema says so and sent as ``null``).

Every decode failure raises :class:`CodecError` whose ``reason`` is one of :data:`REASONS`,
so a node can count drops per reason and never has to parse an error message.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from gaca_ros.core.interface import AgentState
from gaca_ros.core.world import DEFAULT_MAX_AGENTS, DEFAULT_MAX_TASKS, World, WorldError
from gaca_ros.core.world import world_from_dict

#: Why a message was rejected. Decode failures use the codec's own codes; ``stale`` and the
#: transport's other drop reasons (see ``gaca_ros.ros.rounds``) share the same counters.
REASONS = (
    "json",       # not JSON text (or not a JSON object)
    "size",       # larger than the receiver's limit (bytes, agents or tasks)
    "kind",       # a different message kind than the topic carries
    "version",    # a schema version this codec has no file for
    "schema",     # breaks the schema: missing or unknown field, wrong type, out of range
    "world",      # the world object is invalid (``world_from_dict`` refused it)
    "world_id",   # belongs to another world than the one the receiver is working on
    "algorithm",  # a state of another algorithm than the world's
    "sender",     # sender id outside the world's agents
    "length",     # a list whose length does not fit the world
    "nan",        # NaN, a null where a number is required, or a non-finite literal
    "stale",      # a state of a round the receiver has already completed
)

#: Largest message accepted by default (characters of JSON text).
DEFAULT_MAX_BYTES = 8 * 1024 * 1024

MESSAGE_KINDS = ("world", "state", "result", "oracle")


class CodecError(ValueError):
    """A message was rejected; ``reason`` is one of :data:`REASONS`, ``path`` the field."""

    def __init__(self, reason: str, detail: str, path: tuple[str | int, ...] = ()) -> None:
        if reason not in REASONS:
            raise ValueError(f"unknown codec reason {reason!r}")
        self.reason = reason
        self.detail = detail
        self.path = path
        super().__init__(str(self))

    def __str__(self) -> str:
        where = "".join(f"[{k}]" if isinstance(k, int) else f".{k}" for k in self.path)
        return f"{self.reason}: {where.lstrip('.')}: {self.detail}" if where else \
            f"{self.reason}: {self.detail}"

    def at(self, key: str | int) -> CodecError:
        """The same error one level further out, so the message names the whole path."""
        return CodecError(self.reason, self.detail, (key, *self.path))


# ----------------------------------------------------------------------- message types

@dataclass(frozen=True)
class WorldMessage:
    """A world to allocate with one algorithm configuration (``world.v1``)."""

    world_id: str
    world: World
    algorithm: str
    options: Mapping[str, Any] = field(default_factory=dict)
    topology: str = "full"
    loss: float = 0.0
    seed: int = 0
    max_rounds: int | None = None
    refine: bool = False
    oracle: bool = False
    label: str = ""


@dataclass(frozen=True)
class StateMessage:
    """One robot's state of one round plus the termination handshake (``state.v1``)."""

    world_id: str
    round: int
    state: AgentState
    conv: tuple[bool, ...] = ()
    final: bool = False
    stop: int | None = None
    converged: bool | None = None

    @property
    def sender(self) -> int:
        return self.state.sender


@dataclass(frozen=True)
class Counters:
    """A robot's transport figures for one world (part of ``result.v1``)."""

    sent: int = 0
    sent_bytes: int = 0
    received: int = 0
    resends: int = 0
    timeouts: int = 0
    lost_peers: tuple[int, ...] = ()  # still lost when the robot stopped
    catch_ups: int = 0
    dropped: Mapping[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class ResultMessage:
    """One robot's final result for one world (``result.v1``)."""

    world_id: str
    robot: int
    route: tuple[int, ...]
    iterations: int | None
    rounds: int
    converged: bool
    cost: float
    owners: tuple[int, ...]
    reason: str | None = None
    seconds: float = 0.0
    counters: Counters = field(default_factory=Counters)


@dataclass(frozen=True)
class OracleMessage:
    """The oracle's answer for one world (``oracle.v1``)."""

    world_id: str
    world: str
    cost: float | None
    optimal: bool
    gap: float | None
    routes: tuple[tuple[int, ...], ...]
    seconds: float
    solver: str
    error: str | None = None


# ------------------------------------------------------------------ compiled schemas

@dataclass(frozen=True)
class _Ctx:
    """What a message is checked against: its world's sizes, payload schema and limits."""

    agents: int | None = None
    tasks: int | None = None
    payload: _Node | None = None
    max_agents: int = DEFAULT_MAX_AGENTS
    max_tasks: int = DEFAULT_MAX_TASKS

    def size(self, name: str | int | None) -> int | None:
        if name is None or isinstance(name, int):
            return name
        return self.agents if name == "agents" else self.tasks


_JSON_TYPES: dict[str, tuple[type, ...]] = {
    "object": (dict,), "array": (list,), "string": (str,), "integer": (int,),
    "number": (int, float), "boolean": (bool,), "null": (type(None),),
}
_DOC_KEYS = {"title", "description", "$schema", "$id", "$comment", "x-kind", "x-version"}
_NODE_KEYS = {"type", "properties", "required", "additionalProperties", "items", "minItems",
              "maxItems", "minimum", "maximum", "minLength", "maxLength", "enum", "const",
              "x-ndarray", "x-payload", "x-world", "x-index"} | _DOC_KEYS
_NDARRAY_KEYS = {"dtype", "length", "inf", "numpy", "below"}


class _Node:
    """One compiled schema node.

    ``decode`` validates a value parsed from JSON and returns it converted (numeric lists
    to numpy arrays, ``null`` bids to ``+inf``, world objects to :class:`World`);
    ``encode`` does the reverse for outgoing values. ``converts`` is False when both are
    the identity for this subtree, so containers skip walking it on the hot path.
    """

    converts = False

    def decode(self, value: Any, ctx: _Ctx) -> Any:
        raise NotImplementedError

    def encode(self, value: Any, ctx: _Ctx) -> Any:
        return value


class _Basic(_Node):
    """Scalars, enums and the type test every node starts with."""

    def __init__(self, spec: Mapping[str, Any]) -> None:
        types = spec.get("type")
        names = [types] if isinstance(types, str) else list(types or [])
        unknown = [n for n in names if n not in _JSON_TYPES]
        if unknown:
            raise ValueError(f"unsupported type(s) {unknown}")
        self.types: tuple[type, ...] | None = (
            tuple({t for n in names for t in _JSON_TYPES[n]}) if names else None)
        self.integer_only = "integer" in names and "number" not in names
        self.enum = spec.get("enum")
        self.has_const = "const" in spec
        self.const = spec.get("const")
        self.minimum = spec.get("minimum")
        self.maximum = spec.get("maximum")
        self.min_len = spec.get("minLength")
        self.max_len = spec.get("maxLength")
        self.index = spec.get("x-index")

    def check(self, value: Any, ctx: _Ctx) -> None:
        kind = type(value)
        if self.types is not None and kind not in self.types:
            raise CodecError("schema", f"is {_json_type(value)}, expected "
                             f"{'/'.join(sorted({_json_name(t) for t in self.types}))}")
        if self.has_const and not (value == self.const and kind is type(self.const)):
            raise CodecError("schema", f"must be {json.dumps(self.const)}")
        if self.enum is not None and value not in self.enum:
            raise CodecError("schema", f"must be one of {self.enum}")
        if kind is float and not math.isfinite(value):
            raise CodecError("nan", "is not a finite number")
        if kind is int or kind is float:
            if self.minimum is not None and value < self.minimum:
                raise CodecError("schema", f"{value} < minimum {self.minimum}")
            if self.maximum is not None and value > self.maximum:
                raise CodecError("schema", f"{value} > maximum {self.maximum}")
            if self.index is not None:
                size = ctx.size(self.index)
                if size is not None and not 0 <= value < size:
                    raise CodecError("schema", f"{value} is not an index into {self.index}")
        elif kind is str:
            if self.min_len is not None and len(value) < self.min_len:
                raise CodecError("schema", f"shorter than {self.min_len} characters")
            if self.max_len is not None and len(value) > self.max_len:
                raise CodecError("schema", f"longer than {self.max_len} characters")

    def decode(self, value: Any, ctx: _Ctx) -> Any:
        self.check(value, ctx)
        return value


class _Object(_Basic):
    def __init__(self, spec: Mapping[str, Any], compile_: Callable[[Any], _Node]) -> None:
        super().__init__(spec)
        self.props = {k: compile_(v) for k, v in spec.get("properties", {}).items()}
        self.required = frozenset(spec.get("required", ()))
        extra = spec.get("additionalProperties", True)
        self.extra: _Node | None | bool = compile_(extra) if isinstance(extra, dict) else extra
        self.converting = [k for k, node in self.props.items() if node.converts]
        self.converts = bool(self.converting) or (
            isinstance(self.extra, _Node) and self.extra.converts)

    def decode(self, value: Any, ctx: _Ctx) -> Any:
        self.check(value, ctx)
        if value is None:
            return None
        if not self.required <= value.keys():
            missing = sorted(self.required - value.keys())
            raise CodecError("schema", f"lacks field(s) {', '.join(missing)}")
        out = dict(value) if self.converts else value
        for key, item in value.items():
            node = self.props.get(key)
            if node is None:
                if self.extra is False:
                    raise CodecError("schema", f"has unknown field '{key}'")
                if self.extra is True:
                    continue
                node = self.extra
            try:
                result = node.decode(item, ctx)
            except CodecError as exc:
                raise exc.at(key) from None
            if node.converts:
                out[key] = result
        return out

    def encode(self, value: Any, ctx: _Ctx) -> Any:
        if not self.converts or value is None:
            return value
        out = dict(value)
        for key, item in value.items():
            node = self.props.get(key, self.extra if isinstance(self.extra, _Node) else None)
            if node is not None and node.converts:
                try:
                    out[key] = node.encode(item, ctx)
                except CodecError as exc:
                    raise exc.at(key) from None
        return out


class _Array(_Basic):
    def __init__(self, spec: Mapping[str, Any], compile_: Callable[[Any], _Node]) -> None:
        super().__init__(spec)
        self.items = compile_(spec["items"]) if "items" in spec else None
        self.min_items = spec.get("minItems")
        self.max_items = spec.get("maxItems")
        self.converts = self.items is not None and self.items.converts

    def decode(self, value: Any, ctx: _Ctx) -> Any:
        self.check(value, ctx)
        if value is None:
            return None
        if self.min_items is not None and len(value) < self.min_items:
            raise CodecError("length", f"has {len(value)} < {self.min_items} items")
        if self.max_items is not None and len(value) > self.max_items:
            raise CodecError("length", f"has {len(value)} > {self.max_items} items")
        if self.items is None:
            return value
        out = []
        for idx, item in enumerate(value):
            try:
                out.append(self.items.decode(item, ctx))
            except CodecError as exc:
                raise exc.at(idx) from None
        return out if self.converts else value

    def encode(self, value: Any, ctx: _Ctx) -> Any:
        if not self.converts or value is None:
            return value
        assert self.items is not None
        return [self.items.encode(item, ctx) for item in value]


class _NdArray(_Basic):
    """A numeric list, checked and converted in one vectorised pass."""

    converts = True

    def __init__(self, spec: Mapping[str, Any]) -> None:
        super().__init__(spec)
        opts = spec["x-ndarray"]
        unknown = set(opts) - _NDARRAY_KEYS
        if unknown:
            raise ValueError(f"unknown x-ndarray option(s) {sorted(unknown)}")
        self.dtype = {"int64": np.int64, "float64": np.float64}[opts["dtype"]]
        self.is_float = self.dtype is np.float64
        self.length = opts.get("length")
        self.allow_inf = bool(opts.get("inf", False))
        if self.allow_inf and not self.is_float:
            raise ValueError("x-ndarray 'inf' applies to float64 lists only")
        self.numpy = bool(opts.get("numpy", False))
        self.below = opts.get("below")
        self.allowed = frozenset({int, float} | ({type(None)} if self.allow_inf else set())
                                 if self.is_float else {int})

    def _check_length(self, n: int, ctx: _Ctx) -> None:
        want = ctx.size(self.length)
        if want is not None and n != want:
            raise CodecError("length", f"has {n} entries, expected {want} ({self.length})")

    def decode(self, value: Any, ctx: _Ctx) -> Any:
        if value is None:
            self.check(value, ctx)
            return None
        if type(value) is not list:
            raise CodecError("schema", f"is {_json_type(value)}, expected a numeric list")
        self._check_length(len(value), ctx)
        kinds = set(map(type, value))
        if not kinds <= self.allowed:
            if type(None) in kinds:
                raise CodecError("nan", "holds null where a number is required")
            bad = next(v for v in value if type(v) not in self.allowed)
            want = "numbers" if self.is_float else "integers"
            raise CodecError("schema", f"holds {_json_type(bad)}, expected {want}")
        try:
            arr = np.array(value, dtype=self.dtype)
        except OverflowError:
            raise CodecError("schema", "holds a number out of range") from None
        if self.is_float and not np.isfinite(arr).all():
            nulls = np.isnan(arr)  # JSON has no NaN literal we accept: NaN means null
            if nulls.any():
                arr[nulls] = np.inf
            if not (np.isfinite(arr) | nulls).all():
                raise CodecError("nan", "holds a non-finite number")
        if self.below is not None and arr.size:
            size = ctx.size(self.below)
            if size is not None and (arr.min() < 0 or arr.max() >= size):
                raise CodecError("schema", f"holds a value that is not an index into "
                                 f"{self.below}")
        if self.numpy:
            arr.setflags(write=False)
            return arr
        if type(None) in kinds:
            return [math.inf if v is None else v for v in value]
        return value

    def encode(self, value: Any, ctx: _Ctx) -> Any:
        if value is None:
            return None
        arr = np.asarray(value)
        if arr.ndim != 1:
            raise CodecError("schema", f"has shape {arr.shape}, expected a flat list")
        if self.is_float:
            if arr.dtype.kind not in "iuf" and arr.size:
                raise CodecError("schema", f"has dtype {arr.dtype}, expected numbers")
            arr = arr.astype(np.float64, copy=False)
            if np.isnan(arr).any() or (arr == -np.inf).any():
                raise CodecError("nan", "holds NaN or -inf")
            out = arr.tolist()
            infinite = np.flatnonzero(np.isinf(arr))
            if infinite.size and not self.allow_inf:
                raise CodecError("nan", "holds +inf where only finite numbers are allowed")
            for idx in infinite.tolist():
                out[idx] = None
            return out
        if arr.size and arr.dtype.kind not in "iu":
            raise CodecError("schema", f"has dtype {arr.dtype}, expected integers")
        return arr.astype(np.int64, copy=False).tolist()


class _Payload(_Node):
    """The algorithm-specific payload, checked against the algorithm's own schema."""

    converts = True

    def __init__(self, spec: Mapping[str, Any]) -> None:
        self.base = _Basic(spec)

    def decode(self, value: Any, ctx: _Ctx) -> Any:
        self.base.check(value, ctx)
        return value if ctx.payload is None else ctx.payload.decode(value, ctx)

    def encode(self, value: Any, ctx: _Ctx) -> Any:
        return dict(value) if ctx.payload is None else ctx.payload.encode(dict(value), ctx)


class _WorldField(_Node):
    """A world object, validated by ``world_from_dict`` with the receiver's size limits."""

    converts = True

    def decode(self, value: Any, ctx: _Ctx) -> World:
        if type(value) is not dict:
            raise CodecError("schema", f"is {_json_type(value)}, expected a world object")
        for name, limit in (("agents", ctx.max_agents), ("tasks", ctx.max_tasks)):
            items = value.get(name)
            if isinstance(items, list) and len(items) > limit:
                raise CodecError("size", f"world has {len(items)} {name} > limit {limit}")
        try:
            return world_from_dict(value, max_agents=ctx.max_agents, max_tasks=ctx.max_tasks)
        except WorldError as exc:
            raise CodecError("world", str(exc)) from None

    def encode(self, value: Any, ctx: _Ctx) -> Any:
        return value.to_dict() if isinstance(value, World) else value


def _json_name(kind: type) -> str:
    return {dict: "object", list: "array", str: "string", int: "integer", float: "number",
            bool: "boolean", type(None): "null"}.get(kind, kind.__name__)


def _json_type(value: Any) -> str:
    return _json_name(type(value))


def compile_schema(spec: Mapping[str, Any]) -> _Node:
    """Compile a schema of the documented subset; unknown keywords are an error, so a typo
    in a schema file cannot silently disable a check."""
    if not isinstance(spec, dict):
        raise ValueError(f"a schema must be an object, got {spec!r}")
    unknown = set(spec) - _NODE_KEYS
    if unknown:
        raise ValueError(f"unsupported schema keyword(s) {sorted(unknown)}")
    if "x-ndarray" in spec:
        return _NdArray(spec)
    if spec.get("x-payload"):
        return _Payload(spec)
    if spec.get("x-world"):
        return _WorldField()
    types = spec.get("type")
    names = {types} if isinstance(types, str) else set(types or ())
    if "object" in names or "properties" in spec:
        return _Object(spec, compile_schema)
    if "array" in names or "items" in spec:
        return _Array(spec, compile_schema)
    return _Basic(spec)


# ------------------------------------------------------------------------ the codec

def default_schema_dir() -> Path:
    """Where the schema files are: a source checkout keeps them beside the package, an
    install (colcon, pip) under ``share/gaca_ros/msg_schemas`` of its prefix."""
    here = Path(__file__).resolve()
    for parent in here.parents:
        for candidate in (parent / "msg_schemas", parent / "share" / "gaca_ros" / "msg_schemas"):
            if (candidate / "state.v1.json").is_file():
                return candidate
    fallback = Path(sys.prefix) / "share" / "gaca_ros" / "msg_schemas"
    if (fallback / "state.v1.json").is_file():
        return fallback
    raise FileNotFoundError("msg_schemas/ not found beside gaca_ros or under share/gaca_ros")


@dataclass(frozen=True)
class _Kind:
    version: int
    node: _Node


class Codec:
    """Encoders and decoders compiled from the schema files of one directory."""

    def __init__(self, directory: str | Path | None = None) -> None:
        self.directory = Path(directory) if directory is not None else default_schema_dir()
        self._kinds: dict[str, _Kind] = {}
        self._payloads: dict[str, _Node] = {}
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

    def _encode(self, kind: str, data: dict[str, Any], ctx: _Ctx) -> str:
        entry = self._kinds[kind]
        wire = entry.node.encode({"kind": kind, "v": entry.version, **data}, ctx)
        entry.node.decode(wire, ctx)  # what we send must pass the receivers' checks
        try:
            return json.dumps(wire, separators=(",", ":"), allow_nan=False)
        except ValueError as exc:
            raise CodecError("nan", str(exc)) from None

    def _parse(self, kind: str, text: str | bytes, max_bytes: int) -> dict[str, Any]:
        if len(text) > max_bytes:
            raise CodecError("size", f"{len(text)} bytes > limit {max_bytes}")
        try:
            data = _DECODER.decode(text.decode() if isinstance(text, bytes) else text)
        except CodecError:
            raise
        except (ValueError, TypeError, RecursionError) as exc:
            # RecursionError: nesting deeper than the C parser's stack guard ("[[[...")
            raise CodecError("json", f"not JSON ({exc})") from None
        if type(data) is not dict:
            raise CodecError("json", f"a message must be a JSON object, got {_json_type(data)}")
        if data.get("kind") != kind:
            raise CodecError("kind", f"expected a '{kind}' message, got {data.get('kind')!r}")
        if data.get("v") != self._kinds[kind].version or type(data.get("v")) is not int:
            raise CodecError("version", f"'{kind}' version {data.get('v')!r} is not "
                             f"supported (this codec reads v{self._kinds[kind].version})")
        return data

    def _check(self, kind: str, data: dict[str, Any], ctx: _Ctx) -> dict[str, Any]:
        return self._kinds[kind].node.decode(data, ctx)

    def _payload_ctx(self, algorithm: str, n_agents: int, n_tasks: int) -> _Ctx:
        return _Ctx(agents=n_agents, tasks=n_tasks, payload=self._payloads.get(algorithm))

    # -- world ------------------------------------------------------------------------

    def encode_world(self, msg: WorldMessage) -> str:
        data = {"world_id": msg.world_id, "label": msg.label, "algorithm": msg.algorithm,
                "options": dict(msg.options), "topology": msg.topology,
                "loss": float(msg.loss), "seed": int(msg.seed), "max_rounds": msg.max_rounds,
                "refine": bool(msg.refine), "oracle": bool(msg.oracle), "world": msg.world}
        return self._encode("world", data, _Ctx())

    def decode_world(self, text: str | bytes, *, max_agents: int = DEFAULT_MAX_AGENTS,
                     max_tasks: int = DEFAULT_MAX_TASKS,
                     max_bytes: int = DEFAULT_MAX_BYTES) -> WorldMessage:
        data = self._parse("world", text, max_bytes)
        d = self._check("world", data, _Ctx(max_agents=max_agents, max_tasks=max_tasks))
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
        return self._encode("state", data, self._payload_ctx(st.algorithm, n_agents, n_tasks))

    def decode_state(self, text: str | bytes, *, world_id: str, algorithm: str,
                     n_agents: int, n_tasks: int,
                     max_bytes: int = DEFAULT_MAX_BYTES) -> StateMessage:
        """Decode a state of world ``world_id``; cheap checks (world, algorithm, sender)
        come before the full schema, because states of other worlds are routine."""
        data = self._parse("state", text, max_bytes)
        if data.get("world_id") != world_id:
            raise CodecError("world_id", f"state of world {data.get('world_id')!r}")
        if data.get("algorithm") != algorithm:
            raise CodecError("algorithm", f"state of algorithm {data.get('algorithm')!r}, "
                             f"the world runs '{algorithm}'")
        sender = data.get("sender")
        if type(sender) is int and not 0 <= sender < n_agents:
            raise CodecError("sender", f"sender {sender} outside 0..{n_agents - 1}")
        d = self._check("state", data, self._payload_ctx(algorithm, n_agents, n_tasks))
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
        return self._encode("result", data, _Ctx(tasks=n_tasks))

    def _decode_for_world(self, kind: str, text: str | bytes, worlds: Mapping[str, World],
                          max_bytes: int) -> tuple[dict[str, Any], World]:
        """A message about one of ``worlds`` (by its ``world_id``), checked against that
        world's sizes; a message about any other world is refused as ``world_id``."""
        data = self._parse(kind, text, max_bytes)
        world = worlds.get(data.get("world_id"))  # type: ignore[arg-type]
        if world is None:
            raise CodecError("world_id", f"{kind} of unknown world {data.get('world_id')!r}")
        return self._check(kind, data, _Ctx(agents=world.n_agents, tasks=world.n_tasks)), world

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
        return self._encode("oracle", data, _Ctx())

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


def _reject_constant(name: str) -> Any:
    """JSON decoder hook for the non-standard NaN/Infinity literals Python would accept."""
    raise CodecError("nan", f"non-finite literal {name}")


#: One decoder for every message: building one per call costs more than small messages.
_DECODER = json.JSONDecoder(parse_constant=_reject_constant)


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
