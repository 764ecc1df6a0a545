"""Event-driven online simulator: point robots driving their routes in continuous time.

The simulator owns time and motion only. What the fleet decides lives behind a small
:class:`Fleet` interface: :class:`RobotFleet` drives one :class:`OnlineRobot` per robot and
delivers their states round by round (the decentralised product, and re-allocation off),
:class:`GreedyFleet` is the central cheapest-insertion dispatcher. Between rounds nothing is
simulated but motion: the clock jumps to the next release, kill, join, arrival at a task
or the earliest time a robot needs a round. Rounds fall on the round clock (multiples of
``round_time``) while an epoch is in progress, otherwise at heartbeats and dropout
expiries; news between rounds (a release) waits for the next round, except a done task,
which its robot announces at once so that it survives the robot being killed right after.

About 480 lines because the decentralised fleet, the greedy dispatcher and the summary
figures must share one event clock and one definition of each figure, so that the product
and its baselines are measured the same way.
"""

from __future__ import annotations

import json
import math
import weakref
from collections import Counter
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Any, Mapping, Protocol

import numpy as np

from gaca_ros.core.interface import AgentState, AllocatorFactory
from gaca_ros.core.online.epoch import epoch_world, left_out
from gaca_ros.core.online.robot import (EpochKey, EpochSpec, Knowledge, OnlineRobot,
                                        OnlineSettings, RobotState, StartReport)
from gaca_ros.core.online.scenario import Point, Profile, Scenario, Task
from gaca_ros.core.schedule import greedy_routes
from gaca_ros.core.world import World, make_world, world_from_dict

#: Loop passes without the clock moving before a run is declared stuck.
_MAX_STALLS = 10_000
#: Event kinds in the order they are applied when they share a time.
_ORDER = {"robot_lost": 0, "robot_joined": 1, "released": 2}


class Fleet(Protocol):
    """What decides routes; the simulator tells it what happened and asks for goals."""

    messages: int
    bytes: int | None

    def add_robot(self, robot: int, position: Point, now: float,
                  profile: Profile = Profile()) -> None: ...

    def remove_robot(self, robot: int, now: float) -> None: ...

    def release(self, task: Task, now: float) -> None: ...

    def observe(self, robot: int, position: Point, now: float) -> None: ...

    def goal(self, robot: int) -> Point | None: ...

    def work_finish(self, robot: int) -> float | None:
        """When ``robot``'s task at hand is finished, once it is there (else None)."""

    def unassignable(self) -> set[str]:
        """Open tasks no live robot can do (reported as ``unassignable``)."""

    def round(self, now: float) -> None: ...

    def next_wakeup(self, now: float) -> float: ...

    def drain_events(self) -> list[dict[str, Any]]: ...


@dataclass
class Body:
    """A simulated robot: where it is, what it drove, whether it still runs."""

    robot: int
    position: Point
    alive: bool = True
    distance: float = 0.0
    speed: float = 1.0
    path: list[tuple[float, float, float]] = field(default_factory=list)  # (t, x, y)


@dataclass
class OnlineRun:
    """Everything one online run produced: the event log and the bodies' paths."""

    scenario: Scenario
    label: str
    events: list[dict[str, Any]]
    bodies: dict[int, Body]
    messages: int
    bytes: int | None
    end_time: float


# ------------------------------------------------------------------------- fleets
_KNOWLEDGE_BYTES: "weakref.WeakKeyDictionary[Knowledge, int]" = weakref.WeakKeyDictionary()


def _knowledge_bytes(knowledge: Knowledge) -> int:
    size = _KNOWLEDGE_BYTES.get(knowledge)
    if size is None:
        size = _KNOWLEDGE_BYTES[knowledge] = len(json.dumps({
            "version": knowledge.version,
            "tasks": [[t.id, *t.position, t.release] for t in knowledge.tasks.values()],
            "done": dict(knowledge.done), "cancelled": sorted(knowledge.cancelled)}))
    return size


