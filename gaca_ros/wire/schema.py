"""The schema compiler: ``msg_schemas/*.json`` turned into fast validators.

A generic JSON Schema validator per message would not keep up with 20 robots exchanging 20
states a round on two cores, so :func:`compile_schema` turns each schema file into a tree
of nodes that check fields with exact type tests and check numeric lists in one vectorised
numpy pass (lengths against the message's world, NaN rejected, ``+inf`` allowed where the
schema says so and sent as ``null``). ``msg_schemas/README.md`` documents the JSON Schema
subset and the ``x-`` extensions; an unknown keyword is an error, never ignored.

The native path. The same tree also builds, per world size, a msgspec type that checks a
message in C while parsing it (:func:`native_decoder`): for the states every robot takes
19 times a round that is a tenth of the node walk's CPU. A native type never accepts what
the nodes refuse; it may refuse more (a construct it cannot express exactly, an integer
beyond 64 bits in a float list), and whatever it refuses goes to the node walk, which
decides and names the reason. So the native path changes the cost, never a verdict.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from types import GenericAlias
from typing import Annotated, Any, Callable, Literal, Mapping, Optional, Union

import numpy as np

try:  # the native path is optional: without msgspec the node walk checks every message
    import msgspec
except ImportError:  # pragma: no cover - the lock installs it
    msgspec = None  # type: ignore[assignment]

from gaca_ros.core.world import DEFAULT_MAX_AGENTS, DEFAULT_MAX_TASKS, World, WorldError
from gaca_ros.core.world import world_from_dict
from gaca_ros.wire.messages import CodecError
from gaca_ros.share import share_dir

@dataclass(frozen=True)
class Ctx:
    """What a message is checked against: its world's sizes, payload schema and limits."""

    agents: int | None = None
    tasks: int | None = None
    payload: Node | None = None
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
#: Numeric lists up to this long are checked in plain Python (see ``_NdArray``).
SMALL_LIST = 16
_INT64 = 2**63
#: What a native type's decoded value goes through to become what ``decode`` returns
#: (``None``: it already is).
Convert = Optional[Callable[[Any], Any]]


class NoNativeType(ValueError):
    """A schema construct msgspec cannot check exactly as the node does."""


def _meta(typ: Any, **constraints: Any) -> Any:
    """``typ`` under msgspec constraints (those given as ``None`` left out)."""
    given = {k: v for k, v in constraints.items() if v is not None}
    return Annotated[typ, msgspec.Meta(**given)] if given else typ


def _nullable(typ: Any, convert: Convert, types: tuple[type, ...] | None) -> tuple[Any, Convert]:
    """``typ`` or ``null`` when the schema's types allow ``null`` (the conversion passes
    ``null`` through)."""
    if types is None or type(None) not in types:
        return typ, convert
    if convert is None:
        return Optional[typ], None
    inner = convert
    return Optional[typ], lambda value: None if value is None else inner(value)


def _frozen(arr: np.ndarray) -> np.ndarray:
    arr.setflags(write=False)
    return arr


class Node:
    """One compiled schema node.

    ``decode`` validates a value parsed from JSON and returns it converted (numeric lists
    to numpy arrays, ``null`` bids to ``+inf``, world objects to :class:`World`);
    ``encode`` does the reverse for outgoing values. ``converts`` is False when both are
    the identity for this subtree, so containers skip walking it on the hot path.
    """

    converts = False

    def decode(self, value: Any, ctx: Ctx) -> Any:
        raise NotImplementedError

    def encode(self, value: Any, ctx: Ctx) -> Any:
        return value

    def native(self, ctx: Ctx) -> tuple[Any, Convert]:
        """A msgspec type that accepts no value :meth:`decode` refuses under ``ctx``, and
        the conversion of what it decodes to what :meth:`decode` returns. Raises
        :class:`NoNativeType` for a subtree it cannot express (see the module docstring)."""
        raise NoNativeType(f"{type(self).__name__} has no native type")


