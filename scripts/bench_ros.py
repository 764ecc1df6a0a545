#!/usr/bin/env python3
"""Benchmark the ROS transport against its floor: robot processes in a private namespace.

Prints figures, asserts nothing. By default 20 robot processes on 20-agent worlds of the
paper's protocol (40-80 tasks each):

    .venv/bin/python scripts/bench_ros.py --worlds 4 --algorithms gaca,cbba-minsum
    .venv/bin/python scripts/bench_ros.py --agents 50 --robots-per-process 5 --worlds 2
    .venv/bin/python scripts/bench_ros.py --worlds 3 --signed   # what signing adds

Each algorithm runs in a fleet of its own (robots + coordinator; the oracle only with
``--oracle``, since its MILP solves compete for the same cores), followed in the same
sitting by the *floor*: the same processes layout (robot count, robots per process, state
QoS, executor) exchanging messages of the algorithm's mean state size all-to-all for
``--floor-rounds`` rounds with no allocation work (:mod:`gaca_ros.ros.nodes.floor`). Every
process runs in a private network namespace (``isolation="netns"``: no namespace, no run).

Figures per algorithm: ROS == in-process (routes, costs, iterations per world), time per
round (world published -> last result, over the rounds run; median / p95 over worlds) and
its ratio to the floor's, robot CPU per robot per round (user + system of the robot
processes from ``/proc/<pid>/stat`` between the first world and the last result, over the
robots and rounds; split by thread: the executor's, which takes, decodes and checks every
received state, DDS's own, and the allocation worker's), messages, bytes and resends. The
machine's load (``uptime``) is printed beside each phase: the figures swing with it.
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
from contextlib import suppress
from pathlib import Path
from typing import Sequence

from gaca_ros.core.generate import paper_worlds
from gaca_ros.ros.runner.domain import DomainLease
from gaca_ros.ros.runner.experiment import FleetConfig, run_ros_experiment
from gaca_ros.ros.runner.spec import FleetError, NodeSpec
from gaca_ros.ros.runner.netns import dds_env, isolation
from gaca_ros.ros.runner.supervise import FleetProcess, start_node, stop_processes
from gaca_ros.service import ORACLE_LABEL, RunSettings, solve_world
from gaca_ros.wire.trust import create_keystore

_TICKS = os.sysconf("SC_CLK_TCK")


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def _load() -> str:
    return "load " + " ".join(f"{v:.2f}" for v in os.getloadavg())


def _stat_cpu(path: str) -> float | None:
    """User + system CPU seconds of the process or thread whose ``stat`` file is ``path``."""
    try:
        fields = Path(path).read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / _TICKS


#: What a robot process's threads do, by thread: the executor (rclpy spin and every
#: receive callback: decoding, checking), DDS's own threads (``dds.*``: sockets, shared
#: memory, events), and the other Python threads (the allocation worker).
THREAD_KINDS = ("executor", "dds", "worker")


def _thread_cpu(pid: int) -> dict[str, float]:
    """CPU seconds of process ``pid``'s live threads so far, per :data:`THREAD_KINDS`."""
    out = dict.fromkeys(THREAD_KINDS, 0.0)
    with suppress(OSError):
        for tid in os.listdir(f"/proc/{pid}/task"):
            try:
                comm = Path(f"/proc/{pid}/task/{tid}/comm").read_text()
            except OSError:
                continue
            cpu = _stat_cpu(f"/proc/{pid}/task/{tid}/stat")
            kind = "executor" if int(tid) == pid else \
                "dds" if comm.startswith("dds.") else "worker"
            out[kind] += cpu or 0.0
    return out


class CpuSampler:
    """The fleet monitor: samples every robot process's CPU at each poll (~10 Hz), in all
    and per :data:`THREAD_KINDS`."""

    def __init__(self) -> None:
        self.samples: dict[int, list[tuple[float, dict[str, float]]]] = {}

    def __call__(self, processes: Sequence[FleetProcess]) -> None:
        now = time.time()
        for proc in processes:
            pid = proc.popen.pid
            if proc.spec.is_robot and (cpu := _stat_cpu(f"/proc/{pid}/stat")) is not None:
                self.samples.setdefault(pid, []).append((now, {"all": cpu,
                                                               **_thread_cpu(pid)}))

    def since(self, start: float, kind: str = "all") -> float:
        """CPU seconds all robot processes used after ``start`` (epoch) until their last
        sample (``kind``: all, or one of :data:`THREAD_KINDS`)."""
        total = 0.0
        for series in self.samples.values():
            before = [cpu[kind] for t, cpu in series if t <= start]
            total += series[-1][1][kind] - (before[-1] if before else series[0][1][kind])
        return total