def _alloc_bytes(state: AgentState) -> int:
    lists = {name: getattr(state, name).tolist() for name in ("z", "y", "s")}
    if state.o is not None:
        lists["o"] = state.o.tolist()
    return len(json.dumps({"step": state.step, "done": state.done, **lists,
                           "payload": state.payload}, default=float))


@lru_cache(maxsize=64)
def _spec_bytes(spec: EpochSpec | None) -> int:
    if spec is None:
        return 4
    return len(json.dumps([spec.number, spec.proposer, spec.tasks, spec.roster]))


def state_bytes(state: RobotState) -> int:
    """Size of a state as JSON on the wire (what a ROS string message would carry)."""
    head = {"sender": state.sender, "time": state.time, "position": state.position,
            "route": state.route, "effective": state.effective, "epoch": None,
            "reports": [[r.robot, r.start, r.kept, r.done] for r in state.reports.values()]}
    size = len(json.dumps(head)) + _spec_bytes(state.epoch) - 4
    size += _knowledge_bytes(state.knowledge)
    return size + (_alloc_bytes(state.alloc) if state.alloc is not None else 0)


class SharedWorlds:
    """Hands every robot of one in-process fleet the same world for the same epoch content,
    so distance tables and allocator memos are computed once, as in ``simulate``; a robot
    process over ROS builds its own from the same reports."""

    def __init__(self) -> None:
        self._worlds: dict[tuple[Any, ...], World] = {}

    def __call__(self, key: EpochKey, reports: Any, tasks: Any, objective: str) -> World:
        content = (key, tuple(reports), tuple(tasks), objective)
        world = self._worlds.get(content)
        if world is None:
            self._worlds.clear()  # an older epoch's world is never asked for again
            world = self._worlds[content] = epoch_world(key, reports, tasks, objective)
        return world


class RobotFleet:
    """The decentralised fleet: one :class:`OnlineRobot` each, every state heard by all."""

    def __init__(self, algorithm: str, settings: OnlineSettings,
                 options: Mapping[str, Any] | None = None,
                 allocator_factory: AllocatorFactory | None = None) -> None:
        self.algorithm = algorithm
        self.settings = settings
        self.options = dict(options or {})
        self.allocator_factory = allocator_factory
        self.robots: dict[int, OnlineRobot] = {}
        self.messages = 0
        self.bytes: int | None = 0
        self._worlds = SharedWorlds()
        self._events: list[dict[str, Any]] = []
        self._epochs: dict[int, dict[str, Any]] = {}
        self._lost: set[int] = set()

    def add_robot(self, robot: int, position: Point, now: float,
                  profile: Profile = Profile()) -> None:
        self.robots[robot] = OnlineRobot(robot, position, algorithm=self.algorithm,
                                         options=self.options, settings=self.settings,
                                         world_factory=self._worlds,
                                         allocator_factory=self.allocator_factory,
                                         profile=profile)

    def remove_robot(self, robot: int, now: float) -> None:
        self._collect(self.robots.pop(robot))

    def release(self, task: Task, now: float) -> None:
        for robot in self.robots.values():
            robot.task_released(task, now)

    def observe(self, robot: int, position: Point, now: float) -> None:
        online = self.robots[robot]
        before = len(online.route())
        online.pose(position, now)
        if len(online.route()) != before:  # a task done: told at once, between rounds
            self._deliver([online.announce(now)], now)

    def goal(self, robot: int) -> Point | None:
        return self.robots[robot].goal()

    def work_finish(self, robot: int) -> float | None:
        return self.robots[robot].work_finish()

    def unassignable(self) -> set[str]:
        """What every live robot's epoch found nobody can do."""
        sets = [set(r.unassignable()) for r in self.robots.values()]
        return set.intersection(*sets) if sets else set()

    def round(self, now: float) -> None:
        self._deliver([robot.tick(now) for robot in self.robots.values()], now)

    def _deliver(self, states: list[RobotState], now: float) -> None:
        for robot in self.robots.values():
            robot.receive(states, now)
        self.messages += len(states)
        assert self.bytes is not None
        self.bytes += sum(state_bytes(s) for s in states)

    def next_wakeup(self, now: float) -> float:
        return min((r.next_wakeup(now) for r in self.robots.values()), default=math.inf)

    def drain_events(self) -> list[dict[str, Any]]:
        for robot in self.robots.values():
            self._collect(robot)
        out, self._events = self._events, []
        return out

    def _collect(self, robot: OnlineRobot) -> None:
        """Robots report shared events each; the log keeps one (epochs sum their CPU)."""
        for event in robot.drain_events():
            kind = event["event"]
            if kind == "epoch":
                first = self._epochs.get(event["id"])
                if first is not None:
                    first["cpu"] += event["cpu"]
                    continue
                self._epochs[event["id"]] = event
                del event["robot"]
            elif kind == "robot_lost":
                if event["robot"] in self._lost:
                    continue
                self._lost.add(event["robot"])
                del event["by"]
            self._events.append(event)


