#!/usr/bin/env python3
"""Fleet mode over ROS: the issue's figures, measured with ``gaca fleet``'s own runner.

Every run is a whole simulated fleet in the private network namespace (one robot process
per robot), observed on the topics; the in-process online run of the same scenario under
the same rules (``FleetModeConfig.rules``) is the reference. Figures only, no pass/fail:
this machine's speed swings 2x and other work shares its two cores.

    .venv/bin/python scripts/bench_fleet.py scenarios --sizes 5 10 --scenarios 50
    .venv/bin/python scripts/bench_fleet.py reaction --robots 10 --tasks 30
    .venv/bin/python scripts/bench_fleet.py faults --robots 5
    .venv/bin/python scripts/bench_fleet.py memory --robots 10 --minutes 30

``scenarios``: issue 9's protocol (``random_scenario(n, seed, index)``, the first
``--faulty`` with one kill and one join): tasks lost / done twice per run, and the fleet's
distance over the in-process run's (median, p95, max), and how long an epoch lasts in
simulated seconds on both sides. It runs at time scale 2 by default: an epoch over ROS
costs ~0.3 s of wall time, which the time scale turns into simulated time, so at 10x the
fleet drives on old routes for seconds and batches more tasks per epoch than in-process
(the rules are the same; the timing is not). ``reaction``: seconds (wall) from
a task's publication to every robot having the new agreed routes (the epoch's ``agreed``
time), for tasks released one at a time to an idle fleet. ``faults``: a robot process
SIGKILLed without any planned fault, a robot SIGSTOPped for 5 s, the feeder SIGKILLed and
restarted: does the fleet finish with every task done once? ``memory``: resident memory of
every robot process over a simulated shift.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gaca_ros.core.online import Scenario, Task, random_scenario, run_online  # noqa: E402
from gaca_ros.core.online.scenario import dump_scenarios  # noqa: E402
from gaca_ros.ros.runner.fleet_report import observed_run  # noqa: E402
from gaca_ros.ros.runner.fleet_mode import FleetModeConfig, run_fleet  # noqa: E402


def _done_counts(events: list[dict[str, Any]]) -> dict[str, int]:
    out: dict[str, int] = {}
    for e in events:
        if e["event"] == "done":
            out[e["task"]] = out.get(e["task"], 0) + 1
    return out


def fleet_once(scenario: Scenario, config: FleetModeConfig,
               monitor: Callable[..., None] | None = None) -> dict[str, Any]:
    """One fleet run of ``scenario``: lost, duplicated, distance and the reference's."""
    with tempfile.TemporaryDirectory(prefix="bench-fleet-") as tmp:
        path = Path(tmp) / "scenario.json"
        path.write_text(dump_scenarios([scenario]), encoding="utf-8")
        started = time.monotonic()
        fleet = run_fleet(path, Path(tmp) / "out", config, monitor=monitor)
        wall = time.monotonic() - started
    run = observed_run(scenario, fleet.observed, config.algorithm)
    counts = _done_counts(fleet.observed["events"])
    reference = run_online(scenario, config.algorithm, settings=config.rules)
    distance = sum(b.distance for b in run.bodies.values())
    ref = sum(b.distance for b in reference.bodies.values())
    return {"lost": sorted({t.id for t in scenario.tasks} - set(counts)),
            "duplicated": sorted(t for t, n in counts.items() if n > 1),
            "distance": distance, "reference": ref, "ratio": distance / ref if ref else 1.0,
            "wall": wall, "exit": fleet.exit_code, "events": fleet.observed["events"],
            "end": fleet.observed["end"], "epoch_s": _epoch_seconds(fleet.observed["events"]),
            "reference_epoch_s": _epoch_seconds(reference.events)}


def _epoch_seconds(events: list[dict[str, Any]]) -> float:
    """Median simulated seconds from adopting an epoch to its routes taking effect."""
    seconds = [e["seconds"] for e in events if e["event"] == "epoch"]
    return statistics.median(seconds) if seconds else 0.0


def _quantiles(values: list[float]) -> str:
    if not values:
        return "-"
    arr = np.asarray(values)
    return (f"median {np.median(arr):.4f}, p95 {np.percentile(arr, 95):.4f}, "
            f"max {arr.max():.4f}")


# ---------------------------------------------------------------------- scenarios