def _pct(values: Sequence[float], q: float) -> float:
    v = sorted(values)
    return v[min(len(v) - 1, round(q * (len(v) - 1)))]


def run_floor(*, robots: int, robots_per_process: int, payload_bytes: int, rounds: int,
              timeout: float = 600.0) -> list[dict]:
    """The floor fleet (module docstring); one figures dict per process."""
    groups = [list(range(k, min(k + robots_per_process, robots)))
              for k in range(0, robots, robots_per_process)]
    processes: list[FleetProcess] = []
    with tempfile.TemporaryDirectory(prefix="gaca-floor-") as tmp, DomainLease() as lease:
        run_dir = Path(tmp)
        iso = isolation("netns")
        try:
            env = dds_env(lease.domain_id)
            for ids in groups:
                spec = NodeSpec("floor", f"floor_{ids[0]}", {
                    "robot_ids": ids, "fleet_size": robots, "rounds": rounds,
                    "payload_bytes": payload_bytes,
                    "out_path": str(run_dir / f"floor_{ids[0]}.json")})
                processes.append(start_node(spec, run_dir=run_dir, env=env, isolation_=iso))
            deadline = time.monotonic() + timeout
            while any(p.popen.poll() is None for p in processes):
                if time.monotonic() > deadline:
                    raise FleetError(f"the floor did not finish within {timeout} s")
                time.sleep(0.2)
            failed = [p.spec.label for p in processes if p.popen.returncode != 0]
            if failed:
                raise FleetError(f"floor process(es) {failed} failed: "
                                 f"{processes[0].log_path.read_text()[-2000:]}")
            return [json.loads((run_dir / f"floor_{ids[0]}.json").read_text())
                    for ids in groups]
        finally:
            stop_processes(processes)
            iso.close()


def _same_as_in_process(records, inproc) -> int:
    """Worlds whose ROS routes, cost and iterations equal the in-process run's."""
    return sum((r.routes, r.iterations, r.converged) ==
               (inproc[r.world].routes, inproc[r.world].iterations,
                inproc[r.world].converged) and
               abs((r.cost or 0.0) - (inproc[r.world].cost or 0.0)) < 1e-9
               for r in records)


