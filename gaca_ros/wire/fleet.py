"""Fleet-mode messages <-> core types, through the one codec and the schema files.

Pure (no rclpy): ``task.v1`` (tasks announced by anyone), ``cancel.v1``,
``robot_control.v1`` (an operator pauses, resumes or drains a robot), ``task_status.v1``
(what robots say about each task), ``fleet_state.v1`` (an
:class:`~gaca_ros.core.online.RobotState`, robot -> robots) and ``fleet_event.v1`` (a robot's
online events, for observers and bags). Every decoder raises
:class:`~gaca_ros.wire.codec.CodecError` with a reason, so a node counts and drops bad input and
never crashes on it.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Mapping, Sequence

import numpy as np

from gaca_ros.wire.codec import DEFAULT_MAX_BYTES, CodecError, default_codec
from gaca_ros.core.interface import AgentState
from gaca_ros.core.online.delivery import Seen, Vouch
from gaca_ros.core.online.robot import EpochSpec, Knowledge, RobotState, StartReport
from gaca_ros.core.online.scenario import Profile, Task
from gaca_ros.core.world import WorldError, agent_fields, task_fields

#: Task statuses of ``task_status.v1``, in the order a task normally passes them
#: (``waiting``: at most once, held back by a partition; ``reason`` says which rule).
STATUSES = ("pending", "assigned", "active", "waiting", "done", "cancelled")


@dataclass(frozen=True)
class TaskStatus:
    """One robot's word on one task (see ``msg_schemas/task_status.v1.json``)."""

    id: str
    status: str
    robot: int | None
    epoch: int | None
    time: float
    by: int
    expected_finish: float | None = None  # assigned, active: when ``robot`` expects it done
    finish: float | None = None  # done: when it was
    reason: str | None = None  # waiting: ``quorum`` or ``in_doubt`` (docs/delivery.md)


# ------------------------------------------------------------------ tasks, cancels

def _task_item(task: Task) -> dict[str, Any]:
    """A task's id, position and non-default fields, as ``task.v1`` and the knowledge of
    ``fleet_state.v1`` carry them."""
    item = {"id": task.id, "position": [float(v) for v in task.position], **task.fields()}
    if task.robot is not None:
        item["robot"] = int(task.robot)
    return item


def _task_of(item: Mapping[str, Any], release: float) -> Task:
    """The :class:`Task` of a schema-checked item; the rules the schema cannot say (a
    window ending before it starts, an open start) are refused naming the field."""
    try:
        requires, duration, window, priority = task_fields(dict(item), "task", item["id"])
    except WorldError as exc:
        raise CodecError("schema", str(exc)) from None
    return Task(item["id"], _point(item["position"]), release, requires, duration, window,
                priority, item.get("robot"))


def encode_tasks(tasks: Sequence[Task]) -> str:
    """Tasks released together, as one ``task.v1`` message (so robots learn them at once),
    each with its heterogeneous fields (``window`` in the fleet's ROS time)."""
    return default_codec().encode_kind("task", {"tasks": [_task_item(t) for t in tasks]})


def decode_tasks(text: str | bytes, *, now: float,
                 max_bytes: int = DEFAULT_MAX_BYTES) -> list[Task]:
    """The tasks of a ``task.v1`` message, released at ``now`` (the receiver's time: when it
    learnt them); ``robot`` pins a task; ``metadata`` is accepted and ignored."""
    data = default_codec().decode_kind("task", text, max_bytes=max_bytes)
    ids = [item["id"] for item in data["tasks"]]
    if len(set(ids)) != len(ids):
        raise CodecError("schema", "tasks: repeat an id")
    return [_task_of(item, float(now)) for item in data["tasks"]]


def encode_cancel(ids: Sequence[str]) -> str:
    return default_codec().encode_kind("cancel", {"ids": list(ids)})


def decode_cancel(text: str | bytes, *, max_bytes: int = DEFAULT_MAX_BYTES) -> list[str]:
    return list(default_codec().decode_kind("cancel", text, max_bytes=max_bytes)["ids"])


