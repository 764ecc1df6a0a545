#!/usr/bin/env python3
"""A simulated shift of a fleet under faults: what each delivery semantics does (issue 23).

``--robots`` robot processes (one each) run ``gaca fleet``'s fleet in its private network
namespace, with tasks streaming in over a shift of ``--shift`` simulated seconds, time-scaled
so that the run takes about ``--minutes`` wall minutes. While it runs, at random wall times
in the first 75 % of the shift, the script SIGKILLs robot processes and restarts them
``--down`` wall seconds later (same id, same parameters, no memory), SIGSTOPs others for
``--down`` seconds, cuts single robots off the others (two-way ``cut``, ``unheard``: it talks
but is not heard, ``deaf``: it hears nobody but is heard) and a ``minority`` of them two-way,
and drops a tenth of all traffic (``loss``, in bursts of a monitor tick) for ``--down``
seconds. Cuts and loss are drawn on the namespace's loopback (``gaca_ros.ros.runner.cuts``:
the sim, feeder and observer keep hearing everyone). Then it prints the faults injected and,
per ``--delivery``, the outcomes: tasks done, done twice, never done, the waiting events and
task statuses by reason. Prints figures, asserts nothing; needs root (namespaces, tc).

    .venv/bin/python scripts/chaos_fleet.py --minutes 3 --delivery at_most_once
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gaca_ros.core.online import OnlineSettings, random_scenario, summarize  # noqa: E402
from gaca_ros.core.online.delivery import DELIVERIES  # noqa: E402
from gaca_ros.ros.runner.cuts import LoopbackCuts, cut_pairs, robot_pids  # noqa: E402

#: The faults that cut robots off, and their direction for ``cut_pairs``.
CUTS = {"cut": "both", "unheard": "unheard", "deaf": "deaf", "minority": "both"}
#: Fault kinds: (the option giving how many a run draws, that number by default).
KINDS = {"kill": ("kills", 3), "stop": ("stops", 3), "loss": ("losses", 2),
         "cut": ("cuts", 2), "unheard": ("unheard", 1), "deaf": ("deaf", 1),
         "minority": ("minorities", 1)}
#: Share of the monitor's ticks in which a ``loss`` fault drops every datagram.
LOSS = 0.1


@dataclass(order=True)
class Fault:
    """One fault: at wall second ``at`` of the run, ``kind`` on ``robots`` for ``down`` s."""

    at: float
    kind: str  # kill (then restart), stop (then continue), loss, or one of CUTS
    robots: tuple[int, ...]
    down: float
    done: bool = field(default=False, compare=False)


def plan(rng: random.Random, robots: int, wall: float, *, counts: dict[str, int],
         down: float) -> list[Fault]:
    """Fault times uniform in [10 %, 75 %] of the run; robots at random (a minority: the
    largest group without a quorum, ``(robots - 1) // 2``)."""
    faults = []
    for kind, count in counts.items():
        size = (robots - 1) // 2 if kind == "minority" else 0 if kind == "loss" else 1
        for _ in range(count):
            faults.append(Fault(rng.uniform(0.1, 0.75) * wall, kind,
                                tuple(sorted(rng.sample(range(robots), size))), down))
    return sorted(faults)


class Chaos:
    """The run's monitor (called about 10 times a second): injects the planned faults."""

    def __init__(self, faults: list[Fault], rng: random.Random) -> None:
        self.faults, self.rng = faults, rng
        self.started = time.monotonic()
        self.undo: list[tuple[float, str, Any]] = []  # (wall second, fault kind, action)
        self.restarted: dict[int, subprocess.Popen] = {}  # robot -> its restarted process
        self.active: list[tuple[float, Fault]] = []  # (until, fault): cuts and loss
        self.log: list[str] = []
        self.robots: set[int] = set()
        self._net: str | None = None  # /proc/<sim pid>/ns/net
        self._cuts: LoopbackCuts | None = None

    def __call__(self, live: Sequence[Any], directory: Path) -> None:
        now = time.monotonic() - self.started
        if self._net is None:
            sim = [p for p in live if p.spec.label == "fleet_sim"]
            if not sim:
                return
            self._net = f"/proc/{sim[0].popen.pid}/ns/net"
            self._cuts = LoopbackCuts(self._net)
        pids = robot_pids(directory)
        if not pids:
            return
        self.robots |= pids.keys()
        pids.update({robot: proc.pid for robot, proc in self.restarted.items()})
        for undo in [u for u in self.undo if u[0] <= now]:
            self.undo.remove(undo)
            undo[2]()
        for fault in self.faults:
            if fault.done or fault.at > now:
                continue
            fault.done = True
            pid = pids.get(fault.robots[0]) if fault.robots else None
            if fault.kind == "stop" and pid is not None:
                os.kill(pid, signal.SIGSTOP)
                self.undo.append((now + fault.down, "stop",
                                  lambda p=pid: os.kill(p, signal.SIGCONT)))
            elif fault.kind == "kill" and pid is not None:
                argv, env = self._command(pid)
                os.kill(pid, signal.SIGKILL)
                self.undo.append((now + fault.down, "kill",
                                  lambda r=fault.robots[0], a=argv, e=env: self._start(r, a, e)))
            elif fault.kind not in ("stop", "kill"):
                self.active.append((now + fault.down, fault))
            what = f"robots {list(fault.robots)}" if fault.robots else "every link"
            self.log.append(f"{now:7.1f} s  {fault.kind:<8} {what} for {fault.down:.0f} s")
        self.active = [(until, f) for until, f in self.active if until > now]
        cut = set().union(*(cut_pairs(f.robots, self.robots, CUTS[f.kind])
                            for _, f in self.active if f.kind in CUTS))
        lossy = any(f.kind == "loss" for _, f in self.active)
        assert self._cuts is not None
        self._cuts.robots(cut, pids, blackout=lossy and self.rng.random() < LOSS)

    def _command(self, pid: int) -> tuple[list[str], dict[str, str]]:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().rstrip(b"\0").split(b"\0")
        env = dict(item.split(b"=", 1) for item in
                   Path(f"/proc/{pid}/environ").read_bytes().rstrip(b"\0").split(b"\0")
                   if b"=" in item)
        return ([a.decode() for a in argv],
                {k.decode(): v.decode() for k, v in env.items()})

    def _start(self, robot: int, argv: list[str], env: dict[str, str]) -> None:
        assert self._net is not None
        self.restarted[robot] = subprocess.Popen(["nsenter", f"--net={self._net}", "--", *argv],
                                                 env=env, stdout=subprocess.DEVNULL,
                                                 stderr=subprocess.DEVNULL)

    def stop(self) -> None:
        """Stop what this script started, continue what it stopped, lift the cuts."""
        if self._cuts is not None:
            self._cuts.close()
        for _, kind, action in self.undo:
            if kind != "kill":  # a restart still due is not made at teardown
                try:
                    action()
                except OSError:
                    pass
        for proc in self.restarted.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in self.restarted.values():
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()


def run_shift(args: argparse.Namespace, delivery: str, out: Path) -> dict[str, Any]:
    from gaca_ros.ros.runner.fleet_mode import FleetModeConfig, run_fleet
    from gaca_ros.ros.runner.fleet_report import observed_run

    rng = random.Random(args.seed)
    scenario = random_scenario(args.robots, seed=args.seed, first_share=0.2,
                               tasks_per_robot=(args.tasks, args.tasks + 1),
                               horizon=0.75 * args.shift)
    path = out / f"{delivery}-scenario.json"
    path.write_text(json.dumps(scenario.to_dict()), encoding="utf-8")
    wall = args.minutes * 60.0
    faults = plan(rng, args.robots, wall, down=args.down,
                  counts={kind: getattr(args, option) for kind, (option, _) in KINDS.items()})
    chaos = Chaos(faults, rng)
    config = FleetModeConfig(time_scale=args.shift / wall, timeout=wall * 3,
                             deadline=args.shift, settings=OnlineSettings(delivery=delivery),
                             udp=True)
    try:
        fleet = run_fleet(path, out / delivery, config, monitor=chaos, progress=sys.stderr)
    finally:
        chaos.stop()
    run = observed_run(scenario, fleet.observed, "gaca")
    figures = summarize(run)
    waits = Counter(e.get("reason", "?") for e in run.events if e["event"] == "waiting")
    noticed = Counter(e["event"] for e in run.events if e["event"] in ("robot_lost", "silent"))
    statuses = Counter(reason for _, reason in fleet.observed.get("waiting", ()))
    return {"delivery": delivery, "faults": chaos.log, "tasks": figures["tasks"],
            "done": figures["done"], "twice": figures["duplicated"],
            "undone": len(figures["lost"]), "waiting": dict(waits), "noticed": dict(noticed),
            "statuses": dict(statuses),
            "wall": round(fleet.seconds, 1), "scale": round(args.shift / wall, 2),
            "load": os.getloadavg()[0]}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--robots", type=int, default=10)
    p.add_argument("--shift", type=float, default=1800.0, help="simulated seconds")
    p.add_argument("--minutes", type=float, default=10.0, help="wall minutes of the run")
    p.add_argument("--tasks", type=int, default=6, help="tasks per robot over the shift")
    p.add_argument("--delivery", choices=(*DELIVERIES, "both"), default="both")
    for kind, (option, count) in KINDS.items():
        p.add_argument(f"--{option}", type=int, default=count, help=f"{kind} faults")
    p.add_argument("--down", type=float, default=6.0, help="wall seconds a fault lasts")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None, help="keep the runs here")
    args = p.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="gaca-chaos-"))
    out.mkdir(parents=True, exist_ok=True)
    semantics = DELIVERIES if args.delivery == "both" else (args.delivery,)
    rows = [run_shift(args, delivery, out) for delivery in semantics]
    for row in rows:
        print(f"\n{row['delivery']}: {len(row['faults'])} faults, shift {args.shift:.0f} s "
              f"at x{row['scale']} in {row['wall']} s wall (load {row['load']:.1f})")
        for line in row["faults"]:
            print("  " + line)
    print(f"\n{'delivery':<14} {'tasks':>5} {'done':>5} {'twice':>5} {'undone':>6}  "
          "waiting events; tasks with a waiting status; robots lost / silent")
    for row in rows:
        print(f"{row['delivery']:<14} {row['tasks']:>5} {row['done']:>5} {row['twice']:>5} "
              f"{row['undone']:>6}  {row['waiting']}; {row['statuses']}; {row['noticed']}")
    print(f"runs in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
