"""Delivery semantics of the online layer: at most once, or at least once (docs/delivery.md).

``at_least_once`` is the online layer as it always was: a robot silent for the dropout is
lost and every task it held is allocated again, so no task waits on a silent robot, and a
robot that talks but is not heard may do a task someone else does too. ``at_most_once``
never lets two robots do one task, under any partition, loss or delay: epochs need a
quorum of the fleet, a robot does a task it has reached only once a quorum vouches for it
in its epoch, a voter never vouches again for a robot it voted out until that robot has
started afresh, and an epoch leaves unallocated ("in doubt") the task a robot outside it
was last seen doing. The rules are pure functions and one small per-robot :class:`Ledger`;
:class:`~gaca_ros.core.online.robot.OnlineRobot` calls them at a few points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType
from typing import Iterable, Mapping, Protocol, Sequence

#: The delivery settings, ``OnlineSettings.delivery``.
DELIVERIES = ("at_least_once", "at_most_once")
#: (number, proposer) of an epoch, as in ``robot.EpochKey``; (0, -1) before any.
Key = tuple[int, int]
_NEVER: Key = (0, -1)


def quorum(fleet_size: int) -> int:
    """Robots that make a quorum: more than half the fleet, so two quorums share a robot."""
    return fleet_size // 2 + 1


@dataclass(frozen=True)
class Seen:
    """The latest state a reporter heard from a robot outside an epoch's roster."""

    time: float
    doing: str | None  # the task that robot was at, waiting for a quorum to do it


@dataclass(frozen=True, eq=False)
class Vouch:
    """The at-most-once part of a robot's state."""

    doing: str | None  # the task the sender is at, waiting for a quorum
    heard: Mapping[int, float]  # robot -> time of its latest state heard (those vouched for)


@dataclass
class _Peer:
    time: float
    doing: str | None
    effective: Key
    spec: Key | None
    vouched_me: float | None


class Ledger:
    """One robot's at-most-once bookkeeping: the latest state of every peer, its own votes
    (the epochs it reported in, with their rosters) and the task it waits at."""

    def __init__(self, robot_id: int, fleet_size: int) -> None:
        if not (isinstance(fleet_size, int) and fleet_size >= 1):
            raise ValueError(f"fleet_size must be a positive integer for at_most_once, got "
                             f"{fleet_size!r}")
        self.robot_id = robot_id
        self.quorum = quorum(fleet_size)
        self.doing: str | None = None
        self.arrived = math.inf
        self._peers: dict[int, _Peer] = {}
        self._votes: list[tuple[Key, frozenset[int]]] = []
        self._floors: dict[int, Key] = {}
        self._owed = False  # news a peer waits for (a vouch, a done): send next round
        self._told = False  # the wait at ``doing`` was reported
        self._short = False  # the last proposal was refused for want of a quorum

    # ---------------------------------------------------------------- inputs
    def heard(self, sender: int, time: float, vouch: Vouch | None, spec: Key | None,
              effective: Key | None) -> None:
        """A peer's state; only its latest (by the sender's time) counts."""
        peer = self._peers.get(sender)
        if peer is not None and peer.time >= time:
            return
        doing = vouch.doing if vouch is not None else None
        mine = vouch.heard.get(self.robot_id) if vouch is not None else None
        self._peers[sender] = _Peer(time, doing, effective or _NEVER, spec, mine)
        self._owed = self._owed or doing is not None

    def voted(self, key: Key, roster: Sequence[int]) -> None:
        """This robot reported in epoch ``key``: it now vouches for nobody outside
        ``roster`` until that robot's effective epoch is a later one."""
        members = frozenset(roster)
        self._votes.append((key, members))
        for robot in self._floors.keys() - members:
            self._floors[robot] = key

    def arrive(self, task: str, now: float) -> None:
        if self.doing != task:
            self.doing, self.arrived = task, now

    def leave(self) -> None:
        self.doing, self.arrived, self._told = None, math.inf, False

    def did(self) -> None:
        """The task waited at is done: tell the peers at the next round."""
        self.leave()
        self._owed = True

    def sent(self) -> None:
        self._owed = False

    # --------------------------------------------------------------- answers
    @property
    def owed(self) -> bool:
        return self._owed

    def may_propose(self, alive: Iterable[int]) -> bool:
        return len(set(alive)) >= self.quorum

    def short(self, alive: Iterable[int]) -> bool:
        """True once when a robot that wants an epoch first lacks a quorum (to say so)."""
        was, self._short = self._short, not self.may_propose(alive)
        return self._short and not was

    def overdue(self, now: float, after: float) -> bool:
        """True once per task when it has waited for a quorum longer than ``after``."""
        if self.doing is None or self._told or now - self.arrived < after:
            return False
        self._told = True
        return True

    def may_adopt(self, roster: Sequence[int]) -> bool:
        return len(set(roster)) >= self.quorum

    def vouchers(self, spec: Key | None) -> int:
        """Robots (itself included) vouching, in epoch ``spec``, for a state it sent since
        it reached the task it waits at."""
        return 1 + sum(1 for peer in self._peers.values()
                       if peer.spec == spec and peer.vouched_me is not None
                       and peer.vouched_me >= self.arrived)

    def may_do(self, spec: Key | None) -> bool:
        return self.doing is not None and self.vouchers(spec) >= self.quorum

    def vouch(self) -> Vouch:
        heard = {robot: peer.time for robot, peer in self._peers.items()
                 if self._fresh(robot, peer.effective)}
        return Vouch(self.doing, MappingProxyType(heard))

    def seen(self, roster: Sequence[int]) -> Mapping[int, Seen]:
        """For a start report: the latest state heard from each robot outside ``roster``."""
        members = set(roster)
        return MappingProxyType({robot: Seen(peer.time, peer.doing)
                                 for robot, peer in self._peers.items()
                                 if robot not in members})

    def voids(self, roster: Sequence[int]) -> tuple[int, ...]:
        """For a start report: members this robot voted out whose last state it heard shows
        no epoch since; their kept tasks are void (they may have been given away)."""
        peers = self._peers
        return tuple(robot for robot in sorted(roster) if robot != self.robot_id
                     and not self._fresh(robot, peers[robot].effective if robot in peers
                                         else _NEVER))

    def _fresh(self, robot: int, effective: Key) -> bool:
        """Never voted out, or in effect in a later epoch than the last vote without it."""
        floor = self._floor(robot)
        return floor == _NEVER or effective > floor

    def _floor(self, robot: int) -> Key:
        floor = self._floors.get(robot)
        if floor is None:  # first asked: the latest vote without it, once
            floor = next((key for key, members in reversed(self._votes)
                          if robot not in members), _NEVER)
            self._floors[robot] = floor
        return floor