class GreedyFleet:
    """The dispatcher baseline: a task, at its release, goes to the robot whose route grows
    least by inserting it (after the task in progress, which stays committed as in the
    product); nothing is re-assigned, except the tasks of a robot silent for the dropout
    timeout, which are inserted again one by one. No negotiation: dispatch is instant."""

    def __init__(self, settings: OnlineSettings) -> None:
        self.settings = settings
        self.messages = 0
        self.bytes: int | None = None
        self._tasks: dict[str, Task] = {}
        self._routes: dict[int, list[str]] = {}
        self._poses: dict[int, Point] = {}
        self._silent_since: dict[int, float] = {}
        self._events: list[dict[str, Any]] = []

    def add_robot(self, robot: int, position: Point, now: float,
                  profile: Profile = Profile()) -> None:
        self._routes[robot] = []
        self._poses[robot] = position

    def remove_robot(self, robot: int, now: float) -> None:
        self._silent_since[robot] = now

    def release(self, task: Task, now: float) -> None:
        self._tasks[task.id] = task
        self._insert(task.id, now)

    def observe(self, robot: int, position: Point, now: float) -> None:
        self._poses[robot] = position
        route = self._routes[robot]
        while route and math.dist(self._tasks[route[0]].position, position) \
                <= self.settings.tolerance:
            done = route.pop(0)
            self._events.append({"time": now, "event": "done", "task": done, "robot": robot,
                                 "position": list(position)})
            self._started(robot, now)

    def goal(self, robot: int) -> Point | None:
        route = self._routes[robot]
        return self._tasks[route[0]].position if route else None

    def work_finish(self, robot: int) -> float | None:
        return None  # instantaneous tasks: done on arrival

    def unassignable(self) -> set[str]:
        return set()

    def round(self, now: float) -> None:
        for robot, since in sorted(self._silent_since.items()):
            if now >= since + self.settings.dropout:  # the very sum next_wakeup returns
                del self._silent_since[robot]
                orphans = self._routes.pop(robot)
                self._events.append({"time": now, "event": "robot_lost", "robot": robot})
                for task in sorted(orphans, key=lambda t: (self._tasks[t].release, t)):
                    self._insert(task, now)

    def next_wakeup(self, now: float) -> float:
        return min((t + self.settings.dropout for t in self._silent_since.values()),
                   default=math.inf)

    def drain_events(self) -> list[dict[str, Any]]:
        out, self._events = self._events, []
        return out

    def _insert(self, task_id: str, now: float) -> None:
        target = self._tasks[task_id].position
        best: tuple[float, int, int] | None = None
        for robot in sorted(self._routes):
            points = [self._poses[robot], *(self._tasks[t].position for t in self._routes[robot])]
            # after the task in progress, which stays first; anywhere on an empty route
            for k in range(1 if len(points) > 1 else 0, len(points)):
                after = points[k + 1] if k + 1 < len(points) else None
                grow = math.dist(points[k], target)
                if after is not None:
                    grow += math.dist(target, after) - math.dist(points[k], after)
                if best is None or grow < best[0] - 1e-12:
                    best = (grow, robot, k)
        if best is None:
            return  # nobody to give it to; it stays undone (reported as lost)
        _, robot, k = best
        self._routes[robot].insert(k, task_id)
        self.messages += 1
        self._events.append({"time": now, "event": "assigned", "task": task_id,
                             "robot": robot, "epoch": None})
        if k == 0:
            self._started(robot, now)

    def _started(self, robot: int, now: float) -> None:
        route = self._routes[robot]
        if route:
            self._events.append({"time": now, "event": "started", "task": route[0],
                                 "robot": robot})


