"""One GACA iteration as pure functions of (world, config, committed lists, proposals).

Purity is what keeps every robot's commit identical, and it also lets robots that share a
process (the simulator, or several robot nodes in one executor) share the work: results
are memoised per world on their full inputs, so a robot gets exactly what it would have
computed itself.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Callable, Hashable, Mapping, TypeVar

from gaca_ros.core.gaca.actions import Action, CandidateTable, apply_action
from gaca_ros.core.gaca.allocation import Allocation, Groups
from gaca_ros.core.gaca.config import GacaConfig
from gaca_ros.core.gaca.consensus import Delta, Proposal, resolve
from gaca_ros.core.world import World

T = TypeVar("T")

#: Entries kept per world; a run touches a handful per iteration.
MEMO_SIZE = 256
#: Candidate tables kept per world: one per committed lists, so only the current
#: iteration's (and a straggler's previous) are of use, and each holds O(agents x tasks).
TABLE_MEMO_SIZE = 4

#: Attribute of a World that holds its memo. The memo lives on the world rather than in a
#: weak-keyed table because its values (candidate tables) refer to the world: as values of
#: a global table they would keep every world ever run alive.
_MEMO_ATTRIBUTE = "_gaca_memo"


def _memo(world: World, key: Hashable, compute: Callable[[], T], *,
          memo: str = _MEMO_ATTRIBUTE, size: int = MEMO_SIZE) -> T:
    cache: OrderedDict[Hashable, Any] | None = world.__dict__.get(memo)
    if cache is None:
        cache = world.__dict__[memo] = OrderedDict()
    if key in cache:
        cache.move_to_end(key)
        return cache[key]
    value = cache[key] = compute()
    if len(cache) > size:
        cache.popitem(last=False)
    return value


def groups_of(world: World, grouping: str = "tasks") -> Groups:
    """Preprocessing (Steps 1-4) for ``world``; a pure function of the task positions (and
    of the robot starts with ``grouping="agents"``)."""
    return _memo(world, ("groups", grouping), lambda: Groups.of(world, grouping))


def initial_allocation(world: World, grouping: str = "tasks") -> Allocation:
    """Everything unassigned, in the preprocessing groups."""
    return _memo(world, ("initial", grouping), lambda: Allocation.initial(
        groups_of(world, grouping), world.n_agents, world.n_tasks))


def candidate_table(world: World, base: Allocation, config: GacaConfig) -> CandidateTable:
    return _memo(world, ("table", config, base.digest),
                 lambda: CandidateTable(world, groups_of(world, config.grouping), base, config),
                 memo=_MEMO_ATTRIBUTE + "_tables", size=TABLE_MEMO_SIZE)


@dataclass(frozen=True)
class Outcome:
    """What committing one iteration produced."""

    base: Allocation
    changed: bool
    winners: tuple[int, ...]
    invalid: tuple[int, ...]
    lost: tuple[int, ...] = ()
    joined: tuple[int, ...] = ()


def validate(world: World, base: Allocation, config: GacaConfig, sender: int,
             delta: Delta) -> Action | None:
    """The legal action a proposal encodes, or None if it encodes none.

    The receiver rebuilds the action from its own candidate table and recomputes the
    lists, so a proposal is accepted only if it is exactly what that table produces.
    """
    checked = _validated(world, base, config, sender, delta)
    return None if checked is None else checked[0]


def _validated(world: World, base: Allocation, config: GacaConfig, sender: int,
               delta: Delta) -> tuple[Action, Delta] | None:
    """:func:`validate`, with the change the action makes to ``base`` (the commit needs it).

    Read in delta space: outside its tasks a proposal's lists are the base's, so the block
    it claims and the equality of its lists with the action's are decided on its few
    entries instead of on full-length lists (the receiver's cost of each peer's state)."""
    entries = delta.entries()  # a task listed twice: the last entry, as a list write
    base_z, base_o, base_y = base.entry_lists
    # the claimed block in visiting order: by order value, ties by task (a stable sort)
    ordered = tuple(sorted((t for t, (z, _, _) in sorted(entries.items())
                            if z == sender and base_z[t] != sender),
                           key=lambda t: entries[t][1]))
    if not ordered:
        return None
    sources = {base_z[t] for t in ordered}
    if len(sources) != 1:
        return None
    action = candidate_table(world, base, config).match(sender, ordered, sources.pop())
    if action is None:
        return None
    change = Delta.between(base, *apply_action(world, groups_of(world, config.grouping),
                                               base, action, config))
    changed = {t: v for t, v in entries.items() if v != (base_z[t], base_o[t], base_y[t])}
    if change.entries() != changed:  # the lists differ from the action's somewhere
        return None
    return action, change


def commit_iteration(world: World, base: Allocation, config: GacaConfig,
                     received: Mapping[int, Delta]) -> Outcome:
    """Phase 2 over a complete set of iteration proposals (``sender -> delta``)."""
    key = ("commit", config, base.digest, tuple(sorted(received.items())))
    return _memo(world, key, lambda: _commit(world, base, config, received))


def _commit(world: World, base: Allocation, config: GacaConfig,
            received: Mapping[int, Delta]) -> Outcome:
    groups = groups_of(world, config.grouping)
    proposals: list[Proposal] = []
    invalid: list[int] = []
    lost = frozenset(m for m, d in received.items() if d.lost)
    joined = frozenset(j for d in received.values() for j in d.joins
                       if 0 <= j < base.n_agents) - base.live
    for sender in sorted(received):
        delta = received[sender]
        checked = _validated(world, base, config, sender, delta) if delta.tasks else None
        if checked is None:
            if delta.tasks:
                invalid.append(sender)
            proposals.append(Proposal(sender, base))
            continue
        action, change = checked
        proposals.append(Proposal(sender, base, action, change))
    if all(p.action is None for p in proposals) and not lost and not joined:
        return Outcome(base, False, (), tuple(invalid))
    winners: list[int] = []
    after = base
    if any(p.action is not None for p in proposals):
        z, o, y, winners = resolve(world, base, proposals, config)
        after = Allocation(z, o, y, base.n_agents, base.live)
    if lost - joined:
        after = after.released(groups, lost - joined)
    if joined:
        after = Allocation(after.z, after.o, after.y, after.n_agents, after.live | joined)
    return Outcome(after, True, tuple(winners), tuple(invalid), tuple(sorted(lost - joined)),
                   tuple(sorted(joined)))