@dataclass(frozen=True)
class RobotControl:
    """An operator's word on robot ``robot`` (``msg_schemas/robot_control.v1.json``)."""

    robot: int
    action: str  # pause | resume | drain
    policy: str = "reassign"

    @property
    def mode(self) -> str:
        """The robot mode the action asks for (``OnlineRobot.set_mode``)."""
        return {"pause": "paused", "resume": "active", "drain": "draining"}[self.action]


def encode_control(control: RobotControl) -> str:
    data: dict[str, Any] = {"robot": int(control.robot), "action": control.action}
    if control.action == "drain":
        data["policy"] = control.policy
    return default_codec().encode_kind("robot_control", data)


def decode_control(text: str | bytes, *, max_bytes: int = DEFAULT_MAX_BYTES) -> RobotControl:
    d = default_codec().decode_kind("robot_control", text, max_bytes=max_bytes)
    return RobotControl(d["robot"], d["action"], d.get("policy", "reassign"))


# ------------------------------------------------------------------------ status

def encode_status(status: TaskStatus) -> str:
    data: dict[str, Any] = {
        "id": status.id, "status": status.status, "robot": status.robot,
        "epoch": status.epoch, "time": float(status.time), "by": int(status.by)}
    for name in ("expected_finish", "finish"):
        value = getattr(status, name)
        if value is not None:
            data[name] = float(value)
    if status.reason is not None:
        data["reason"] = status.reason
    return default_codec().encode_kind("task_status", data)


def decode_status(text: str | bytes, *, max_bytes: int = DEFAULT_MAX_BYTES) -> TaskStatus:
    d = default_codec().decode_kind("task_status", text, max_bytes=max_bytes)
    return TaskStatus(d["id"], d["status"], d["robot"], d["epoch"], float(d["time"]), d["by"],
                      d.get("expected_finish"), d.get("finish"), d.get("reason"))


# ------------------------------------------------------------------------ events

def encode_event(robot: int, record: Mapping[str, Any]) -> str:
    return default_codec().encode_kind("fleet_event", {"by": int(robot), "record": dict(record)})


def decode_event(text: str | bytes, *,
                 max_bytes: int = DEFAULT_MAX_BYTES) -> tuple[int, dict[str, Any]]:
    d = default_codec().decode_kind("fleet_event", text, max_bytes=max_bytes)
    return d["by"], dict(d["record"])


# ------------------------------------------------------------------------ states

def _point(value: Sequence[float]) -> tuple[float, float]:
    return (float(value[0]), float(value[1]))


def encode_state(state: RobotState) -> str:
    """A robot's round state as ``fleet_state.v1``."""
    k = state.knowledge
    spec = state.epoch
    alloc = state.alloc
    data: dict[str, Any] = {
        "sender": int(state.sender), "time": float(state.time),
        "position": list(_point(state.position)), "route": list(state.route),
        "knowledge": {"version": int(k.version),
                      "tasks": [{**_task_item(t), "release": float(t.release)}
                                for t in k.tasks.values()],
                      "done": {tid: int(r) for tid, r in k.done.items()},
                      "cancelled": sorted(k.cancelled)},
        "epoch": None if spec is None else {
            "number": spec.number, "proposer": spec.proposer, "tasks": list(spec.tasks),
            "roster": list(spec.roster)},
        "effective": None if state.effective is None else list(state.effective),
        "reports": [_encode_report(r) for r in state.reports.values()],
        "alloc": None if alloc is None else {
            "algorithm": alloc.algorithm, "sender": int(alloc.sender), "step": int(alloc.step),
            "z": alloc.z, "y": alloc.y, "s": alloc.s, "o": alloc.o, "done": bool(alloc.done),
            "payload": alloc.payload}}
    if state.vouch is not None:
        data["vouch"] = {"doing": state.vouch.doing,
                         "heard": [{"robot": int(robot), "time": float(time)}
                                   for robot, time in sorted(state.vouch.heard.items())]}
    if state.mode != "active":  # absent means active: an unchanged fleet sends what it did
        data["mode"] = state.mode
    if state.capabilities:
        data["capabilities"] = sorted(state.capabilities)
    codec = default_codec()
    return codec.encode_kind("fleet_state", data, _state_ctx(data))