class ScheduledGreedyFleet(GreedyFleet):
    """The dispatcher baseline of a heterogeneous scenario: a task, at its release, goes to
    its cheapest feasible place by the scenario's objective in any robot's route after the
    task in progress (``core.schedule.greedy_routes`` over the robots' remaining routes,
    each from where and when it is free: ``core.online.epoch.epoch_world``). A robot works
    at a task for its duration after its window opens. A task nobody can take waits:
    reported ``unassignable`` when no live robot can do it at all, silently when the robots
    that could are full or busy; waiting tasks are tried again when a robot joins or
    finishes a task."""

    def __init__(self, settings: OnlineSettings, objective: str) -> None:
        super().__init__(settings)
        self.objective = objective
        self._profiles: dict[int, Profile] = {}
        self._arrival: dict[int, float] = {}
        self._waiting: dict[str, str | None] = {}  # task -> its unassignable reason, if any

    def add_robot(self, robot: int, position: Point, now: float,
                  profile: Profile = Profile()) -> None:
        super().add_robot(robot, position, now, profile)
        self._profiles[robot] = profile
        self._retry(now)

    def observe(self, robot: int, position: Point, now: float) -> None:
        self._poses[robot] = position
        route = self._routes[robot]
        while route:
            task = self._tasks[route[0]]
            if math.dist(task.position, position) > self.settings.tolerance:
                self._arrival.pop(robot, None)
                return
            if task.finish(self._arrival.setdefault(robot, now)) > now:
                return
            del self._arrival[robot]
            self._events.append({"time": now, "event": "done", "task": route.pop(0),
                                 "robot": robot, "position": list(position)})
            self._started(robot, now)
            self._retry(now)

    def work_finish(self, robot: int) -> float | None:
        route = self._routes.get(robot)
        if robot not in self._arrival or not route:
            return None
        return self._tasks[route[0]].finish(self._arrival[robot])

    def unassignable(self) -> set[str]:
        return {task for task, reason in self._waiting.items() if reason is not None}

    def _retry(self, now: float) -> None:
        for task in sorted(self._waiting, key=lambda t: (self._tasks[t].release, t)):
            self._insert(task, now)

    def _free(self, robot: int, now: float) -> tuple[Point, float]:
        """Where and when ``robot`` is free after its task in progress."""
        route = self._routes[robot]
        if not route:
            return self._poses[robot], now
        head = self._tasks[route[0]]
        finish = self.work_finish(robot)
        if finish is None:
            speed = self._profiles[robot].speed
            finish = head.finish(now + math.dist(self._poses[robot], head.position) / speed)
        return head.position, finish

    def _insert(self, task_id: str, now: float) -> None:
        robots = sorted(self._routes)
        reports = []
        for r in robots:
            start, ready = self._free(r, now)
            reports.append(StartReport(r, start, tuple(self._routes[r][:1]), (), ready,
                                       self._profiles[r]))
        ids = [t for r in robots for t in self._routes[r][1:]] + [task_id]
        new = len(ids) - 1
        world = epoch_world((0, 0), reports, [self._tasks[t] for t in ids], self.objective)
        tails, k = [], 0
        for r in robots:
            tails.append(list(range(k, k + len(self._routes[r][1:]))))
            k += len(tails[-1])
        placed = greedy_routes(world, tails, [new]) if robots else []
        for robot, route in zip(robots, placed):
            if new in route:
                self._waiting.pop(task_id, None)
                head = self._routes[robot][:1]
                self._routes[robot][:] = head + [ids[j] for j in route]
                self.messages += 1
                self._events.append({"time": now, "event": "assigned", "task": task_id,
                                     "robot": robot, "epoch": None})
                if not head:
                    self._started(robot, now)
                return
        reason = left_out(world).get(new) if robots else "no robot"
        if reason is not None and self._waiting.get(task_id) != reason:
            self._events.append({"time": now, "event": "unassignable", "task": task_id,
                                 "reason": reason, "epoch": None})
        self._waiting[task_id] = reason