class _Basic(Node):
    """Scalars, enums and the type test every node starts with."""

    def __init__(self, spec: Mapping[str, Any]) -> None:
        types = spec.get("type")
        names = [types] if isinstance(types, str) else list(types or [])
        unknown = [n for n in names if n not in _JSON_TYPES]
        if unknown:
            raise ValueError(f"unsupported type(s) {unknown}")
        self.types: tuple[type, ...] | None = (
            tuple({t for n in names for t in _JSON_TYPES[n]}) if names else None)
        self.enum = spec.get("enum")
        self.has_const = "const" in spec
        self.const = spec.get("const")
        self.minimum = spec.get("minimum")
        self.maximum = spec.get("maximum")
        self.min_len = spec.get("minLength")
        self.max_len = spec.get("maxLength")
        self.index = spec.get("x-index")

    def check(self, value: Any, ctx: Ctx) -> None:
        kind = type(value)
        if self.types is not None and kind not in self.types:
            raise CodecError("schema", f"is {json_type(value)}, expected "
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

    def decode(self, value: Any, ctx: Ctx) -> Any:
        self.check(value, ctx)
        return value

    def native(self, ctx: Ctx) -> tuple[Any, Convert]:
        exact = [self.const] if self.has_const else self.enum
        if exact is not None:  # a literal, checked by the nodes' own test at build time
            for value in exact:
                if type(value) not in (str, int) or (type(value) is int and
                                                      self.types is not None and
                                                      int not in self.types):
                    raise NoNativeType(f"literal {value!r}")
                self.check(value, ctx)
            return Literal[tuple(exact)], None
        if self.types is None:
            if any(v is not None for v in (self.minimum, self.maximum, self.min_len,
                                           self.max_len, self.index)):
                raise NoNativeType("constraints without a type")
            return Any, None
        low, high, below = self.minimum, self.maximum, None
        size = ctx.size(self.index) if self.index is not None else None
        if size is not None:  # an index: 0 <= value < size
            low, below = max(0, low) if low is not None else 0, size
        options = []
        for kind in self.types:
            if kind is int or kind is float:
                options.append(_meta(kind, ge=low, le=high, lt=below))
            elif kind is str:
                options.append(_meta(str, min_length=self.min_len, max_length=self.max_len))
            elif kind is bool or kind is type(None):
                options.append(None if kind is type(None) else bool)
            else:
                raise NoNativeType(f"a {kind.__name__} without its own node")
        return Union[tuple(options)], None


class _Object(_Basic):
    def __init__(self, spec: Mapping[str, Any], compile_: Callable[[Any], Node]) -> None:
        super().__init__(spec)
        self.props = {k: compile_(v) for k, v in spec.get("properties", {}).items()}
        self.required = frozenset(spec.get("required", ()))
        extra = spec.get("additionalProperties", True)
        self.extra: Node | None | bool = compile_(extra) if isinstance(extra, dict) else extra
        self.converting = [k for k, node in self.props.items() if node.converts]
        self.converts = bool(self.converting) or (
            isinstance(self.extra, Node) and self.extra.converts)

    def decode(self, value: Any, ctx: Ctx) -> Any:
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
                if not isinstance(self.extra, Node):  # False, or True/None: any value
                    if self.extra is False:
                        raise CodecError("schema", f"has unknown field '{key}'")
                    continue
                node = self.extra
            try:
                result = node.decode(item, ctx)
            except CodecError as exc:
                raise exc.at(key) from None
            if node.converts:
                out[key] = result
        return out

    def encode(self, value: Any, ctx: Ctx) -> Any:
        if not self.converts or value is None:
            return value
        out = dict(value)
        for key, item in value.items():
            node = self.props.get(key, self.extra if isinstance(self.extra, Node) else None)
            if node is not None and node.converts:
                try:
                    out[key] = node.encode(item, ctx)
                except CodecError as exc:
                    raise exc.at(key) from None
        return out

    def native(self, ctx: Ctx) -> tuple[Any, Convert]:
        if not self.props and isinstance(self.extra, Node):  # a map of checked values
            value_type, convert_value = self.extra.native(ctx)
            if convert_value is None:
                return _nullable(GenericAlias(dict, (str, value_type)), None, self.types)
            each = convert_value
            return _nullable(GenericAlias(dict, (str, value_type)),
                             lambda value: {k: each(v) for k, v in value.items()}, self.types)
        if self.extra is not False:  # the nodes keep unknown fields; a struct would not
            raise NoNativeType("an object open to unknown fields")
        fields: list[tuple[Any, ...]] = []
        converts: list[tuple[str, Callable[[Any], Any]]] = []
        for key in sorted(self.required | self.props.keys()):
            node = self.props.get(key)
            typ, convert = node.native(ctx) if node is not None else (Any, None)
            if key in self.required:
                fields.append((key, typ))
            else:
                fields.append((key, Union[typ, msgspec.UnsetType], msgspec.UNSET))
            if convert is not None:
                converts.append((key, convert))
        struct = msgspec.defstruct("Object", fields, kw_only=True, forbid_unknown_fields=True)
        as_dict, unset = msgspec.structs.asdict, msgspec.UNSET
        optional = len(fields) > len(self.required)

        def to_dict(value: Any) -> dict[str, Any]:
            out = as_dict(value)
            if optional:
                out = {k: v for k, v in out.items() if v is not unset}
            for key, convert in converts:
                if key in out:
                    out[key] = convert(out[key])
            return out

        return _nullable(struct, to_dict, self.types)


class _Array(_Basic):
    def __init__(self, spec: Mapping[str, Any], compile_: Callable[[Any], Node]) -> None:
        super().__init__(spec)
        self.items = compile_(spec["items"]) if "items" in spec else None
        self.min_items = spec.get("minItems")
        self.max_items = spec.get("maxItems")
        self.converts = self.items is not None and self.items.converts

    def decode(self, value: Any, ctx: Ctx) -> Any:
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

    def encode(self, value: Any, ctx: Ctx) -> Any:
        if not self.converts or value is None:
            return value
        assert self.items is not None
        return [self.items.encode(item, ctx) for item in value]

    def native(self, ctx: Ctx) -> tuple[Any, Convert]:
        item_type, convert_item = self.items.native(ctx) if self.items else (Any, None)
        typ = _meta(GenericAlias(list, (item_type,)), min_length=self.min_items,
                    max_length=self.max_items)
        if convert_item is None:
            return _nullable(typ, None, self.types)
        each = convert_item
        return _nullable(typ, lambda value: [each(v) for v in value], self.types)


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

    def _check_length(self, n: int, ctx: Ctx) -> None:
        want = ctx.size(self.length)
        if want is not None and n != want:
            raise CodecError("length", f"has {n} entries, expected {want} ({self.length})")

    def decode(self, value: Any, ctx: Ctx) -> Any:
        if value is None:
            self.check(value, ctx)
            return None
        if type(value) is not list:
            raise CodecError("schema", f"is {json_type(value)}, expected a numeric list")
        self._check_length(len(value), ctx)
        kinds = set(map(type, value))
        if not kinds <= self.allowed:
            if type(None) in kinds:
                raise CodecError("nan", "holds null where a number is required")
            bad = next(v for v in value if type(v) not in self.allowed)
            want = "numbers" if self.is_float else "integers"
            raise CodecError("schema", f"holds {json_type(bad)}, expected {want}")
        if len(value) <= SMALL_LIST:
            return self._decode_small(value, kinds, ctx)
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

    def _decode_small(self, value: list, kinds: set[type], ctx: Ctx) -> Any:
        """:meth:`decode` of a short list: the same checks in plain Python, which for a
        handful of numbers costs a fraction of numpy's per-call overhead (a GACA state
        carries a dozen such lists)."""
        numbers = [v for v in value if v is not None] if type(None) in kinds else value
        if self.is_float:
            try:
                finite = all(map(math.isfinite, numbers))
            except OverflowError:  # an integer beyond any float
                raise CodecError("schema", "holds a number out of range") from None
            if not finite:
                raise CodecError("nan", "holds a non-finite number")
        elif any(not -_INT64 <= v < _INT64 for v in numbers):
            raise CodecError("schema", "holds a number out of range")
        if self.below is not None and numbers:
            size = ctx.size(self.below)
            if size is not None and (min(numbers) < 0 or max(numbers) >= size):
                raise CodecError("schema", f"holds a value that is not an index into "
                                 f"{self.below}")
        if numbers is not value:
            value = [math.inf if v is None else v for v in value]
        if not self.numpy:
            return value
        arr = np.array(value, dtype=self.dtype)
        arr.setflags(write=False)
        return arr

    def native(self, ctx: Ctx) -> tuple[Any, Convert]:
        int64 = _meta(int, ge=-_INT64, le=_INT64 - 1)
        if self.is_float:  # a plain list keeps integers as the nodes do; an array does not
            item = float if self.numpy else Union[int64, float]
        else:
            size = ctx.size(self.below) if self.below is not None else None
            item = int64 if size is None else _meta(int, ge=0, lt=size)
        if self.allow_inf:
            item = Optional[item]
        want = ctx.size(self.length)
        typ = _meta(GenericAlias(list, (item,)), min_length=want, max_length=want)
        convert: Convert = None
        if self.numpy and not self.is_float:
            def convert(value: list) -> np.ndarray:
                return _frozen(np.array(value, dtype=np.int64))
        elif self.numpy:
            def convert(value: list) -> np.ndarray:
                arr = np.array(value, dtype=np.float64)  # null becomes NaN, then +inf
                if self.allow_inf:
                    nulls = np.isnan(arr)
                    if nulls.any():
                        arr[nulls] = np.inf
                return _frozen(arr)
        elif self.allow_inf:
            def convert(value: list) -> list:
                return [math.inf if v is None else v for v in value] if None in value \
                    else value
        return _nullable(typ, convert, self.types)

    def encode(self, value: Any, ctx: Ctx) -> Any:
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


class _Payload(Node):
    """The algorithm-specific payload, checked against the algorithm's own schema."""

    converts = True

    def __init__(self, spec: Mapping[str, Any]) -> None:
        self.base = _Basic(spec)

    def decode(self, value: Any, ctx: Ctx) -> Any:
        self.base.check(value, ctx)
        return value if ctx.payload is None else ctx.payload.decode(value, ctx)

    def encode(self, value: Any, ctx: Ctx) -> Any:
        return dict(value) if ctx.payload is None else ctx.payload.encode(dict(value), ctx)

    def native(self, ctx: Ctx) -> tuple[Any, Convert]:
        if ctx.payload is not None:
            return ctx.payload.native(ctx)
        if self.base.types != (dict,):
            raise NoNativeType("a payload that may be other than an object")
        return dict[str, Any], None


class _WorldField(Node):
    """A world object, validated by ``world_from_dict`` with the receiver's size limits."""

    converts = True

    def decode(self, value: Any, ctx: Ctx) -> World:
        if type(value) is not dict:
            raise CodecError("schema", f"is {json_type(value)}, expected a world object")
        for name, limit in (("agents", ctx.max_agents), ("tasks", ctx.max_tasks)):
            items = value.get(name)
            if isinstance(items, list) and len(items) > limit:
                raise CodecError("size", f"world has {len(items)} {name} > limit {limit}")
        try:
            return world_from_dict(value, max_agents=ctx.max_agents, max_tasks=ctx.max_tasks)
        except WorldError as exc:
            raise CodecError("world", str(exc)) from None

    def encode(self, value: Any, ctx: Ctx) -> Any:
        return value.to_dict() if isinstance(value, World) else value


def _json_name(kind: type) -> str:
    return {dict: "object", list: "array", str: "string", int: "integer", float: "number",
            bool: "boolean", type(None): "null"}.get(kind, kind.__name__)


def json_type(value: Any) -> str:
    return _json_name(type(value))


def compile_schema(spec: Mapping[str, Any]) -> Node:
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


#: What a native decoder returns for a text it refuses.
REFUSED = object()


@lru_cache(maxsize=64)
def native_decoder(node: Node, ctx: Ctx) -> Callable[[str | bytes], Any] | None:
    """A function from a message text to what ``node.decode`` returns for it under
    ``ctx``, or :data:`REFUSED` (then ask the nodes: they decide and say why); ``None``
    when msgspec is missing or the schema has no native type. Built once per world size."""
    if msgspec is None:
        return None
    try:
        typ, convert = node.native(ctx)
        decode = msgspec.json.Decoder(typ).decode
    except (NoNativeType, TypeError, ValueError):  # a union or bound msgspec does not take
        return None

    def native(text: str | bytes) -> Any:
        try:
            value = decode(text)
        except (msgspec.MsgspecError, UnicodeError):  # a lone surrogate fails to encode
            return REFUSED
        return value if convert is None else convert(value)

    return native


def default_schema_dir() -> Path:
    """Where the schema files are (a checkout's ``msg_schemas/`` or the installed share)."""
    return share_dir("msg_schemas", "state.v1.json")