def _encode_report(report: StartReport) -> dict[str, Any]:
    out: dict[str, Any] = {"robot": report.robot, "start": list(_point(report.start)),
                           "kept": list(report.kept), "done": list(report.done)}
    if report.seen or report.voids:  # at most once only
        out["seen"] = [{"robot": int(robot), "time": float(seen.time), "doing": seen.doing}
                       for robot, seen in sorted(report.seen.items())]
        out["voids"] = [int(robot) for robot in report.voids]
    if report.ready:  # a heterogeneous fleet's
        out["ready"] = float(report.ready)
    if report.plan:
        out["plan"] = list(report.plan)
    return {**out, **report.profile.fields()}


def _decode_report(r: Mapping[str, Any]) -> StartReport:
    seen = {item["robot"]: Seen(float(item["time"]), item["doing"])
            for item in r.get("seen", ())}
    try:
        profile = Profile(*agent_fields(dict(r), "report", f"robot {r['robot']}"))
    except WorldError as exc:
        raise CodecError("schema", str(exc)) from None
    return StartReport(r["robot"], _point(r["start"]), tuple(r["kept"]), tuple(r["done"]),
                       MappingProxyType(seen), tuple(int(v) for v in r.get("voids", ())),
                       float(r.get("ready", 0.0)), profile, tuple(r.get("plan", ())))


def _state_ctx(data: Mapping[str, Any]) -> Any:
    """Sizes of the allocator lists come from the message: its epoch's roster and its own
    ``z`` (both are then checked against each other and against the payload schema)."""
    codec = default_codec()
    alloc, epoch = data.get("alloc"), data.get("epoch")
    if not isinstance(alloc, dict):
        return codec.payload_ctx("", None, None)
    roster = epoch.get("roster") if isinstance(epoch, dict) else None
    z = alloc.get("z")
    algorithm = alloc.get("algorithm")
    return codec.payload_ctx(algorithm if isinstance(algorithm, str) else "",
                             len(roster) if isinstance(roster, list) else 0,
                             len(z) if isinstance(z, (list, np.ndarray)) else None)


def decode_state(text: str | bytes, *, max_bytes: int = DEFAULT_MAX_BYTES) -> RobotState:
    """A received ``fleet_state.v1`` as the :class:`RobotState` the online robot takes."""
    d = default_codec().decode_kind("fleet_state", text, ctx=_state_ctx, max_bytes=max_bytes)
    if d["alloc"] is not None and d["epoch"] is None:
        raise CodecError("schema", "alloc: an allocator state outside any epoch")
    k = d["knowledge"]
    tasks = {}
    for item in k["tasks"]:
        if item["id"] in tasks:
            raise CodecError("schema", f"knowledge.tasks: repeat id {item['id']!r}")
        tasks[item["id"]] = _task_of(item, float(item["release"]))
    knowledge = Knowledge(k["version"], MappingProxyType(tasks),
                          MappingProxyType(dict(k["done"])), frozenset(k["cancelled"]))
    e = d["epoch"]
    spec = None if e is None else EpochSpec(
        e["number"], e["proposer"], tuple(e["tasks"]), tuple(int(r) for r in e["roster"]))
    reports = {r["robot"]: _decode_report(r) for r in d["reports"]}
    a = d["alloc"]
    alloc = None if a is None else AgentState(
        algorithm=a["algorithm"], sender=a["sender"], step=a["step"], z=a["z"], y=a["y"],
        s=a["s"], o=a["o"], done=a["done"], payload=a["payload"])
    effective = None if d["effective"] is None else (int(d["effective"][0]),
                                                     int(d["effective"][1]))
    v = d.get("vouch")
    vouch = None if v is None else Vouch(v["doing"], MappingProxyType(
        {item["robot"]: float(item["time"]) for item in v["heard"]}))
    return RobotState(d["sender"], float(d["time"]), _point(d["position"]), tuple(d["route"]),
                      knowledge, spec, effective, MappingProxyType(reports), alloc, vouch,
                      d.get("mode", "active"), frozenset(d.get("capabilities", ())))
