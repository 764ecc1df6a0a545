"""One robot's online allocation logic: messages in, messages and a route out, nothing else.

:class:`OnlineRobot` owns no clock, no socket and no motion. Whoever drives it (the
in-process online simulator here, the ROS robot node in fleet mode) feeds it what happened:
``task_released`` / ``task_cancelled`` (an operator, a feeder), ``pose`` (localisation or the
simulated body), ``receive`` (neighbours' :class:`RobotState`) and calls ``tick`` once per
communication round for the state to broadcast. It answers with ``route()`` / ``goal()``
and a list of events (``drain_events``). The allocation inside an epoch is an ordinary
:class:`~gaca_ros.core.interface.Allocator` from ``core.algorithms``.

Agreement on an epoch, in short (``docs/online.md`` has the full rules):

More (design notes, measurements): docs/modules.md, ``gaca_ros.core.online.robot``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import partial
from types import MappingProxyType
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from gaca_ros.core.interface import UNASSIGNED, AgentState, Allocator, AllocatorFactory
from gaca_ros.core.online import delivery
from gaca_ros.core.online.epoch import (EpochKey, StartReport, epoch_allocator, epoch_world,
                                        incumbent, left_out)
from gaca_ros.core.online.scenario import Point, Profile, Task
from gaca_ros.core.refine import refine_route
from gaca_ros.core.world import OBJECTIVES, World

#: Every event an online robot emits (``drain_events``); ``fleet_event.v1`` lists the same.
EVENT_KINDS = ("done", "started", "assigned", "epoch", "robot_lost", "silent", "unassignable",
               "waiting")
#: What a robot does with work (``set_mode``): ``active`` takes new work; ``paused`` holds
#: still and keeps its route for later, taking nothing new; ``draining`` takes nothing new.
MODES = ("active", "paused", "draining")
#: What a draining robot gives back: ``reassign`` everything, ``finish`` all but the task
#: in progress (which it finishes).
DRAIN_POLICIES = ("reassign", "finish")


@dataclass(frozen=True)
class OnlineSettings:
    """Timing and policy of the online layer (seconds of simulated or ROS time).

    ``round_time``: one communication round; an epoch of k rounds takes k x round_time.
    ``dropout``: silence after which a robot is lost and its tasks released.
    ``heartbeat``: longest gap between two states of a robot that has nothing to say.
    ``discovery_rounds``: rounds a robot listens after starting before it may propose.
    ``tolerance``: a task is done when the robot's pose is this close to it.
    ``reallocate``: False keeps every route and allocates only tasks nobody holds.
    ``refine``: each robot reorders its own allocated tasks (2-opt, or-opt from its epoch
    start, ``core.refine``) when an epoch takes effect; ownership does not change, so the
    fleet needs no further agreement.
    ``objective``: what epochs minimise (``core.world.OBJECTIVES``); the whole fleet's.
    ``delivery``: ``at_least_once`` (no task waits on a silent robot; a partition may have a
    task done twice) or ``at_most_once`` (never twice; a task may wait for a partition to
    heal), with ``fleet_size`` the robots of the fleet, whose majority is the quorum
    (``core.online.delivery``, docs/delivery.md; 0: ``run_online`` counts the scenario's).
    """

    round_time: float = 0.05
    dropout: float = 2.0
    heartbeat: float = 0.5
    discovery_rounds: int = 2
    tolerance: float = 1e-6
    reallocate: bool = True
    refine: bool = True
    objective: str = "distance"
    delivery: str = "at_least_once"
    fleet_size: int = 0

    def __post_init__(self) -> None:
        if self.delivery not in delivery.DELIVERIES:
            raise ValueError(f"delivery must be one of {delivery.DELIVERIES}, got "
                             f"{self.delivery!r}")
        if not (isinstance(self.fleet_size, int) and self.fleet_size >= 0):
            raise ValueError(f"fleet_size must be a non-negative integer, got "
                             f"{self.fleet_size!r}")
        for name in ("round_time", "dropout", "heartbeat"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if self.heartbeat >= self.dropout:
            raise ValueError("heartbeat must be shorter than dropout, or live robots are lost")
        if self.discovery_rounds < 0:
            raise ValueError("discovery_rounds must not be negative")
        if not self.tolerance >= 0:
            raise ValueError("tolerance must not be negative")
        if self.objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {', '.join(OBJECTIVES)}, "
                             f"got {self.objective!r}")


@dataclass(frozen=True)
class EpochSpec:
    """What an epoch allocates: its open tasks and its roster, both sorted."""

    number: int
    proposer: int
    tasks: tuple[str, ...]
    roster: tuple[int, ...]

    @property
    def key(self) -> EpochKey:
        return (self.number, self.proposer)


#: Builds an epoch's world from (epoch key, start reports, free tasks, objective); lets an
#: in-process fleet share one world (its distance tables and memos) between robots, as
#: ``simulate`` does.
WorldFactory = Callable[[EpochKey, Sequence[StartReport], Sequence[Task], str], World]
#: Runs one of an epoch's long computations (``work()``: building its world and allocator,
#: an allocator step, a route's refinement) begun at ``now``; answers its value and the
#: time after it. In process that is ``now`` (:func:`compute_now`); a driver whose clock
#: runs on while it computes keeps the robot heard meanwhile (``announce`` from another
#: thread, ``gaca_ros.ros.nodes.pulse``) and says the later time, so what the robot sends
#: next is not older than what it sent meanwhile.
Compute = Callable[[Callable[[], Any], float], tuple[Any, float]]


def compute_now(work: Callable[[], Any], now: float) -> tuple[Any, float]:
    """:data:`Compute` of a driver whose clock stands still while it computes."""
    return work(), now


@dataclass(frozen=True, eq=False)
class Knowledge:
    """An immutable snapshot of what a robot knows; ``version`` grows with every change.

    ``tasks`` holds the open tasks only: a done or cancelled one is never driven to again,
    so its id in ``done`` or ``cancelled`` is all a peer needs, and a state of a long shift
    does not carry the position of every task ever announced.
    """

    version: int
    tasks: Mapping[str, Task]  # open tasks (neither done nor cancelled)
    done: Mapping[str, int]  # task -> robot that did it
    cancelled: frozenset[str]


@dataclass(frozen=True, eq=False)
class RobotState:
    """What a robot broadcasts in one round (the online layer's only message)."""

    sender: int
    time: float
    position: Point
    route: tuple[str, ...]
    knowledge: Knowledge
    epoch: EpochSpec | None
    effective: EpochKey | None  # the epoch whose routes the sender drives
    reports: Mapping[int, StartReport] = field(default_factory=dict)
    alloc: AgentState | None = None
    vouch: delivery.Vouch | None = None  # at most once only
    mode: str = "active"  # one of MODES: whether the sender takes new work
    capabilities: frozenset[str] = frozenset()  # the sender's, for operators (gaca robots)


class OnlineRobot:
    """One robot's online allocation state machine (see the module docstring)."""

    def __init__(self, robot_id: int, position: Point, *, algorithm: str = "gaca",
                 options: Mapping[str, Any] | None = None,
                 settings: OnlineSettings | None = None,
                 world_factory: WorldFactory = epoch_world,
                 allocator_factory: AllocatorFactory | None = None,
                 profile: Profile = Profile(), compute: Compute = compute_now) -> None:
        self.robot_id = robot_id
        self.profile = profile
        self.position: Point = (float(position[0]), float(position[1]))
        self.algorithm = algorithm
        self.options = dict(options or {})
        # an epoch's allocator: ``algorithm`` of core.algorithms unless another is given
        # (the central re-planning baselines of ``gaca_ros.lab.online_central``)
        self._allocator_factory = allocator_factory
        self.settings = settings or OnlineSettings()
        self._world_factory = world_factory
        self._compute = compute
        self._tasks: dict[str, Task] = {}
        self._done: dict[str, int] = {}
        self._cancelled: set[str] = set()
        self._version = 0
        self._snapshot: Knowledge | None = None
        self._merged: dict[int, int] = {}  # sender -> knowledge version merged
        self._heard: dict[int, float] = {}
        #: (start, end) of its latest computation that took time (a driver's Compute): it
        #: read no state meanwhile, so that time does not count as its peers' silence
        self._deaf: tuple[float, float] | None = None
        self._lost: set[int] = set()
        self.spec: EpochSpec | None = None
        self.phase = "idle"  # idle | gather | alloc | outside
        self.effective: EpochKey | None = None
        self._route: list[str] = []
        self._held: set[str] = set()  # route at adoption: a task already ours is not news
        self._reports: dict[int, StartReport] = {}
        self._allocator: Allocator | None = None
        self._allocator_world: World | None = None
        self._epoch_ids: list[str] = []
        self._early: list[AgentState] = []
        self._sent_done = False
        self._epoch_since = 0.0
        self._iterations = 0
        self._cpu = 0.0
        self._rounds = 0
        self._ticked = False  # an allocator step awaits this round's states
        self._last_tick = -math.inf
        self._last_sent = -math.inf
        self._rejoin = False  # silent past the dropout: propose an epoch with itself back in
        self._arrival: tuple[str, float] | None = None  # (head, when the robot got there)
        self._unassignable: dict[str, str] = {}  # this epoch's tasks nobody can do: why
        self._reported: dict[str, str] = {}  # unassignable reasons already emitted
        self._leftover: frozenset[str] = frozenset()  # left out by the last epoch
        self._freed = False  # a task done since the last epoch (room for the leftover)
        self._events: list[dict[str, Any]] = []
        self._kept: tuple[str, ...] = ()  # what this robot keeps in the epoch allocating
        self._ledger = (delivery.Ledger(robot_id, self.settings.fleet_size)
                        if self.settings.delivery == "at_most_once" else None)
        self.mode = "active"  # one of MODES
        self._policy = "reassign"  # what a draining robot gives back (DRAIN_POLICIES)
        self._pinned: dict[str, None] = {}  # tasks pinned to this robot, in order learnt
        self._peers: dict[int, RobotState] = {}  # the latest state of each peer

    # ---------------------------------------------------------------- inputs
    def task_released(self, task: Task, now: float) -> None:
        """An operator or feeder announces a task (duplicates and re-announcements are fine)."""
        if task.id not in self._tasks:
            self._tasks[task.id] = task
            self._changed()
            self._take_pinned([task], now)

    def task_cancelled(self, task_id: str, now: float) -> None:
        """A task nobody should do any more; taken off this robot's route at once."""
        if task_id not in self._cancelled:
            self._cancelled.add(task_id)
            self._changed()
            self._prune_route(now)

    def set_mode(self, mode: str, now: float, policy: str = "reassign") -> None:
        """An operator's word on this robot: ``paused`` (hold still, keep the route for
        later), ``draining`` (take no new work; ``policy`` says what goes back to the fleet,
        see :data:`DRAIN_POLICIES`) or ``active`` again. The fleet learns it from the next
        state: an epoch whose roster holds a robot that takes no work is superseded by one
        without it (``tick``), and what the robot still holds stays out of every epoch, so
        each task is done once. Tasks pinned to the robot stay its own."""
        if mode not in MODES:
            raise ValueError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
        if policy not in DRAIN_POLICIES:
            raise ValueError(f"policy must be one of {', '.join(DRAIN_POLICIES)}, "
                             f"got {policy!r}")
        if mode == self.mode and policy == self._policy:
            return
        self.mode, self._policy = mode, policy
        self._set_route(self._hold(self._route), now)

    def _hold(self, route: list[str]) -> list[str]:
        """What of ``route`` this robot keeps in its mode: all of it (active, paused: for
        later), the task in progress (draining, ``finish``) or nothing (``reassign``)."""
        if self.mode != "draining":
            return list(route)
        return list(route[:1]) if self._policy == "finish" else []

    def pose(self, position: Point, now: float) -> None:
        """Where the robot is; at the head of the route (within tolerance) it works on it
        (after its window opens, for its duration) and it is done at the finish."""
        self._wake(now)
        self.position = (float(position[0]), float(position[1]))
        while self._route:
            head = self._route[0]
            goal = self._tasks[head].position
            reached = math.dist(goal, self.position) <= self.settings.tolerance
            if not (reached or self.holding == head):
                self._arrival = None
                return
            if self._arrival is None or self._arrival[0] != head:
                self._arrival = (head, now)
            # at most once: a task reached stays reached while its quorum is awaited
            if self._unvouched(head, now):
                return
            if self._tasks[head].finish(self._arrival[1]) > now:
                return  # working (or waiting for the window)
            self._arrival = None
            self._done[head] = self.robot_id
            self._freed = True
            self._changed()
            self._emit("done", now, task=head, robot=self.robot_id,
                       position=list(self.position))
            self._set_route(self._route[1:], now)

    def tick(self, now: float) -> RobotState:
        """One round's own work (proposals, the allocator's local step); the state to send."""
        self._wake(now)
        self._rounds += 1
        alive = self._alive(now)
        if self._rounds > self.settings.discovery_rounds:
            stalled = self.spec is not None and self.phase != "idle" \
                and not set(self.spec.roster) <= alive
            # an epoch that counts on this robot, which takes no new work: supersede it
            leaving = self.mode != "active" and self.phase in ("gather", "alloc")
            available = self._available(alive)  # the roster of an epoch proposed now
            if (stalled or leaving or (self.phase == "idle" and self._needs_epoch(alive))) \
                    and available and self._quorate(available, now):
                self._propose(alive, now)
        if self._ledger is not None and self._ledger.overdue(now, self.settings.heartbeat):
            self._emit("waiting", now, task=self._ledger.doing, robot=self.robot_id,
                       reason="quorum", vouchers=self._ledger.vouchers(self._key()),
                       needed=self._ledger.quorum)
        alloc = None
        self._last_tick = now
        if self.phase == "alloc" and self._allocator is not None:
            alloc, now = self._work(partial(_step, self._allocator), now)
            self._iterations += 1
            self._sent_done = alloc.done
            self._ticked = True
        return self._state(now, alloc)

    def announce(self, now: float) -> RobotState:
        """A state sent between rounds, on news (a task done): knowledge and epoch only, no
        allocator step, so it does not make an epoch cheaper than its rounds."""
        return self._state(now, None)

    def receive(self, states: Sequence[RobotState], now: float) -> None:
        """Consume the states heard this round (own state ignored)."""
        self._wake(now)
        states = [s for s in states if s.sender != self.robot_id]
        heard = self._heard
        for state in states:
            if heard.get(state.sender, -math.inf) < state.time:
                heard[state.sender] = state.time
                self._peers[state.sender] = state
            self._lost.discard(state.sender)
            self._merge(state.sender, state.knowledge, now)
            epoch = state.epoch
            if self._ledger is not None:
                self._ledger.heard(state.sender, state.time, state.vouch,
                                   None if epoch is None else epoch.key, state.effective)
            if epoch is not None and epoch is not self.spec and (
                    self.spec is None or epoch.key > self.spec.key) and (
                    self._ledger is None or self._ledger.may_adopt(epoch.roster)):
                self._adopt(epoch, now)
        self._prune_route(now)
        if self._ledger is not None and self._ledger.doing is not None:
            self.pose(self.position, now)  # vouchers heard: the task waited at may be done
        if self.spec is None:
            return
        key = self.spec.key
        ours = [s for s in states if s.epoch is self.spec
                or (s.epoch is not None and s.epoch.key == key)]
        if self.phase == "outside":
            if any(s.effective == key for s in ours):
                self.phase = "idle"
            return
        if self.phase == "idle":
            return
        if self.phase == "gather":
            for state in ours:
                if len(self._reports) == len(self.spec.roster):
                    break
                for robot, report in state.reports.items():
                    self._reports.setdefault(robot, report)
        if self.phase == "gather" or not self._ticked:
            # allocator states wait for this robot's own round (an allocator hears once
            # per round, after its local step)
            self._early += [s.alloc for s in ours if s.alloc is not None]
            if self.phase == "gather" and set(self.spec.roster) <= set(self._reports):
                self._start_allocation(now)
            return
        self._ticked = False
        self._allocate_round(ours, now)

    # --------------------------------------------------------------- outputs
    def route(self) -> list[str]:
        """The tasks this robot will visit, in order (the head is the one in progress)."""
        return list(self._route)

    def goal(self) -> Point | None:
        """The position of the task in progress, or None when idle or paused."""
        route = self.driving()
        return self._tasks[route[0]].position if route else None

    def driving(self) -> list[str]:
        """The route the robot drives now: its route; while it waits at its head for a
        quorum (at most once), that task alone, so that a driver following the route holds
        there rather than pass tasks the robot must come back to (it reaches a task only
        from a pose at it; fleet_sim's bodies: ``ros.protocol.motion.holds``); nothing
        while paused."""
        if self.mode == "paused":
            return []
        return self._route[:1] if self.holding is not None else list(self._route)

    def work_finish(self) -> float | None:
        """When the task at hand is finished, once the robot is at it (else None)."""
        if self._arrival is None or not self._route or self._arrival[0] != self._route[0]:
            return None
        return self._tasks[self._route[0]].finish(self._arrival[1])

    def expected_finishes(self, now: float) -> dict[str, float]:
        """When each task of the route should be finished, driving on from the pose now
        at this robot's speed (what ``/fleet/task_status`` announces)."""
        out: dict[str, float] = {}
        clock, here = now, self.position
        for k, task_id in enumerate(self._route):
            task = self._tasks[task_id]
            finish = self.work_finish() if k == 0 else None
            if finish is None:
                finish = task.finish(clock + math.dist(here, task.position) / self.profile.speed)
            out[task_id] = clock = finish
            here = task.position
        return out

    def unassignable(self) -> dict[str, str]:
        """Tasks of the current epoch no roster member can do, with the reason (none while
        an epoch is being agreed or allocated)."""
        return dict(self._unassignable) if self.phase == "idle" else {}

    def task(self, task_id: str) -> Task:
        return self._tasks[task_id]

    def peers(self, now: float) -> tuple[int, ...]:
        """The robots it counts alive at ``now``, itself included (no loss is announced
        here): what its status shows, so a start-up can wait until robots hear each other."""
        return tuple(sorted(self._alive(now, announce=False)))

    @property
    def holding(self) -> str | None:
        """At most once: the task this robot has reached and waits at until a quorum of
        the fleet vouches for it (None: not waiting)."""
        return None if self._ledger is None else self._ledger.doing

    @property
    def rounds(self) -> int:
        """Rounds this robot has ticked since it started (its public status)."""
        return self._rounds

    def drain_events(self) -> list[dict[str, Any]]:
        """Events since the last call (kinds: :data:`EVENT_KINDS`)."""
        out, self._events = self._events, []
        return out

    def next_wakeup(self, now: float) -> float:
        """When this robot needs its next round: the next tick of the round clock (rounds
        fall on multiples of ``round_time``) while it has work, else at its heartbeat or
        the first dropout expiry."""
        busy = self.phase != "idle" or self._rounds <= self.settings.discovery_rounds \
            or (self._ledger is not None and (self._ledger.owed or self.holding is not None))
        alive = self._alive(now, announce=False)
        if busy or (self._needs_epoch(alive) and (self._ledger is None
                                                  or self._ledger.may_propose(alive))):
            return self._next_round(now)
        due = self._last_sent + self.settings.heartbeat
        expiries = [t + self.settings.dropout + self._deaf_since(t)
                    for r, t in self._heard.items()
                    if r not in self._lost]
        return self._next_round(max(now, min([due, *expiries])))

    def _next_round(self, not_before: float) -> float:
        period = self.settings.round_time
        k = math.ceil(not_before / period - 1e-9)
        if k * period <= self._last_tick + 1e-12:
            k = math.floor(self._last_tick / period + 1e-9) + 1  # one round per clock tick
        return k * period

    # ------------------------------------------------------------- internals
    def _state(self, now: float, alloc: AgentState | None) -> RobotState:
        self._last_sent = now
        in_epoch = self.phase in ("gather", "alloc")
        vouch = None
        if self._ledger is not None:
            vouch = self._ledger.vouch()
            self._ledger.sent()
        return RobotState(self.robot_id, now, self.position, tuple(self._route),
                          self._knowledge(), self.spec, self.effective,
                          MappingProxyType(dict(self._reports)) if in_epoch else {}, alloc,
                          vouch, self.mode, self.profile.capabilities)

    def _wake(self, now: float) -> None:
        """Give everything up after a silence of its own longer than the dropout.

        A robot whose computer hung or whose process was stopped has been dropped by its peers
        meanwhile, and its tasks (the committed one too) handed to others. Driving on would
        visit them twice, so it drops its route, listens for ``discovery_rounds`` as a
        newcomer does, and then proposes an epoch with itself back in (even if its peers
        never noticed the silence, so that the tasks it gave up are allocated again).
        """
        silent = now - self._last_sent  # infinite before its first state: no silence
        if not silent >= self.settings.dropout or math.isinf(silent) or self.spec is None \
                or set(self.spec.roster) <= {self.robot_id}:
            return
        self._last_sent = now  # once per silence
        self._emit("silent", now, robot=self.robot_id, seconds=round(silent, 9))
        if self.phase in ("gather", "alloc"):
            self._allocator = None
            self._allocator_world = None
            self._early = []
        self.phase = "idle"
        self._held = set()
        self._set_route([], now)
        self._rounds = 0
        self._rejoin = True
        # it was the one away: the peers it heard before get a fresh dropout window rather
        # than being declared lost for a silence that was its own
        self._heard = {robot: now for robot in self._heard if robot not in self._lost}

    def _key(self) -> EpochKey | None:
        return None if self.spec is None else self.spec.key

    def _unvouched(self, head: str, now: float) -> bool:
        """At most once: reached ``head``, but a quorum has not yet vouched for a state
        sent since; waits there (True). The task is done once the quorum is in."""
        ledger = self._ledger
        if ledger is None:
            return False
        ledger.arrive(head, now)
        if self.phase == "outside" or not ledger.may_do(self._key()):
            return True
        ledger.did()
        return False

    def _quorate(self, alive: set[int], now: float) -> bool:
        """At most once: only a quorum of the fleet may propose (and so allocate)."""
        ledger = self._ledger
        if ledger is None:
            return True
        if ledger.short(alive):  # said once per shortage
            self._emit("waiting", now, robot=self.robot_id, reason="no_quorum",
                       heard=len(alive), needed=ledger.quorum)
        return ledger.may_propose(alive)

    def _emit(self, kind: str, now: float, **fields: Any) -> None:
        assert kind in EVENT_KINDS, kind
        self._events.append({"time": now, "event": kind, **fields})

    def _changed(self) -> None:
        self._version += 1
        self._snapshot = None

    def _knowledge(self) -> Knowledge:
        if self._snapshot is None:
            open_ids = self._open()
            open_tasks = {key: task for key, task in self._tasks.items() if key in open_ids}
            self._snapshot = Knowledge(self._version, MappingProxyType(open_tasks),
                                       MappingProxyType(dict(self._done)),
                                       frozenset(self._cancelled))
        return self._snapshot

    def _merge(self, sender: int, knowledge: Knowledge, now: float) -> None:
        if self._merged.get(sender) == knowledge.version:
            return  # knowledge only grows: an unchanged version has nothing new
        self._merged[sender] = knowledge.version
        fresh_tasks = knowledge.tasks.keys() - self._tasks.keys()
        fresh_done = knowledge.done.keys() - self._done.keys()
        self._tasks.update((key, knowledge.tasks[key]) for key in fresh_tasks)
        self._done.update((key, knowledge.done[key]) for key in fresh_done)
        self._freed = self._freed or bool(fresh_done)
        self._take_pinned([knowledge.tasks[key] for key in sorted(fresh_tasks)], now)
        grew = bool(fresh_tasks or fresh_done)
        if not knowledge.cancelled <= self._cancelled:
            self._cancelled |= knowledge.cancelled
            grew = True
        if grew:
            self._changed()

    def _alive(self, now: float, *, announce: bool = True) -> set[int]:
        alive = {self.robot_id}
        for robot, heard in self._heard.items():
            # a hair of slack: the wake-up at heard + dropout must find the robot lost
            if now - heard - self._deaf_since(heard) < self.settings.dropout - 1e-9:
                alive.add(robot)
            elif announce and robot not in self._lost:
                self._lost.add(robot)
                self._emit("robot_lost", now, robot=robot, by=self.robot_id)
        return alive

    def _deaf_since(self, heard: float) -> float:
        """Time this robot spent computing since ``heard``, reading nothing (a peer's
        states waited unread): not the peer's silence. 0 in process."""
        if self._deaf is None:
            return 0.0
        start, end = self._deaf
        return max(0.0, end - max(heard, start))

    def _open(self) -> set[str]:
        return set(self._tasks) - set(self._done) - self._cancelled

    def _mode_of(self, robot: int) -> str:
        if robot == self.robot_id:
            return self.mode
        peer = self._peers.get(robot)
        return "active" if peer is None else peer.mode

    def _available(self, alive: set[int]) -> set[int]:
        """The live robots that take new work: an epoch's roster."""
        return {robot for robot in alive if self._mode_of(robot) == "active"}

    def _allocatable(self, alive: set[int]) -> set[str]:
        """Open tasks an epoch allocates: not pinned to a robot, not held by a live robot
        that takes no new work (a paused one's route, a finishing one's task in progress;
        a lost robot's tasks do go back)."""
        held = {t for t in self._open() if self._tasks[t].robot is not None}
        for robot in alive - self._available(alive):
            held.update(self._route if robot == self.robot_id else self._peers[robot].route)
        return self._open() - held

    def _needs_epoch(self, alive: set[int]) -> bool:
        if self.phase != "idle":
            return False
        open_tasks = self._allocatable(alive)
        available = self._available(alive)
        if not open_tasks or not available:
            return False
        if self.spec is None or self._rejoin:
            return True
        if self._freed and not self._leftover.isdisjoint(open_tasks):
            return True  # a robot may have room now for what the last epoch left out
        return available != set(self.spec.roster) or not open_tasks <= set(self.spec.tasks)

    def _propose(self, alive: set[int], now: float) -> None:
        number = (self.spec.number if self.spec is not None else 0) + 1
        self._adopt(EpochSpec(number, self.robot_id, tuple(sorted(self._allocatable(alive))),
                              tuple(sorted(self._available(alive)))), now)

    def _adopt(self, spec: EpochSpec, now: float) -> None:
        self.spec = spec
        self._rejoin = self._rejoin and self.robot_id not in spec.roster
        self._reports = {}
        self._allocator = None
        self._early = []
        self._sent_done = False
        self._epoch_since = now
        self._iterations = 0
        self._cpu = 0.0
        self._freed = False
        if self.phase == "idle":  # a superseded epoch in progress had truncated the route
            self._held = set(self._route)
        if self.robot_id not in spec.roster:
            # dropped (or not yet in): whatever it held is someone else's now, except what a
            # robot that takes no new work still holds outside the epoch
            self.phase = "outside"
            self._set_route([t for t in self._route if self.mode != "active"
                             and t not in spec.tasks], now)
            return
        self.phase = "gather"
        kept = self._route[:1] if self.settings.reallocate else list(self._route)
        plan = tuple(self._route[len(kept):]) if self._shares_plan() else ()
        self._set_route(kept, now)
        start = self._tasks[kept[-1]].position if kept else self.position
        ready = self.expected_finishes(now)[kept[-1]] if kept else now
        gone = tuple(t for t in spec.tasks if t in self._done or t in self._cancelled)
        extra: dict[str, Any] = {}
        if self._ledger is not None:  # at most once: what it saw, then its vote
            extra = {"seen": self._ledger.seen(spec.roster),
                     "voids": self._ledger.voids(spec.roster)}
            self._ledger.voted(spec.key, spec.roster)
        self._reports[self.robot_id] = StartReport(self.robot_id, start, tuple(kept), gone,
                                                   ready=ready, profile=self.profile,
                                                   plan=plan, **extra)

    def _shares_plan(self) -> bool:
        """Whether its start report carries its plan: in a heterogeneous fleet only (a paper
        fleet's messages stay as they were)."""
        return (self.settings.objective != "distance" or self.profile != Profile(
            self.profile.speed) or not all(self._tasks[t].plain for t in self._route))

    def _start_allocation(self, now: float) -> None:
        assert self.spec is not None
        reports = [self._reports[r] for r in self.spec.roster]
        doubt, voided = delivery.settle(self.spec.roster, reports) \
            if self._ledger is not None else ({}, set())
        self._kept = () if self.robot_id in voided else self._reports[self.robot_id].kept
        if self.robot_id in voided:  # voted out meanwhile: what it kept may be someone's
            self._set_route([], now)
        for task, holder in doubt.items():
            self._emit("waiting", now, task=task, robot=holder, reason="in_doubt",
                       epoch=self.spec.number)
        taken = {t for rep in reports if rep.robot not in voided for t in rep.kept}
        taken |= {t for rep in reports for t in rep.done} | doubt.keys()
        self._epoch_ids = [t for t in self.spec.tasks if t not in taken]
        if not self._epoch_ids:
            self._take_effect([], now)
            return
        spec, ids = self.spec, self._epoch_ids

        def build() -> tuple[World, Allocator, dict[int, str]]:
            world = self._world_factory(spec.key, reports, [self._tasks[t] for t in ids],
                                        self.settings.objective)
            allocator = epoch_allocator(self.algorithm, world, spec.roster.index(
                self.robot_id), self.options, self._allocator_factory, incumbent(reports, ids))
            return world, allocator, {} if world.homogeneous else left_out(world)

        (world, self._allocator, excluded), now = self._work(build, now)
        self._allocator_world = world
        if not world.homogeneous:
            self._left_out(excluded, now)
        self.phase = "alloc"

    def _left_out(self, excluded: dict[int, str], now: float) -> None:
        """Note the epoch's tasks no roster member can do (``excluded``: ``left_out`` of its
        world); the roster's first member reports each (again only when its reason
        changes)."""
        self._unassignable = {self._epoch_ids[j]: reason for j, reason in excluded.items()}
        assert self.spec is not None
        if self.robot_id != self.spec.roster[0]:
            return
        self._reported = {t: r for t, r in self._reported.items() if t in self._unassignable}
        for task, reason in self._unassignable.items():
            if self._reported.get(task) != reason:
                self._reported[task] = reason
                self._emit("unassignable", now, task=task, reason=reason,
                           epoch=self.spec.number)

    def _allocate_round(self, ours: Sequence[RobotState], now: float) -> None:
        assert self.spec is not None and self._allocator is not None
        heard = self._early + [s.alloc for s in ours if s.alloc is not None]
        self._early = []
        _, now = self._work(partial(self._allocator.incoming_states, heard), now)
        finished = {s.sender for s in ours if s.effective == self.spec.key}
        finished |= {s.sender for s in ours if s.alloc is not None and s.alloc.done}
        if self._sent_done and set(self.spec.roster) - {self.robot_id} <= finished:
            route = self._allocator.route()
            if self.settings.refine and len(route) > 1:
                assert self._allocator_world is not None  # set while an epoch runs
                route, now = self._work(partial(refine_route, self._allocator_world,
                                                self.spec.roster.index(self.robot_id),
                                                route), now)
            self._take_effect([self._epoch_ids[k] for k in route], now)

    def _work(self, work: Callable[[], Any], now: float) -> tuple[Any, float]:
        """``work()`` through the driver's :data:`Compute`, its CPU counted in the epoch's."""
        started = time.process_time()
        try:
            value, after = self._compute(work, now)
        finally:
            self._cpu += time.process_time() - started
        if after > now:
            self._deaf = (now, after)
        return value, after

    def _take_effect(self, allocated: list[str], now: float) -> None:
        assert self.spec is not None
        world = self._allocator_world
        self._leftover = frozenset()
        if world is not None and not world.homogeneous and self._allocator is not None:
            owners = self._allocator.believed_owners()
            self._leftover = frozenset(
                t for t, owner in zip(self._epoch_ids, owners.tolist())
                if owner == UNASSIGNED and t not in self._unassignable)
        if world is None or world.homogeneous:
            self._unassignable = {}
        kept = list(self._kept)
        if self.mode != "active":  # told to take no new work while the epoch ran
            kept, allocated = self._hold(kept), []
        self._set_route([t for t in kept + allocated
                         if t not in self._done and t not in self._cancelled], now)
        for task in allocated:
            if task not in self._held:
                self._emit("assigned", now, task=task, robot=self.robot_id,
                           epoch=self.spec.number)
        self._emit("epoch", now, id=self.spec.number, proposer=self.spec.proposer,
                   tasks=list(self.spec.tasks), allocated=len(self._epoch_ids),
                   robots=list(self.spec.roster), iterations=self._iterations,
                   seconds=round(now - self._epoch_since, 9), cpu=self._cpu,
                   robot=self.robot_id)
        self.effective = self.spec.key
        self.phase = "idle"
        self._allocator = None
        self._allocator_world = None

    def _prune_route(self, now: float) -> None:
        kept = [t for t in self._route if t not in self._done and t not in self._cancelled]
        if kept != self._route:
            self._set_route(kept, now)

    def _take_pinned(self, tasks: Sequence[Task], now: float) -> None:
        """Tasks pinned to this robot go on its route as they are learnt (announced as
        assigned); a task pinned to another robot is that robot's."""
        fresh = [t.id for t in tasks if t.robot == self.robot_id and t.id not in self._pinned]
        if not fresh:
            return
        self._pinned.update(dict.fromkeys(fresh))
        self._set_route(self._route, now)
        for task in fresh:
            if task in self._route:
                self._emit("assigned", now, task=task, robot=self.robot_id, epoch=None)

    def _set_route(self, route: list[str], now: float) -> None:
        head = self._route[0] if self._route else None
        self._route = list(route)
        if self._pinned:  # pinned tasks stay on the route, after the allocated ones
            held = set(self._route)
            self._route += [t for t in self._pinned if t not in held and t not in self._done
                            and t not in self._cancelled]
        if self._ledger is not None and self._ledger.doing not in self._route[:1]:
            self._ledger.leave()
        if self._route and self._route[0] != head:
            self._emit("started", now, task=self._route[0], robot=self.robot_id)


def _step(allocator: Allocator) -> AgentState:
    """One allocator round: its local step, then the state it sends."""
    allocator.local_step()
    return allocator.outgoing_state()


def route_length(start: Point, positions: Sequence[Point]) -> float:
    """Length of the open path from ``start`` through ``positions`` in order."""
    points = np.asarray([start, *positions], dtype=float)
    return float(np.sqrt((np.diff(points, axis=0) ** 2).sum(axis=1)).sum())