def cmd_scenarios(args: argparse.Namespace) -> None:
    config = FleetModeConfig(time_scale=args.time_scale, timeout=600)
    print(f"time scale {args.time_scale}, rules {config.rules}")
    for n in args.sizes:
        rows = []
        for k in range(args.scenarios):
            faulty = k < args.faulty
            scenario = random_scenario(n, seed=args.seed, index=k, kills=int(faulty),
                                       joins=int(faulty))
            try:
                row = fleet_once(scenario, config)
            except Exception as exc:  # noqa: BLE001 - a failed run is a figure too
                print(f"  {n} robots #{k}: FAILED {exc!r}", flush=True)
                rows.append(None)
                continue
            rows.append(row)
            print(f"  {n} robots #{k}{' (kill+join)' if faulty else ''}: lost "
                  f"{len(row['lost'])} dup {len(row['duplicated'])} distance "
                  f"{row['distance']:.2f} / in-process {row['reference']:.2f} = "
                  f"{row['ratio']:.4f}; epoch {row['epoch_s']:.2f} s simulated / in-process "
                  f"{row['reference_epoch_s']:.2f} s ({row['wall']:.1f} s wall)", flush=True)
        ok = [r for r in rows if r is not None]
        clean = sum(1 for r in ok if not r["lost"] and not r["duplicated"])
        print(f"{n} robots: {len(ok)}/{len(rows)} runs finished, {clean} with every task "
              f"done exactly once; lost {sum(len(r['lost']) for r in ok)}, duplicated "
              f"{sum(len(r['duplicated']) for r in ok)}; distance / in-process: "
              f"{_quantiles([r['ratio'] for r in ok])}; epoch s simulated, ROS "
              f"{_quantiles([r['epoch_s'] for r in ok])}, in-process "
              f"{_quantiles([r['reference_epoch_s'] for r in ok])}", flush=True)


# ----------------------------------------------------------------------- reaction

def paced_scenario(robots: int, tasks: int, gap: float, seed: int) -> Scenario:
    """Robots idle at random starts; one task every ``gap`` seconds (each one epoch)."""
    rng = np.random.default_rng(seed)
    side = 40.0
    starts = tuple((i, tuple(map(float, rng.uniform(0, side, 2)))) for i in range(robots))
    items = tuple(Task(f"r{j}", tuple(map(float, rng.uniform(0, side, 2))), gap * (j + 1))
                  for j in range(tasks))
    return Scenario("reaction", 1.0, starts, items)


def cmd_reaction(args: argparse.Namespace) -> None:
    scenario = paced_scenario(args.robots, args.tasks, args.gap, args.seed)
    config = FleetModeConfig(time_scale=args.time_scale, timeout=900)
    row = fleet_once(scenario, config)
    released = {e["task"]: e["time"] for e in row["events"] if e["event"] == "released"}
    epochs = sorted((e for e in row["events"] if e["event"] == "epoch"),
                    key=lambda e: e["time"])
    reactions = []
    for task, at in released.items():  # the first epoch that allocated it
        first = next((e for e in epochs if task in e["tasks"]), None)
        if first is not None:
            reactions.append((first["agreed"] - at) / args.time_scale)
    print(f"{args.robots} robot processes, {args.tasks} tasks one every {args.gap} s "
          f"(time scale {args.time_scale}): lost {len(row['lost'])}, duplicated "
          f"{len(row['duplicated'])}")
    if reactions:
        arr = np.asarray(reactions)
        print(f"reaction (wall s, publication -> every robot on the new routes) over "
              f"{len(arr)} epochs: median {np.median(arr):.3f}, p95 "
              f"{np.percentile(arr, 95):.3f}, max {arr.max():.3f}")


# ------------------------------------------------------------------------- faults

class Faults:
    """Monitor that SIGKILLs one robot process, SIGSTOPs another for 5 s and SIGKILLs the
    feeder (the supervisor restarts it), at wall times after the scenario started."""

    def __init__(self, kill_at: float, stop_at: float, feeder_at: float) -> None:
        self.plan = {"kill": kill_at, "stop": stop_at, "feeder": feeder_at}
        self.done: dict[str, float] = {}
        self.began: float | None = None
        self.stopped: int | None = None

    def __call__(self, live: Any, directory: Path) -> None:
        robots = directory / "robots.json"
        if not robots.exists() or not (directory / "fleet_sim.log").exists():
            return
        if self.began is None:
            if "starts at ROS time" not in (directory / "fleet_sim.log").read_text():
                return
            self.began = time.monotonic()
        pids = json.loads(robots.read_text())
        now = time.monotonic() - self.began
        if "kill" not in self.done and now >= self.plan["kill"]:
            os.kill(pids["robot_1"], signal.SIGKILL)
            self.done["kill"] = now
        if "stop" not in self.done and now >= self.plan["stop"]:
            self.stopped = pids["robot_2"]
            os.kill(self.stopped, signal.SIGSTOP)
            self.done["stop"] = now
        if "cont" not in self.done and "stop" in self.done and now >= self.done["stop"] + 5:
            os.kill(self.stopped, signal.SIGCONT)
            self.done["cont"] = now
        if "feeder" not in self.done and now >= self.plan["feeder"]:
            feeder = next(p for p in live if p.spec.label == "task_feeder")
            os.kill(feeder.popen.pid, signal.SIGKILL)
            self.done["feeder"] = now


