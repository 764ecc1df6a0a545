"""A fleet run as ``gaca online`` reports it: the observation turned into an OnlineRun.

The observer's record (events and driven paths seen on the topics) becomes the same
:class:`~gaca_ros.core.online.sim.OnlineRun` the in-process simulator produces, so
``summarize`` and ``online_eval.write_outputs`` write ``events.jsonl``, ``summary.json`` and
the figures unchanged. ``summary.json`` also holds, under ``online``, the in-process online
run of the same scenario with the same rules: timing differs over ROS, the rules do not.
"""

from __future__ import annotations

from dataclasses import asdict, replace
from pathlib import Path
from typing import Any, Mapping

from gaca_ros.core.online.robot import OnlineSettings
from gaca_ros.core.online.scenario import Scenario, Task
from gaca_ros.core.online.sim import Body, OnlineRun, run_online, summarize
from gaca_ros.lab.online_eval import write_outputs

#: Label of the ROS run in summaries and figures.
LABEL = "fleet"


def observed_run(scenario: Scenario, observed: dict[str, Any], algorithm: str) -> OnlineRun:
    """The :class:`OnlineRun` of what the observer saw (paths start at the robots' starts:
    a robot that never moved was still there)."""
    starts = dict(scenario.robots)
    starts.update({j.robot: j.start for j in scenario.joins})
    killed = {e["robot"] for e in observed["events"] if e["event"] == "killed"}
    joined = {e["robot"]: e["time"] for e in observed["events"] if e["event"] == "robot_joined"}
    bodies: dict[int, Body] = {}
    for robot, start in sorted(starts.items()):
        if robot not in dict(scenario.robots) and robot not in joined:
            continue  # a join that never happened
        path = [tuple(p) for p in observed["paths"].get(str(robot), [])]
        first = (joined.get(robot, 0.0), *start)
        if not path or path[0][1:] != first[1:]:
            path.insert(0, first)
        body = Body(robot, path[-1][1:], alive=robot not in killed,
                    distance=float(observed["distance"].get(str(robot), 0.0)), path=path)
        bodies[robot] = body
    known = {t.id for t in scenario.tasks}
    extra = tuple(Task(e["task"], tuple(e["position"]), e["time"]) for e in observed["events"]
                  if e["event"] == "released" and e["task"] not in known)
    # a task whose announcement the observer missed (a client that left as soon as a robot
    # confirmed it) is known from the robots' events: released when first spoken of,
    # where it was done
    known |= {t.id for t in extra}
    spoken: dict[str, float] = {}
    for e in observed["events"]:
        if "task" in e and e["task"] not in known:
            spoken.setdefault(e["task"], e["time"])
    for e in observed["events"]:
        if e["event"] == "done" and e["task"] in spoken:
            extra += (Task(e["task"], tuple(e["position"]), spoken.pop(e["task"])),)
    # tasks from anyone (an operator, an RViz goal) are tasks of this run too
    scenario = replace(scenario, tasks=scenario.tasks + extra)
    return OnlineRun(scenario, f"{algorithm}-{LABEL}", list(observed["events"]), bodies,
                     observed["messages"], observed["bytes"], float(observed["end"]))


def write_fleet_outputs(out: Path, scenario: Scenario, observed: dict[str, Any], *,
                        algorithm: str, settings: OnlineSettings, ros: dict[str, Any],
                        options: Mapping[str, Any] | None = None
                        ) -> tuple[OnlineRun, dict[str, Any]]:
    """events.jsonl, summary.json, trajectories.png, timeline.png of the fleet run."""
    run = observed_run(scenario, observed, algorithm)
    online = run_online(scenario, algorithm, settings=settings, options=options)
    figures = summarize(run)
    cancelled = sorted({e["task"] for e in run.events if e["event"] == "cancelled"})
    figures["lost"] = [t for t in figures["lost"] if t not in cancelled]
    summary: dict[str, Any] = {"scenario": scenario.name, "algorithm": algorithm,
                               "transport": "ros", "settings": asdict(settings), **figures,
                               "cancelled": cancelled, "ros": ros,
                               "online": summarize(online)}
    write_outputs(out, run, summary)
    return run, summary
