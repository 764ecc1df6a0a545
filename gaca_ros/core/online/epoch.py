"""The world an epoch allocates, and who allocates a heterogeneous one.

Every roster member builds the epoch's world from the same start reports and the epoch's
tasks, so nothing here may read a robot's private state or clock. A paper epoch (distance
objective, plain tasks, robots without capacities) is exactly the world the homogeneous
online layer always built. A heterogeneous one carries the robots' speeds,
capabilities and room (capacity less the tasks each keeps) and the tasks' fields, its times
counted from ``t0``, the earliest moment a roster member is free (the earliest ``ready``):
windows shift by ``t0``, and a robot busy with its committed task until ``ready`` starts
``ready - t0`` late, which the world's travel table carries as distance driven at its speed
(only when times matter: a deadline or a time objective). The time objective online,
priority x (finish - release), differs from the world's priority x finish by a constant.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, field, replace
from typing import Any, Mapping, Sequence

import numpy as np

from gaca_ros.core.algorithms import descriptor, make_allocator
from gaca_ros.core.interface import UNASSIGNED, AgentState, Allocator, AllocatorFactory, readonly
from gaca_ros.core.objective_moves import improve
from gaca_ros.core.online.delivery import Seen
from gaca_ros.core.online.scenario import Point, Profile, Task
from gaca_ros.core.schedule import allocation_key, allocation_problems, greedy_routes, unassigned
from gaca_ros.core.maps import CostModel, EuclideanCosts
from gaca_ros.core.world import World, costed_world, world_from_dict

#: (number, proposer): the order in which epochs supersede each other.
EpochKey = tuple[int, int]
#: Reasons of ``core.schedule.unassigned`` that no allocation of the epoch's roster can
#: change: reported as ``unassignable`` and left until the roster changes (a join).
PERMANENT = ("no robot has", "unreachable", "deadline unreachable")


@dataclass(frozen=True)
class StartReport:
    """A roster member's epoch start: where its new route begins and what it keeps, when
    it is free there (``ready``, its clock) and what it can do (``profile``)."""

    robot: int
    start: Point
    kept: tuple[str, ...]
    done: tuple[str, ...]  # epoch tasks the reporter knew done or cancelled
    seen: Mapping[int, Seen] = field(default_factory=dict)  # at most once only
    voids: tuple[int, ...] = ()  # at most once only
    ready: float = 0.0
    profile: Profile = Profile()
    #: The rest of its route when the epoch began (a heterogeneous fleet's warm start).
    plan: tuple[str, ...] = ()

    @property
    def world_key(self) -> tuple[Any, ...]:
        """What of the report the epoch's world depends on (hashable: ``seen`` is not)."""
        return (self.robot, self.start, self.kept, self.ready, self.profile, self.plan)


def incumbent(reports: Sequence[StartReport], ids: Sequence[str]) -> list[list[int]]:
    """The roster's previous plans as routes of the epoch's world (``ids``: its tasks in
    order), each task once (the first plan holding it)."""
    index = {task: j for j, task in enumerate(ids)}
    seen: set[str] = set()
    routes = []
    for report in reports:
        routes.append([index[t] for t in report.plan if t in index and t not in seen])
        seen.update(report.plan)
    return routes


def plain_epoch(reports: Sequence[StartReport], tasks: Sequence[Task], objective: str) -> bool:
    """The paper's epoch: its world is the homogeneous one, built as it always was. A
    robot's capabilities do not make it otherwise while no task of the epoch requires one
    (every robot can do every task): a burst of 100 plain tasks to a fleet with one 'lift'
    robot cost each robot 13 s of CPU as a heterogeneous epoch, 0.17 s as this one."""
    return (objective == "distance" and all(t.plain for t in tasks)
            and not any(r.profile.capacity is not None for r in reports))


def epoch_world(key: EpochKey, reports: Sequence[StartReport], tasks: Sequence[Task],
                objective: str = "distance", costs: CostModel | None = None) -> World:
    """The world of epoch ``key``: robots in roster order at their reported starts, the
    epoch's free tasks in its order, distances ``costs``' (straight lines, or a map's; see
    the module docstring)."""
    costs = costs or EuclideanCosts()
    name = f"epoch-{key[0]}"
    starts = [r.start for r in reports]
    if plain_epoch(reports, tasks, objective):
        return costed_world(costs, starts, [t.position for t in tasks], name=name)
    t0 = min(r.ready for r in reports)
    agents = [{"position": list(r.start), "speed": r.profile.speed,
               "capabilities": sorted(r.profile.capabilities)} for r in reports]
    data: dict[str, Any] = {"name": name, "objective": objective, "agents": agents,
                            "tasks": [_relative(t, t0) for t in tasks]}
    timed = objective != "distance" or any(math.isfinite(t.window[1]) for t in tasks)
    if tasks and (timed or costs.kind != "euclidean"):
        to_tasks, between = costs.matrices(np.asarray(starts, dtype=float).reshape(-1, 2),
                                           np.array([t.position for t in tasks], dtype=float))
        table = np.vstack([to_tasks, between])
        if timed:
            late = np.array([(r.ready - t0) * r.profile.speed for r in reports])
            table[:len(reports)] += late[:, None]
        data["costs"] = table
    world = world_from_dict(data)
    # room: what each robot may take besides the tasks it keeps (0: full, online only)
    room = tuple(None if r.profile.capacity is None else max(0, r.profile.capacity - len(r.kept))
                 for r in reports)
    return replace(world, capacity=room) if any(c is not None for c in room) else world