def cmd_faults(args: argparse.Namespace) -> None:
    config = FleetModeConfig(time_scale=args.time_scale, timeout=900, feeder_restart=1.0)
    for k in range(args.scenarios):
        scenario = random_scenario(args.robots, seed=args.seed, index=k,
                                   tasks_per_robot=(6, 8))
        faults = Faults(kill_at=1.0, stop_at=2.0, feeder_at=3.0)
        row = fleet_once(scenario, config, monitor=faults)
        print(f"scenario #{k}, {args.robots} robots, {len(scenario.tasks)} tasks: faults at "
              f"wall s {json.dumps({k: round(v, 2) for k, v in faults.done.items()})}; "
              f"fleet {'finished' if row['exit'] == 0 else 'did NOT finish'}; lost "
              f"{len(row['lost'])}, duplicated {len(row['duplicated'])}; robot_lost events "
              f"{sorted({e['robot'] for e in row['events'] if e['event'] == 'robot_lost'})}"
              f", silent (gave up their route) "
              f"{sorted({e['robot'] for e in row['events'] if e['event'] == 'silent'})}",
              flush=True)


# ------------------------------------------------------------------------- memory

class Memory:
    """Monitor sampling every robot process's resident memory (VmRSS, VmHWM)."""

    def __init__(self) -> None:
        self.samples: dict[str, list[tuple[float, float]]] = {}
        self.peak: dict[str, float] = {}
        self._next = 0.0

    def __call__(self, live: Any, directory: Path) -> None:
        now = time.monotonic()
        robots = directory / "robots.json"
        if now < self._next or not robots.exists():
            return
        self._next = now + 2.0
        for label, pid in json.loads(robots.read_text()).items():
            try:
                status = Path(f"/proc/{pid}/status").read_text()
            except OSError:
                continue
            fields = dict(line.split(":", 1) for line in status.splitlines() if ":" in line)
            rss = int(fields["VmRSS"].split()[0]) / 1024
            self.peak[label] = int(fields["VmHWM"].split()[0]) / 1024
            self.samples.setdefault(label, []).append((now, rss))


def cmd_memory(args: argparse.Namespace) -> None:
    horizon = args.minutes * 60.0
    per_robot = max(1, int(horizon / 60.0 * args.tasks_per_minute / args.robots))
    scenario = random_scenario(args.robots, seed=args.seed, index=0, first_share=0.1,
                               tasks_per_robot=(per_robot, per_robot), horizon=horizon,
                               name="shift")
    memory = Memory()
    config = FleetModeConfig(time_scale=args.time_scale, timeout=3600)
    row = fleet_once(scenario, config, monitor=memory)
    print(f"{args.minutes}-minute shift ({row['end']:.0f} s simulated), {args.robots} robot "
          f"processes, {len(scenario.tasks)} tasks, time scale {args.time_scale}: lost "
          f"{len(row['lost'])}, duplicated {len(row['duplicated'])}, {row['wall']:.0f} s wall, "
          f"robot_lost events {sum(1 for e in row['events'] if e['event'] == 'robot_lost')}")
    for label in sorted(memory.samples):
        samples = [rss for _, rss in memory.samples[label]]
        quarter = max(1, len(samples) // 4)
        early, late = statistics.mean(samples[:quarter]), statistics.mean(samples[-quarter:])
        print(f"  {label}: RSS first quarter {early:.1f} MB, last quarter {late:.1f} MB, "
              f"peak {memory.peak[label]:.1f} MB")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("scenarios")
    p.add_argument("--sizes", type=int, nargs="+", default=[5, 10])
    p.add_argument("--scenarios", type=int, default=50)
    p.add_argument("--faulty", type=int, default=10)
    p.set_defaults(run=cmd_scenarios)
    p = sub.add_parser("reaction")
    p.add_argument("--robots", type=int, default=10)
    p.add_argument("--tasks", type=int, default=30)
    p.add_argument("--gap", type=float, default=20.0, help="simulated s between tasks")
    p.set_defaults(run=cmd_reaction)
    p = sub.add_parser("faults")
    p.add_argument("--robots", type=int, default=5)
    p.add_argument("--scenarios", type=int, default=3)
    p.set_defaults(run=cmd_faults)
    p = sub.add_parser("memory")
    p.add_argument("--robots", type=int, default=10)
    p.add_argument("--minutes", type=float, default=30.0)
    p.add_argument("--tasks-per-minute", type=float, default=6.0)
    p.set_defaults(run=cmd_memory)
    for name, p in sub.choices.items():
        # the comparison with in-process runs wants an epoch to last about as many simulated
        # seconds as in-process (~0.3 s): a ROS round costs wall time, which the time scale
        # multiplies, so the scenarios run near real time; the others test robustness
        p.add_argument("--time-scale", type=float, default=2.0 if name == "scenarios" else 10.0)
        p.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    args.run(args)


if __name__ == "__main__":
    main()