# ---------------------------------------------------------------------- simulator
def _deadline(scenario: Scenario) -> float:
    """When a run that still has undone tasks is given up: long after any sane finish."""
    points = np.array([p for _, p in scenario.robots] + [t.position for t in scenario.tasks]
                      + [j.start for j in scenario.joins], dtype=float)
    span = float(np.ptp(points, axis=0).sum()) if len(points) else 0.0
    last = max([0.0, *(t.release for t in scenario.tasks), *(k.time for k in scenario.kills),
                *(j.time for j in scenario.joins), *(t.window[0] for t in scenario.tasks)])
    speed = min([scenario.speed, *(p.speed for p in scenario.profiles.values())])
    work = sum(t.duration for t in scenario.tasks)
    return last + 60.0 + 4.0 * (len(scenario.tasks) + 1) * span / speed + work


def simulate_online(scenario: Scenario, fleet: Fleet, *, label: str = "") -> OnlineRun:
    """Run ``scenario`` with ``fleet`` deciding routes; stops when every task is done (or
    nobody can do the rest: all robots gone, or the deadline passed)."""
    timeline: list[tuple[float, int, str, Any]] = []
    for k in scenario.kills:
        timeline.append((k.time, _ORDER["robot_lost"], "kill", k))
    for j in scenario.joins:
        timeline.append((j.time, _ORDER["robot_joined"], "join", j))
    for t in scenario.tasks:
        timeline.append((t.release, _ORDER["released"], "release", t))
    timeline.sort(key=lambda e: (e[0], e[1]))
    bodies: dict[int, Body] = {}
    events: list[dict[str, Any]] = []

    def add(robot: int, start: Point, now: float) -> None:
        profile = scenario.profile(robot)
        bodies[robot] = Body(robot, start, path=[(now, *start)], speed=profile.speed)
        fleet.add_robot(robot, start, now, profile)

    for robot, start in scenario.robots:
        add(robot, start, 0.0)
    open_tasks = {t.id for t in scenario.tasks}
    deadline = _deadline(scenario)
    now, i, wake, stalled = 0.0, 0, 0.0, 0
    while True:
        for body in bodies.values():
            if body.alive:
                fleet.observe(body.robot, body.position, now)
        while i < len(timeline) and timeline[i][0] <= now:
            _, _, kind, item = timeline[i]
            i += 1
            if kind == "kill":
                bodies[item.robot].alive = False
                fleet.remove_robot(item.robot, now)
                events.append({"time": now, "event": "killed", "robot": item.robot})
            elif kind == "join":
                add(item.robot, item.start, now)
                events.append({"time": now, "event": "robot_joined", "robot": item.robot,
                               "position": list(item.start)})
            else:
                fleet.release(item, now)
                events.append({"time": now, "event": "released", "task": item.id,
                               "position": list(item.position)})
        if now >= wake:
            fleet.round(now)
        fresh = fleet.drain_events()
        events += fresh
        open_tasks -= {e["task"] for e in fresh if e["event"] == "done"}
        nobody = not any(b.alive for b in bodies.values()) and not any(
            kind == "join" for _, _, kind, _ in timeline[i:])
        # what is left, nobody alive can do, and no event to come can change that
        stuck = i == len(timeline) and open_tasks <= fleet.unassignable()
        if (i == len(timeline) and not open_tasks) or nobody or stuck or now >= deadline:
            break
        upcoming = timeline[i][0] if i < len(timeline) else math.inf
        # an arrival is news (a done task) that must be told before anything else happens
        arrivals = [now + math.dist(b.position, goal) / b.speed
                    for b in bodies.values() if b.alive
                    and (goal := fleet.goal(b.robot)) is not None and goal != b.position]
        # and so is the end of a task's work
        finishes = [f for b in bodies.values() if b.alive
                    and (f := fleet.work_finish(b.robot)) is not None and f > now]
        wake = fleet.next_wakeup(now)
        later = min([upcoming, wake, deadline, *arrivals, *finishes])
        stalled = stalled + 1 if later <= now else 0
        if stalled > _MAX_STALLS:  # a bug, never a result: fail loudly instead of hanging
            raise RuntimeError(f"{scenario.name}: simulated time stuck at {now}")
        for body in bodies.values():
            if body.alive:
                _drive(body, fleet, now, later, body.speed)
        fresh = fleet.drain_events()
        events += fresh
        open_tasks -= {e["task"] for e in fresh if e["event"] == "done"}
        now = later
    order = {id(e): n for n, e in enumerate(events)}
    events.sort(key=lambda e: (e["time"], order[id(e)]))
    return OnlineRun(scenario, label, events, bodies, fleet.messages, fleet.bytes, now)


