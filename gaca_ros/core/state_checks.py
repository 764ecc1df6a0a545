"""Semantic checks of a received state against the world, before any allocator uses it.

The message schema checks shapes and types; it cannot know that an owner in ``z`` must be
an agent of this world, or that the order values of one route must count 0, 1, 2, ... A
state that passes the schema but not these checks would make an allocator index out of
range or decode routes that do not exist, so a receiver drops it (counted, logged) instead:
a bad neighbour is never a reason to give up a world.

Each algorithm's descriptor (``core.algorithms``) names its check; an algorithm without
one gets the shape check alone.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any, Mapping, Sequence

import numpy as np

from gaca_ros.core.algorithms import registry
from gaca_ros.core.interface import AgentState, validate_state_shape


class StateError(ValueError):
    """A state that is well formed but means nothing in this world; ``path`` names where."""


def _ints_within(name: str, values: np.ndarray | Sequence[int], low: int, high: int) -> None:
    if len(values) and (min(values) < low or max(values) > high):
        bad = next(v for v in values if not low <= v <= high)
        raise StateError(f"{name}: value {int(bad)} outside {low}..{high}")


def _timestamps(s: np.ndarray) -> None:
    if s.size and not (np.isfinite(s).all() and s.min() >= 0):
        raise StateError("s: timestamps must be finite and non-negative")


def _bids(name: str, y: np.ndarray | Sequence[float]) -> None:
    # ``not v >= 0`` also holds for NaN
    if len(y) and not (min(y) >= 0 and not any(v != v for v in y)):
        raise StateError(f"{name}: bids must be non-negative (or +inf)")


def _gaca_values(where: str, tasks: Sequence[int] | None, z: Any, o: Any, y: Any,
                 n_agents: int, n_tasks: int) -> None:
    """Ranges of one set of GACA entries: owners are agents, unassigned ids are
    ``-(1 + task)``, orders are positions in a route of at most ``n_tasks`` tasks.

    Lists of a state are numpy arrays (one vectorised pass each), the short lists of its
    payload plain Python ones (numpy's per-call cost would exceed their whole check)."""
    if tasks is not None:
        if not len(tasks) == len(z) == len(o) == len(y):
            raise StateError(f"{where}: tasks, z, o and y differ in length")
        if len(set(tasks)) != len(tasks):
            raise StateError(f"{where}: a task is listed twice")
        _ints_within(f"{where}.tasks", tasks, 0, n_tasks - 1)
    _ints_within(f"{where}.z", z, -n_tasks, n_agents - 1)
    _ints_within(f"{where}.o", o, 0, n_tasks - 1)
    _bids(f"{where}.y", y)


def _gaca_array_values(z: np.ndarray, o: np.ndarray, y: np.ndarray, n_agents: int,
                       n_tasks: int) -> None:
    """:func:`_gaca_values` of a state's own lists, vectorised."""
    for name, arr, low, high in (("z", z, -n_tasks, n_agents - 1), ("o", o, 0, n_tasks - 1)):
        if arr.size and (arr.min() < low or arr.max() > high):
            _ints_within(f"state.{name}", arr.tolist(), low, high)
    if y.size and not y.min() >= 0:  # NaN fails this too
        raise StateError("state.y: bids must be non-negative (or +inf)")


def _gaca_encoding(where: str, z: np.ndarray, o: np.ndarray) -> None:
    """Every route and every unassigned run must be numbered 0..k-1 exactly once, and an
    unassigned run's identifier must name its smallest task (see core.gaca.allocation).

    Run after the range checks, so owners and orders index the world. The verdict depends
    on the lists' contents alone and is remembered by them: the committed lists every
    state of a round carries (its own with the undo applied) are the same for all senders
    once they agree, so a receiver checks them once a round instead of once a state."""
    fault = _encoding_fault(np.ascontiguousarray(z, dtype=np.int64).tobytes(),
                            np.ascontiguousarray(o, dtype=np.int64).tobytes())
    if fault is not None:
        raise StateError(f"{where}: {fault}")


#: Verdicts remembered: a round's distinct lists are a proposal per sender and the committed
#: lists, far fewer; the keys hold 16 bytes per task (16 kB a list pair at 1000 tasks).
ENCODING_MEMORY = 256


@lru_cache(maxsize=ENCODING_MEMORY)
def _encoding_fault(z_bytes: bytes, o_bytes: bytes) -> str | None:
    """What is wrong with the encoding of lists ``z`` and ``o`` (int64 bytes), if anything.

    The k entries of a run number it 0..k-1 exactly once when every order is below k and
    no (run, order) pair repeats; a run's identifier names its smallest task when that
    task is in the run and no member comes before it."""
    z, o = np.frombuffer(z_bytes, dtype=np.int64), np.frombuffer(o_bytes, dtype=np.int64)
    n = len(z)
    if n == 0:
        return None
    labels = z - z.min()
    counts = np.bincount(labels)
    if not ((o < counts[labels]).all() and np.bincount(labels * n + o).max() == 1):
        return "the order list o does not number a route 0..k-1"
    unassigned = np.flatnonzero(z < 0)
    named = -1 - z[unassigned]
    wrong = (named > unassigned) | (z[named] != z[unassigned])
    if wrong.any():
        label = int(z[unassigned[np.argmax(wrong)]])
        return f"unassigned id {label} does not name the smallest task of its run"
    return None


def check_gaca_state(state: AgentState, n_agents: int, n_tasks: int) -> None:
    if state.o is None:
        raise StateError("o: GACA states carry an order list")
    _timestamps(state.s)
    _gaca_array_values(state.z, state.o, state.y, n_agents, n_tasks)
    _gaca_encoding("state", state.z, state.o)
    payload: Mapping[str, Any] = state.payload
    undo = payload["undo"]
    _gaca_values("payload.undo", undo["tasks"], undo["z"], undo["o"], undo["y"], n_agents,
                 n_tasks)
    if undo["tasks"]:  # else the committed lists are the state's own, checked above
        z, o = np.array(state.z), np.array(state.o)
        idx = list(undo["tasks"])
        z[idx], o[idx] = undo["z"], undo["o"]
        _gaca_encoding("committed lists (state with undo applied)", z, o)
    for k, entry in enumerate(payload["relay"]):
        _gaca_values(f"payload.relay[{k}]", entry["tasks"], entry["z"], entry["o"], entry["y"],
                     n_agents, n_tasks)


def check_cbba_state(state: AgentState, n_agents: int, n_tasks: int) -> None:
    """CBBA's own table check (winners are agents or unassigned, bids finite), plus
    timestamps that are round numbers."""
    from gaca_ros.core.cbba.agent import validate_table  # CBBA loads only where it runs

    try:
        validate_table(state, n_agents)
    except ValueError as exc:
        raise StateError(str(exc)) from None
    _timestamps(state.s)


def check_state(state: AgentState, n_agents: int, n_tasks: int) -> None:
    """Raise :class:`StateError` unless ``state`` means something in an
    ``n_agents`` x ``n_tasks`` world (shapes first, then the algorithm's own rules)."""
    try:
        validate_state_shape(state, n_agents, n_tasks)
    except ValueError as exc:
        raise StateError(str(exc)) from None
    spec = registry().get(state.algorithm)
    check = spec.state_check if spec is not None else None
    if check is not None:
        try:
            check(state, n_agents, n_tasks)
        except (KeyError, TypeError) as exc:  # payload fields the schema did not pin down
            raise StateError(f"payload: {exc!r}") from None