def bench_algorithm(label: str, worlds, args: argparse.Namespace, settings: RunSettings,
                    keystore: Path | None = None) -> dict[str, float]:
    """One fleet run of ``label`` and its floor; prints and returns the figures. With a
    ``keystore`` every node seals and checks what it sends and hears, and the floor (which
    does not sign) is left out."""
    labels = [label, *([ORACLE_LABEL] if args.oracle else [])]
    sampler = CpuSampler()
    load_before = _load()
    with tempfile.TemporaryDirectory(prefix="gaca-bench-") as tmp:
        out = Path(tmp) / "bench.jsonl"
        run_dir = None if args.logs is None else Path(args.logs) / label
        summary = run_ros_experiment(worlds, labels, out, FleetConfig(
            settings=settings, robots_per_process=args.robots_per_process, timeout=3600.0,
            isolation="netns", run_dir=run_dir, keystore=keystore), monitor=sampler)
    records = [r for r in summary.records if r.algorithm == label]
    inproc = {w.name: solve_world(w, label, settings) for w in worlds}
    rounds = [r.extra["ros"]["rounds"] for r in records]
    per_round = [r.seconds / max(1, n) for r, n in zip(records, rounds)]
    messages = sum(r.extra["ros"]["messages"] for r in records)
    sent_bytes = sum(r.extra["ros"]["bytes"] for r in records)
    resends = sum(r.extra["ros"]["resends"] for r in records)
    first = summary.coordinator.get("first_job_at") or 0.0
    robot_rounds = args.agents * max(1, sum(rounds))
    cpu = sampler.since(first) / robot_rounds
    split = ", ".join(f"{kind} {1e3 * sampler.since(first, kind) / robot_rounds:.1f}"
                      for kind in THREAD_KINDS)
    state_bytes = round(sent_bytes / max(1, messages))

    print(f"\n{label}{' (keystore: states sealed and checked)' if keystore else ''}: "
          f"{sum(r.converged for r in records)}/{len(records)} converged, "
          f"{_same_as_in_process(records, inproc)}/{len(records)} identical to in-process "
          f"(routes, cost, iterations); rounds run per world "
          f"{statistics.median(rounds):.0f} median; {load_before} before the fleet")
    print(f"  round (ms)       median {1e3 * statistics.median(per_round):7.1f}  p95 "
          f"{1e3 * _pct(per_round, 0.95):7.1f}   CPU per robot per round {1e3 * cpu:.1f} ms "
          f"({split})")
    print(f"  per world: messages {messages / len(records):.0f}, "
          f"{sent_bytes / len(records) / 1e3:.0f} kB ({state_bytes} B per state; "
          f"{sent_bytes / max(1, sum(rounds)) / 1e3:.0f} kB per round), resends "
          f"{resends / len(records):.1f} ({100 * resends / max(1, messages):.2f}% of messages;"
          f" by world {[r.extra['ros']['resends'] for r in records]}: the first world's "
          f"pay for DDS matching late), timeouts "
          f"{sum(r.extra['ros']['timeouts'] for r in records)}")
    print(f"  ROS wall per world {statistics.median([r.seconds for r in records]):.2f} s "
          f"median; in-process {statistics.median(r.seconds for r in inproc.values()):.3f} s;"
          f" startup {summary.startup_seconds or float('nan'):.1f} s", flush=True)

    figures = {"round_median": statistics.median(per_round),
               "round_p95": _pct(per_round, 0.95), "cpu": cpu}
    if keystore is not None:
        return figures
    load_floor = _load()
    floor = run_floor(robots=args.agents, robots_per_process=args.robots_per_process,
                      payload_bytes=state_bytes, rounds=args.floor_rounds)
    floor_round = [s for proc in floor for s in proc["round_seconds"]]
    floor_cpu = sum(p["cpu_seconds"] for p in floor) / (args.agents * args.floor_rounds)
    figures.update(floor_median=statistics.median(floor_round),
                   floor_p95=_pct(floor_round, 0.95), floor_cpu=floor_cpu)
    print(f"  floor ({args.floor_rounds} rounds of {state_bytes} B, {load_floor}): round "
          f"median {1e3 * figures['floor_median']:.1f} ms, p95 {1e3 * figures['floor_p95']:.1f}"
          f"; CPU per robot per round {1e3 * floor_cpu:.1f} ms; resends "
          f"{sum(p['resends'] for p in floor)}")
    ratio = figures["round_median"] / figures["floor_median"]
    print(f"  RATIO allocator / floor: round {ratio:.2f}x, CPU {cpu / floor_cpu:.2f}x",
          flush=True)
    return figures


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--worlds", type=int, default=4, help="worlds (default 4)")
    p.add_argument("--agents", type=int, default=20, help="agents per world (default 20)")
    p.add_argument("--algorithms", default="gaca,cbba-minsum",
                   help="comma-separated labels (default gaca,cbba-minsum)")
    p.add_argument("--robots-per-process", type=int, default=1,
                   help="robots sharing one process (default 1: one process per robot)")
    p.add_argument("--floor-rounds", type=int, default=40,
                   help="rounds of the floor run (default 40)")
    p.add_argument("--oracle", action="store_true",
                   help="also run the MILP oracle in the fleet (it competes for the CPU)")
    p.add_argument("--time-limit", type=float, default=10.0,
                   help="oracle time limit per world in seconds (default 10)")
    p.add_argument("--seed", type=int, default=0, help="world seed (default 0)")
    p.add_argument("--signed", action="store_true",
                   help="also run each algorithm with a keystore (every state sealed and "
                   "checked) and print what signing adds per round")
    p.add_argument("--logs", help="keep each fleet's parameter files and logs in "
                   "LOGS/<algorithm> (a new directory; default: not kept)")
    args = p.parse_args(argv)

    worlds = list(paper_worlds(args.worlds, sizes=(args.agents,), seed=args.seed))
    labels = [label.strip() for label in args.algorithms.split(",") if label.strip()]
    settings = RunSettings(time_limit=args.time_limit)
    processes = -(-args.agents // args.robots_per_process)
    print(f"worlds: {len(worlds)} x {args.agents} agents, tasks "
          f"{min(w.n_tasks for w in worlds)}-{max(w.n_tasks for w in worlds)}; {processes} "
          f"robot process(es) of {args.robots_per_process}; {os.cpu_count()} CPUs, {_load()}")
    signal.signal(signal.SIGTERM, _interrupt)  # stop the fleets as Ctrl-C does
    for label in labels:
        plain = bench_algorithm(label, worlds, args, settings)
        if not args.signed:
            continue
        with tempfile.TemporaryDirectory(prefix="gaca-bench-keys-") as keys:
            keystore = create_keystore(Path(keys) / "keystore", robots=args.agents)
            signed = bench_algorithm(label, worlds, args, settings, keystore=keystore)
        print(f"  SIGNING adds: CPU per robot per round "
              f"{100 * (signed['cpu'] / plain['cpu'] - 1):+.1f}% "
              f"({1e3 * plain['cpu']:.1f} -> {1e3 * signed['cpu']:.1f} ms), round median "
              f"{100 * (signed['round_median'] / plain['round_median'] - 1):+.1f}%", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