def _drive(body: Body, fleet: Fleet, start: float, end: float, speed: float) -> None:
    """Move ``body`` along its goals from ``start`` to ``end``, arriving at exact times."""
    now = start
    while now < end:
        goal = fleet.goal(body.robot)
        if goal is None:
            return
        gap = math.dist(body.position, goal)
        reach = now + gap / speed
        if reach > end:
            share = (end - now) * speed / gap
            body.position = (body.position[0] + share * (goal[0] - body.position[0]),
                             body.position[1] + share * (goal[1] - body.position[1]))
            body.distance += (end - now) * speed
            body.path.append((end, *body.position))
            return
        body.position = goal
        body.distance += gap
        body.path.append((reach, *goal))
        now = reach
        fleet.observe(body.robot, goal, now)
        if fleet.goal(body.robot) == goal:
            return  # holding at a task it may not leave yet (an epoch is deciding)


# ------------------------------------------------------------------------ summary
def _stats(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"mean": None, "median": None, "p95": None, "max": None}
    arr = np.asarray(values, dtype=float)
    return {"mean": round(float(arr.mean()), 6), "median": round(float(np.median(arr)), 6),
            "p95": round(float(np.percentile(arr, 95)), 6), "max": round(float(arr.max()), 6)}


def summarize(run: OnlineRun) -> dict[str, Any]:
    """The figures of one run (``summary.json`` holds one per method)."""
    tasks = run.scenario.task_by_id
    done = Counter(e["task"] for e in run.events if e["event"] == "done")
    first_done: dict[str, float] = {}
    for e in run.events:
        if e["event"] == "done":
            first_done.setdefault(e["task"], e["time"])
    owner: dict[str, int] = {}
    reassignments = 0
    for e in run.events:
        if e["event"] == "assigned":
            if e["task"] in owner and owner[e["task"]] != e["robot"]:
                reassignments += 1
            owner[e["task"]] = e["robot"]
    epochs = [e for e in run.events if e["event"] == "epoch"]
    iterations = [e["iterations"] for e in epochs]
    per_robot = {str(r): round(b.distance, 6) for r, b in sorted(run.bodies.items())}
    hetero = {} if run.scenario.homogeneous else _hetero_figures(run, first_done)
    return {
        "method": run.label,
        "tasks": len(tasks),
        "done": len(done),
        "duplicated": sum(1 for n in done.values() if n > 1),
        "lost": sorted(set(tasks) - set(done) - set(hetero.get("unassignable", ()))),
        **hetero,
        "distance": {"total": round(sum(b.distance for b in run.bodies.values()), 6),
                     "per_robot": per_robot},
        "makespan": round(max(first_done.values()), 6) if first_done else None,
        "wait": _stats([first_done[t] - tasks[t].release for t in first_done]),
        "epochs": len(epochs),
        "iterations_per_epoch": {
            "median": float(np.median(iterations)) if iterations else None,
            "max": max(iterations) if iterations else None},
        "epoch_seconds": _stats([e["seconds"] for e in epochs]),
        "epoch_cpu": _stats([e["cpu"] for e in epochs]),
        "reassignments": reassignments,
        "messages": run.messages,
        "bytes": run.bytes,
    }


