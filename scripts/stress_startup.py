#!/usr/bin/env python3
"""Start-up stress: start robot processes, wait until each is heard, stop them; again.

Each round starts ``--robots`` robot processes at once (one robot each, as a fleet run
does) in a private network namespace with a domain of its own, waits until every robot's
node has its state publisher and subscription on the graph, and stops them all. A robot
not heard within ``--timeout`` seconds is *silent*: its process gets SIGUSR1 (every node
dumps its threads' stacks to its log, ``gaca_ros.ros.nodes.startup``), ``py-spy dump``
when installed, and its log is kept under ``--keep``. Prints how many robots were ever silent,
whether each had logged its start line, and the start times (spawn -> heard):

    .venv/bin/python scripts/stress_startup.py --rounds 200        # 4,000 starts

Exits 1 when any robot was silent. Start times swing with the machine's load (printed).
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Sequence

from gaca_ros.ros.nodes import startup
from gaca_ros.ros.protocol import topics
from gaca_ros.ros.runner.domain import DomainLease
from gaca_ros.ros.runner.spec import fleet_nodes
from gaca_ros.ros.runner.netns import dds_env, isolate_current_thread, isolation
from gaca_ros.ros.runner.supervise import FleetProcess, start_node, stop_processes

#: Seconds between two looks at the graph while robots start.
LOOK_PERIOD = 0.05
#: Seconds a silent robot's process has to write its stacks after SIGUSR1.
DUMP_WAIT = 1.0


def _load() -> str:
    return "load " + " ".join(f"{v:.2f}" for v in os.getloadavg())


def graph_view(node, name: str) -> str:
    """What the observer's graph holds of robot node ``name`` and of the state topic."""
    state = node.resolve_topic_name(topics.STATE)
    listed = name in {n for n, _ in node.get_node_names_and_namespaces()}
    writers = [i.node_name for i in node.get_publishers_info_by_topic(state)]
    readers = [i.node_name for i in node.get_subscriptions_info_by_topic(state)]
    return (f"node {'listed' if listed else 'NOT listed'}, its state writer "
            f"{'seen' if name in writers else 'NOT seen'} / reader "
            f"{'seen' if name in readers else 'NOT seen'}; state writers {len(writers)} "
            f"({sorted(set(writers) - {name})[:3]}...), readers {len(readers)}")


def dump_silent(proc: FleetProcess, keep: Path, tag: str) -> str:
    """Stacks of a silent robot's process into ``keep``; what its log says about its start."""
    os.kill(proc.popen.pid, signal.SIGUSR1)  # faulthandler: every thread into the log
    time.sleep(DUMP_WAIT)  # the handler runs in the process, asynchronously
    spy = shutil.which("py-spy") or shutil.which("py-spy", path=str(Path(sys.executable).parent))
    if spy is not None:
        dump = subprocess.run([spy, "dump", "--native", "--pid", str(proc.popen.pid)],
                              capture_output=True, text=True, timeout=60)
        (keep / f"{tag}.py-spy.txt").write_text(dump.stdout + dump.stderr, encoding="utf-8")
    shutil.copy(proc.log_path, keep / f"{tag}.log")
    text = proc.log_path.read_text(errors="replace")
    return "logged its start" if startup.START_MARK in text else "EMPTY LOG"


