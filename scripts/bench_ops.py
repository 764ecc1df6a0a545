#!/usr/bin/env python3
"""Operating a serving fleet: issue 21's targets, measured against ``gaca fleet --serve``.

One serving fleet (``--robots`` robot processes, signed, ``--time-scale``) runs in this
script's private network namespace on a leased domain, with a :class:`FleetClient` and the
dashboard's server in this process. Figures only, no pass/fail (this machine's speed
swings 2x and other work shares its two cores; the load average is printed):

* ``assigned``: wall seconds from ``submit`` to the first ``assigned`` word, tasks one at a
  time to an idle fleet (median, p95), and whether a robot with the capability did it;
* ``burst``: ``--burst`` tasks submitted over ``--burst-seconds``: done, lost, duplicated;
* ``cancel``: a task cancelled before a robot reaches it: never done;
* ``drain``: a robot drained (reassign) while it holds tasks: its tasks done by others, once;
* ``dashboard``: wall seconds from submit to the task in ``/api/snapshot`` (the page polls
  it every 250 ms, so add up to that).

    .venv/bin/python scripts/bench_ops.py --robots 10 --tasks 20 --burst 200
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any, Callable

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gaca_ros.ros.runner.netns import isolate_current_thread  # noqa: E402

SIDE = 50.0


def wait(what: str, done: Callable[[], Any], seconds: float) -> Any:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        value = done()
        if value:
            return value
        time.sleep(0.02)
    raise TimeoutError(f"{what} not within {seconds} s")


def pct(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(round(q * (len(ordered) - 1))))]


def scenario(robots: int, lift: bool) -> dict[str, Any]:
    """Robots on a grid over the square; with ``lift``, robot 0 alone has 'lift' (every
    epoch is then a heterogeneous one)."""
    side = int(robots ** 0.5 + 0.999)
    return {"name": "ops", "speed": 1.0,
            "robots": [{"id": i, "start": [SIDE * (i % side) / side, SIDE * (i // side) / side],
                        **({"capabilities": ["lift"]} if lift and i == 0 else {})}
                       for i in range(robots)],
            "tasks": [{"id": "warmup", "position": [1.0, 1.0], "release": 0.0}]}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robots", type=int, default=10)
    parser.add_argument("--tasks", type=int, default=20, help="tasks of the assigned figure")
    parser.add_argument("--burst", type=int, default=200)
    parser.add_argument("--burst-seconds", type=float, default=10.0)
    parser.add_argument("--time-scale", type=float, default=10.0)
    parser.add_argument("--lift", action="store_true",
                        help="robot 0 has 'lift' and every fifth task requires it")
    args = parser.parse_args()
    print(f"isolation {isolate_current_thread()}, load {os.getloadavg()}", flush=True)

    import random

    from gaca_ros.client import FleetClient
    from gaca_ros.ros.runner.domain import DomainLease
    from gaca_ros.wire.trust import create_keystore

    rng = random.Random(0)
    tmp = Path(tempfile.mkdtemp(prefix="gaca-bench-ops-"))
    (tmp / "scenario.json").write_text(json.dumps(scenario(args.robots, args.lift)))
    keys = create_keystore(tmp / "keys", robots=args.robots)
    with DomainLease() as lease:
        env = {**os.environ, "ROS_DOMAIN_ID": str(lease.domain_id), "GACA_KEYSTORE": str(keys)}
        fleet = subprocess.Popen(
            [str(Path(sys.executable).parent / "gaca"), "fleet", str(tmp / "scenario.json"),
             "--out", str(tmp / "out"), "--serve", "--time-scale", str(args.time_scale),
             "--keep-logs", str(tmp / "logs")],
            env=env, stdout=subprocess.PIPE, stderr=open(tmp / "fleet.err", "w"), text=True)
        try:
            started = time.monotonic()
            print(f"fleet: {fleet.stdout.readline().strip()} after "
                  f"{time.monotonic() - started:.1f} s", flush=True)
            client = FleetClient(domain=lease.domain_id, keystore=keys)
            client.settle(120)
            print(f"{len(client.robots())} robots heard", flush=True)
            figures(client, args, rng, lease.domain_id, keys)
            client.close()
        finally:
            fleet.send_signal(signal.SIGTERM)
            fleet.wait(timeout=300)
    summary = json.loads((tmp / "out" / "summary.json").read_text())
    print(f"whole run (the observer's count): {summary['tasks']} tasks, "
          f"{summary['done']} done, {len(summary['lost'])} not done when stopped, "
          f"{summary['duplicated']} duplicated, {len(summary['cancelled'])} cancelled")
    print(f"load at the end {os.getloadavg()}; fleet files in {tmp}")
    return 0


def figures(client: Any, args: argparse.Namespace, rng: Any, domain: int, keys: Path) -> None:
    from gaca_ros.dashboard.server import DashboardServer

    def point() -> tuple[float, float]:
        return (rng.uniform(0, SIDE), rng.uniform(0, SIDE))

    latencies, capable = [], 0
    for k in range(args.tasks):
        needs = ["lift"] if args.lift and k % 5 == 0 else []
        sent = time.monotonic()
        future = client.submit_async(point(), requires=needs)
        handle = wait("the confirmation", lambda f=future: f.done() and f.result(), 60)
        wait("assigned", lambda h=handle: h.status() and h.status().status in (
            "assigned", "active", "done"), 60)
        latencies.append(time.monotonic() - sent)
        final = handle.wait(timeout=300)
        capable += bool(needs) and final.robot == 0
        time.sleep(0.5)
    lift = (f"'lift' tasks done by the lift robot: {capable}/{len(range(0, args.tasks, 5))}; "
            if args.lift else "")
    print(f"assigned: {len(latencies)} tasks, median {statistics.median(latencies):.3f} s, "
          f"p95 {pct(latencies, 0.95):.3f} s, max {max(latencies):.3f} s; {lift}"
          f"load {os.getloadavg()[0]:.1f}", flush=True)

    gap = args.burst_seconds / args.burst
    began = time.monotonic()
    futures = []
    for _ in range(args.burst):
        futures.append(client.submit_async(point()))
        time.sleep(max(0.0, began + gap * len(futures) - time.monotonic()))
    sent = time.monotonic() - began
    ids = [wait("confirmations", lambda f=f: f.done() and f.result(), 120).id for f in futures]
    finals = [client.wait(i, timeout=600) for i in ids]
    done = sum(f.status == "done" for f in finals)
    print(f"burst: {len(ids)} tasks submitted in {sent:.1f} s, {done} done, "
          f"{len(ids) - done} lost, all done {time.monotonic() - began:.1f} s after the "
          f"first; load {os.getloadavg()[0]:.1f}", flush=True)

    far = client.submit((SIDE * 3, SIDE * 3), timeout=60)
    cancelled = client.cancel(far.id, timeout=60)
    time.sleep(5)
    print(f"cancel: status {cancelled.status}, later {far.status().status} (never done: "
          f"{far.status().status != 'done'})", flush=True)

    chain = [client.submit((SIDE * 0.9, SIDE * 0.1 * k), timeout=60) for k in range(8)]
    time.sleep(1.0)
    holding = {r.id: len(r.route) for r in client.robots()}
    victim = max(holding, key=lambda r: (holding[r], r))
    try:
        drained = client.drain(victim, "reassign", timeout=60)
    except TimeoutError as exc:
        print(f"drain: robot {victim} never said it drains ({exc}); it is "
              f"{ {r.id: r for r in client.robots()}[victim].line()}", flush=True)
        return
    finals = [h.wait(timeout=600) for h in chain]
    after = [f for f in finals if f.robot == victim and f.finish > drained.time]
    print(f"drain: robot {victim} held {holding[victim]} task(s) when drained; {len(chain)} "
          f"tasks, {sum(f.status == 'done' for f in finals)} done, by robot {victim} after "
          f"the drain: {len(after)}", flush=True)
    client.resume(victim, timeout=60)

    with DashboardServer(domain=domain, port=8791, keystore=keys) as board:
        board.client.settle(60)
        delays = []
        for _ in range(10):
            sent = time.monotonic()
            handle = client.submit(point(), timeout=60)

            def shown(task: str = handle.id) -> bool:
                with urllib.request.urlopen(f"{board.url}api/snapshot", timeout=10) as reply:
                    return any(t["id"] == task for t in json.loads(reply.read())["tasks"])

            wait("the dashboard", shown, 60)
            delays.append(time.monotonic() - sent)
        print(f"dashboard: a submitted task in the snapshot after median "
              f"{statistics.median(delays):.3f} s, max {max(delays):.3f} s (+ <= 0.25 s page "
              f"poll)", flush=True)


if __name__ == "__main__":
    sys.exit(main())