def _hetero_figures(run: OnlineRun, first_done: dict[str, float]) -> dict[str, Any]:
    """A heterogeneous run's own figures: its objective's value over the tasks done
    (distance driven; priority x (finish - release) summed; the latest finish), the tasks
    never done that were reported unassignable (with the last reason), and the done events
    by a robot lacking a capability the task requires (never, if the rules hold)."""
    scenario = run.scenario
    tasks = scenario.task_by_id
    if scenario.objective == "distance":
        value = sum(b.distance for b in run.bodies.values())
    elif scenario.objective == "time":
        value = sum(tasks[t].priority * (f - tasks[t].release) for t, f in first_done.items())
    else:
        value = max(first_done.values(), default=0.0)
    reasons = {e["task"]: e["reason"] for e in run.events if e["event"] == "unassignable"}
    violations = [e["task"] for e in run.events if e["event"] == "done"
                  and not scenario.profile(e["robot"]).can(tasks[e["task"]])]
    return {"objective": scenario.objective, "cost": round(float(value), 6),
            "unassignable": {t: r for t, r in sorted(reasons.items()) if t not in first_done},
            "capability_violations": sorted(violations)}


def run_online(scenario: Scenario, algorithm: str = "gaca", *,
               settings: OnlineSettings | None = None,
               options: Mapping[str, Any] | None = None,
               allocator_factory: AllocatorFactory | None = None) -> OnlineRun:
    """One online run: ``algorithm`` is gaca, cbba (decentralised, per ``settings``) or
    greedy (the dispatcher baseline); with ``allocator_factory`` the fleet runs the same
    epochs with that allocator instead, and ``algorithm`` only names the run."""
    settings = replace(settings or OnlineSettings(), objective=scenario.objective)
    if algorithm == "greedy" and allocator_factory is None:
        greedy = (GreedyFleet(settings) if scenario.homogeneous
                  else ScheduledGreedyFleet(settings, scenario.objective))
        return simulate_online(scenario, greedy, label="greedy")
    label = algorithm if settings.reallocate else f"{algorithm}-no-reallocation"
    return simulate_online(scenario, RobotFleet(algorithm, settings, options,
                                                allocator_factory), label=label)


def hindsight_world(scenario: Scenario) -> World:
    """Every task known at t = 0 to the robots present at t = 0 (the hindsight problem),
    with the scenario's fields and objective."""
    name = f"{scenario.name}-hindsight"
    if scenario.homogeneous:
        return make_world([p for _, p in scenario.robots],
                          [t.position for t in scenario.tasks], name=name)
    return world_from_dict({
        "name": name, "objective": scenario.objective,
        "agents": [{"position": list(p), **scenario.profile(r).fields()}
                   for r, p in scenario.robots],
        "tasks": [{"position": list(t.position), **t.fields()} for t in scenario.tasks]})