class Report(Protocol):
    """What :func:`settle` reads of a start report (``robot.StartReport``)."""

    @property
    def robot(self) -> int: ...

    @property
    def seen(self) -> Mapping[int, Seen]: ...

    @property
    def voids(self) -> tuple[int, ...]: ...


def settle(roster: Sequence[int], reports: Iterable[Report]) -> tuple[dict[str, int],
                                                                       set[int]]:
    """What an epoch's start reports leave out of it: the tasks in doubt (:func:`in_doubt`)
    and the members whose kept tasks are void (voted out by a reporter and not back since)."""
    reports = list(reports)
    voided = {robot for report in reports for robot in report.voids}
    return in_doubt(roster, (report.seen for report in reports)), voided


def in_doubt(roster: Sequence[int], seen: Iterable[Mapping[int, Seen]]) -> dict[str, int]:
    """Task -> robot, for the robots outside ``roster`` whose freshest state in any report
    shows them at a task waiting for a quorum: they may have done it, so nobody else may."""
    members = set(roster)
    freshest: dict[int, Seen] = {}
    for report in seen:
        for robot, state in report.items():
            if robot not in members and (robot not in freshest
                                         or state.time > freshest[robot].time):
                freshest[robot] = state
    return {state.doing: robot for robot, state in sorted(freshest.items())
            if state.doing is not None}


def waiting_line(event: Mapping[str, object]) -> str:
    """A ``waiting`` event as one log line saying why."""
    reason = event.get("reason")
    if reason == "quorum":
        return (f"at task {event['task']}, waiting for a quorum to vouch for it "
                f"({event['vouchers']} of {event['needed']}): a partition, or peers not heard")
    if reason == "no_quorum":
        return (f"hears {event['heard']} robots, fewer than the quorum of {event['needed']}: "
                "takes no new task until the partition heals")
    return (f"task {event['task']} in doubt: robot {event['robot']}, outside the roster, was "
            "last seen at it; it waits until that robot is heard again")