def run_round(specs, *, run_dir: Path, env: dict[str, str], domain_id: int, timeout: float,
              keep: Path, index: int) -> tuple[list[float], list[str]]:
    """One round: (start seconds of the robots heard, descriptions of the silent ones).

    The observer is a node of its own per round, as a fleet's coordinator is: one
    participant that had seen about 1,900 robot processes come and go (95 rounds) stopped
    discovering new ones, and every robot of the later rounds looked silent to it.
    """
    import rclpy
    from rclpy.node import Node

    from gaca_ros.ros.runtime import make_executor

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = Node("stress_startup_observer", context=context)
    executor = make_executor(context=context)
    executor.add_node(node)
    ids = [spec.parameters["robot_ids"][0] for spec in specs]
    processes: list[FleetProcess] = []
    heard_at: dict[int, float] = {}
    silent: list[str] = []
    iso = isolation("auto")
    try:
        spawned = time.monotonic()
        for spec in specs:
            processes.append(start_node(spec, run_dir=run_dir, env=env, isolation_=iso))
        while len(heard_at) < len(specs) and time.monotonic() - spawned < timeout:
            executor.spin_once(timeout_sec=LOOK_PERIOD)
            now = time.monotonic()
            for robot in startup.robots_heard(node).intersection(ids) - set(heard_at):
                heard_at[robot] = now - spawned
            for proc in processes:
                if proc.popen.poll() is not None:
                    raise RuntimeError(f"{proc.spec.label} exited with {proc.popen.returncode}"
                                       f" at start-up; see {proc.log_path}")
        for proc, robot in zip(processes, ids):
            if robot not in heard_at:
                tag = f"round{index}-{proc.spec.label}"
                silent.append(f"round {index}: {proc.spec.label} (pid {proc.popen.pid}) "
                              f"{dump_silent(proc, keep, tag)}; graph: "
                              f"{graph_view(node, proc.spec.label)}; see {keep / tag}.log")
    finally:
        stop_processes(processes)
        iso.close()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return list(heard_at.values()), silent


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=200)
    parser.add_argument("--robots", type=int, default=20)
    parser.add_argument("--timeout", type=float, default=60.0,
                        help="seconds after which a robot not heard is silent")
    parser.add_argument("--keep", type=Path, default=None,
                        help="where silent robots' logs and stacks go (default: a temp dir)")
    args = parser.parse_args(argv)
    if args.rounds < 1 or args.robots < 1 or args.timeout <= 0:
        parser.error("--rounds, --robots and --timeout must be positive")
    keep = args.keep or Path(tempfile.mkdtemp(prefix="gaca-stress-"))
    keep.mkdir(parents=True, exist_ok=True)
    where = isolate_current_thread()  # this process and every robot: a private loopback
    starts: list[float] = []
    silent: list[str] = []
    began = time.monotonic()
    with DomainLease() as lease, tempfile.TemporaryDirectory(prefix="gaca-stress-") as tmp:
        env = dds_env(lease.domain_id)
        os.environ.update({k: v for k, v in env.items() if k.startswith(("ROS_", "RMW_"))})
        specs = [s for s in fleet_nodes(robots=args.robots) if s.is_robot]
        print(f"{args.rounds} round(s) of {args.robots} robot processes, isolation {where}, "
              f"domain {lease.domain_id}, {_load()}", flush=True)
        try:
            for index in range(1, args.rounds + 1):
                run_dir = Path(tmp) / f"round{index}"
                run_dir.mkdir()
                times, quiet = run_round(specs, run_dir=run_dir, env=env,
                                         domain_id=lease.domain_id, timeout=args.timeout,
                                         keep=keep, index=index)
                shutil.rmtree(run_dir, ignore_errors=True)
                starts += times
                silent += quiet
                for line in quiet:
                    print(f"SILENT {line}", flush=True)
                if index % 10 == 0 or index == args.rounds:
                    print(f"round {index}: {len(starts)} heard, {len(silent)} silent, "
                          f"slowest {max(starts, default=0.0):.2f} s, {_load()}", flush=True)
        except KeyboardInterrupt:  # Ctrl-C: the figures of the rounds run so far
            print(f"interrupted after {len(starts) + len(silent)} starts", flush=True)
    ordered = sorted(starts)
    p95 = ordered[int(0.95 * (len(ordered) - 1))] if ordered else 0.0
    print(f"starts {len(starts) + len(silent)}, silent {len(silent)}, start s median "
          f"{statistics.median(ordered) if ordered else 0.0:.2f} / p95 {p95:.2f} / slowest "
          f"{max(ordered, default=0.0):.2f}, {time.monotonic() - began:.0f} s, {_load()}")
    if silent:
        print(f"silent robots' logs and stacks: {keep}")
    return 1 if silent else 0


if __name__ == "__main__":
    sys.exit(main())