def _relative(task: Task, t0: float) -> dict[str, Any]:
    end = task.window[1] - t0
    start = min(max(0.0, task.window[0] - t0), end)
    fields = task.fields()
    fields.pop("window", None)
    return {"position": list(task.position), **fields,
            "window": [start, None if math.isinf(end) else end]}


_LEFT_OUT: weakref.WeakKeyDictionary[World, dict[int, str]] = weakref.WeakKeyDictionary()


def left_out(world: World) -> dict[int, str]:
    """Tasks of the epoch's world no roster member can do even alone, with the reason
    (once per world: an in-process fleet's members share it)."""
    found = _LEFT_OUT.get(world)
    if found is None:
        found = _LEFT_OUT[world] = {
            j: reason for j, reason in unassigned(world, [[] for _ in world.agents]).items()
            if reason.startswith(PERMANENT) and not reason.endswith("beside other tasks")}
    return dict(found)


def hetero_aware(algorithm: str) -> bool:
    """Whether ``algorithm``'s allocator honours heterogeneous worlds itself."""
    return descriptor(algorithm).hetero


def epoch_allocator(algorithm: str, world: World, index: int, options: dict[str, Any],
                    factory: AllocatorFactory | None = None,
                    plans: list[list[int]] | None = None) -> Allocator:
    """Robot ``index``'s allocator of an epoch: ``factory`` when given, else ``algorithm``
    of ``core.algorithms``; on a heterogeneous world followed by the decentralized exchange
    (``core.exchange``; ``options`` may say ``exchange=False``) when the algorithm honours
    it, else every member computes the same :func:`schedule_allocator` solution
    (``plans``: the roster's previous plans, :func:`incumbent`)."""
    if factory is not None:
        return factory(world, index, **options)
    if world.homogeneous:
        return make_allocator(algorithm, world, index, **options)
    if hetero_aware(algorithm):  # the exchange too: moves priced by the objective
        return make_allocator(algorithm, world, index, **{"exchange": True, **options})
    return schedule_allocator(world, index, plans)


_SOLVED: weakref.WeakKeyDictionary[World, list[list[int]]] = weakref.WeakKeyDictionary()


def schedule_allocator(world: World, agent_id: int,
                       plans: list[list[int]] | None = None) -> SolvedAllocator:
    """Cheapest feasible insertion by the objective, polished by the objective-priced moves
    (``core.schedule.greedy_routes`` + ``core.objective_moves.improve``), from scratch and,
    with ``plans``, from the previous plans (kept when still feasible) with the new tasks
    inserted; the better by ``core.schedule.allocation_key``. Deterministic, so every
    member of the epoch computes the same routes, and nothing is negotiated. It stands in
    for an algorithm whose descriptor does not say ``hetero`` (an in-process fleet sharing
    one world solves it once)."""
    if world not in _SOLVED:
        best = improve(world, greedy_routes(world))
        if plans and any(plans) and not allocation_problems(world, plans):
            warm = improve(world, greedy_routes(world, plans))
            if allocation_key(world, warm) < allocation_key(world, best):
                best = warm
        _SOLVED[world] = best
    return SolvedAllocator(world, agent_id, _SOLVED[world], "schedule")


class SolvedAllocator:
    """One robot's view of a solution computed whole, behind the ``Allocator`` interface:
    converged from its first step, it broadcasts the owners it read (no bids, no clock)."""

    def __init__(self, world: World, agent_id: int, routes: list[list[int]],
                 label: str) -> None:
        self.agent_id = agent_id
        self.label = label
        self._routes = routes
        self._owners = np.full(world.n_tasks, UNASSIGNED, dtype=np.int64)
        for robot, route in enumerate(routes):
            self._owners[route] = robot
        self._n_agents = world.n_agents

    def local_step(self) -> None:
        """Nothing to decide: the solution is complete."""

    def outgoing_state(self) -> AgentState:
        return AgentState(algorithm=self.label, sender=self.agent_id, step=1,
                          z=readonly(self._owners, np.int64),
                          y=readonly(np.zeros(self._owners.size), np.float64),
                          s=readonly(np.zeros(self._n_agents), np.float64), done=True)

    def incoming_states(self, states: Sequence[AgentState]) -> None:
        """Nothing to agree on: every member read the same solution."""

    def converged(self) -> bool:
        return True

    def route(self) -> list[int]:
        return list(self._routes[self.agent_id])

    def believed_owners(self) -> np.ndarray:
        return self._owners.copy()
