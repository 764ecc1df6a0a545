#!/usr/bin/env python3
"""Robots under a flood of forged states on the state topic (issue 23).

Starts ``--robots`` robots in one process and ``test/ros_forger.py --attack flood`` in a
private network namespace, publishes ``--worlds`` worlds one after the other as a
coordinator would (signed when ``--keystore``), and prints per world whether every robot
ended as the in-process simulator does, how long it took, and what the robots dropped; then
the flood's achieved rate. The forger publishes schema-valid states under robot 2's id
(owners 999) at ``--rate`` per second from the first honest state on. ``why``: the
robots' iterations against the simulator's, peers still lost at the end (silent past the
dropout), catch-ups (rounds skipped to join neighbours ahead) and resends. Prints
figures, asserts nothing:

    .venv/bin/python scripts/bench_flood.py --rate 5000 --keystore
    .venv/bin/python scripts/bench_flood.py --rate 5000
"""

from __future__ import annotations

import argparse
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FORGER = ROOT / "test" / "ros_forger.py"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rate", type=float, default=5000.0, help="forged states per second")
    p.add_argument("--robots", type=int, default=5)
    p.add_argument("--tasks", type=int, default=60, help="tasks per world")
    p.add_argument("--worlds", type=int, default=3)
    p.add_argument("--keystore", action="store_true", help="sign the fleet")
    p.add_argument("--timeout", type=float, default=180.0, help="seconds per world")
    args = p.parse_args(argv)

    from gaca_ros.ros.runner.netns import dds_env, isolate_current_thread, isolation

    mode = isolate_current_thread()  # before rclpy: this process and the robots share it
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    from gaca_ros.wire import codec
    from gaca_ros.wire.codec import WorldMessage
    from gaca_ros.core.generate import random_world
    from gaca_ros.core.simulator import simulate
    from gaca_ros.ros.nodes import qos
    from gaca_ros.ros.protocol import topics
    from gaca_ros.ros.runner.domain import DomainLease
    from gaca_ros.ros.runner.spec import fleet_nodes
    from gaca_ros.ros.runner.supervise import start_node, stop_processes
    from gaca_ros.wire.trust import COORDINATOR_IDENTITY, Keystore, Trust, create_keystore

    with DomainLease() as lease, tempfile.TemporaryDirectory(prefix="gaca-flood-") as tmp:
        run_dir = Path(tmp)
        keys = create_keystore(run_dir / "keys", robots=args.robots) if args.keystore else None
        trust = Trust(Keystore.load(keys), COORDINATOR_IDENTITY) if keys else Trust()
        env = dds_env(lease.domain_id)
        spec, = (s for s in fleet_nodes(robots=args.robots, robots_per_process=args.robots,
                                        keystore=None if keys is None else str(keys))
                 if s.is_robot)
        robots = start_node(spec, run_dir=run_dir, env=env, isolation_=isolation("auto"))
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=lease.domain_id)
        node = rclpy.create_node("flood_coordinator", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        texts: list[str] = []
        node.create_subscription(String, topics.RESULT, lambda m: texts.append(m.data),
                                 qos.result())
        world_pub = node.create_publisher(String, topics.WORLD, qos.world())
        forger = None
        rows = []
        try:
            while world_pub.get_subscription_count() < args.robots:
                executor.spin_once(timeout_sec=0.1)
            for k in range(args.worlds):
                world = random_world(args.robots, args.tasks, seed=k, name=f"flood-{k}")
                msg = WorldMessage(f"flood:{k}", world, "gaca")
                if forger is None:  # it floods from the first honest state of world 0 on
                    (run_dir / "world.json").write_text(codec.encode_world(msg))
                    with open(run_dir / "forger.log", "wb") as log:
                        forger = subprocess.Popen(
                            [sys.executable, str(FORGER), "--attack", "flood", "--rate",
                             str(args.rate), "--seconds", "1e9", "--world",
                             str(run_dir / "world.json"), "--robots", str(args.robots),
                             "--ready", str(run_dir / "ready")],
                            env=env, cwd=run_dir, start_new_session=True, stdout=log,
                            stderr=subprocess.STDOUT)
                    while not (run_dir / "ready").exists() and forger.poll() is None:
                        time.sleep(0.1)
                started = time.monotonic()
                world_pub.publish(String(data=trust.seal(codec.encode_world(msg))))
                results = {}
                while len(results) < args.robots and \
                        time.monotonic() - started < args.timeout:
                    executor.spin_once(timeout_sec=0.1)
                    for text in texts:
                        signer, body = trust.open(text)
                        try:
                            result = codec.decode_result(body, worlds={msg.world_id: world})
                        except codec.CodecError:
                            continue
                        results[result.robot] = result
                sim = simulate(world, "gaca")
                same = len(results) == args.robots and all(
                    r.converged and r.iterations == sim.iterations and
                    list(r.route) == sim.routes[i] for i, r in results.items())
                dropped: dict[str, int] = {}
                for r in results.values():
                    for reason, n in r.counters.dropped.items():
                        dropped[reason] = dropped.get(reason, 0) + n
                counters = [r.counters for r in results.values()]
                why = {"iterations": sorted({r.iterations for r in results.values()}, key=str),
                       "simulator": sim.iterations,
                       "lost peers": sorted({p for c in counters for p in c.lost_peers}),
                       "catch-ups": sum(c.catch_ups for c in counters),
                       "resends": sum(c.resends for c in counters)}
                rows.append((msg.world_id, same, len(results), time.monotonic() - started,
                             sum(c.timeouts for c in counters), dropped, why))
        finally:
            if forger is not None:
                forger.send_signal(signal.SIGINT)
                try:
                    forger.wait(5)
                except subprocess.TimeoutExpired:
                    forger.kill()
            node.destroy_node()
            executor.shutdown()
            rclpy.try_shutdown(context=context)
            stop_processes([robots])
        flood = re.findall(r"flood: (\d+) sent in ([\d.]+) s",
                           (run_dir / "forger.log").read_text(errors="replace"))
        flooded = (robots.log_path.read_text(errors="replace").count("flooded"))
    sent, seconds = (int(flood[-1][0]), float(flood[-1][1])) if flood else (0, 0.0)
    print(f"isolation {mode}; {args.robots} robots in one process, keystore "
          f"{'yes' if args.keystore else 'no'}; flood asked {args.rate:g}/s, achieved "
          f"{sent / seconds if seconds else 0:.0f}/s ({sent} states in {seconds:.0f} s); "
          f"'flooded' lines in the robots' log: {flooded}")
    print("| world | like the simulator | results | seconds | round timeouts | dropped | why |")
    print("|---|---|---|---|---|---|---|")
    for world_id, same, count, took, timeouts, dropped, why in rows:
        print(f"| {world_id} | {'yes' if same else 'NO'} | {count} | {took:.1f} | {timeouts} "
              f"| {dropped} | {why} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
