#!/usr/bin/env python3
"""A robot's resident memory before and after oversized messages (issue 12, case 9).

Starts one robot process and this script's publisher in a private network namespace (as
the test session does), hands the robot a world, then publishes ``--count`` state messages
of ``--mb`` MB each (over the robot's 8 MB limit, so each is dropped as ``size``) and prints
the robot's VmRSS before, right after, and ``--settle`` seconds later, and where the
resident memory sits (``/proc/PID/smaps``: the main heap, anonymous mappings - glibc's
thread arenas and large ``mmap`` chunks -, Fast DDS's shared-memory segments, files).
``--robot-env NAME=VALUE`` sets a variable in the robot's environment only (glibc's
``MALLOC_*`` tunables, a Fast DDS profile), to see what changes it. Prints figures, asserts
nothing:

    .venv/bin/python scripts/bench_oversized.py --mb 20 --count 3
    .venv/bin/python scripts/bench_oversized.py --mb 20 --count 3 --without-memory-env
    .venv/bin/python scripts/bench_oversized.py --between-worlds
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _where(pid: int) -> dict[str, float]:
    """Resident MB of ``pid`` by kind of mapping; anonymous mappings of 1 MB or more
    (thread arenas are 64 MB reservations, a large malloc is its own mapping) by size."""
    kinds: dict[str, float] = {}
    name = ""
    for line in Path(f"/proc/{pid}/smaps").read_text().splitlines():
        fields = line.split()
        if "-" in fields[0] and len(fields) >= 5:  # a mapping's header line
            start, end = (int(x, 16) for x in fields[0].split("-"))
            path = fields[5] if len(fields) > 5 else ""
            size = (end - start) / 2**20
            name = ("heap" if path == "[heap]" else
                    "shm" if path.startswith("/dev/shm") else
                    f"anon {size:.0f} MB" if not path and size >= 1 else
                    "anon small" if not path or path.startswith("[") else "files")
        elif fields[0] == "Rss:":
            kinds[name] = kinds.get(name, 0.0) + int(fields[1]) / 1024
    return kinds


def _show(kinds: dict[str, float]) -> str:
    return ", ".join(f"{k} {v:.0f}" for k, v in sorted(kinds.items(), key=lambda kv: -kv[1])
                     if v >= 0.5)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--mb", type=float, default=20.0, help="size of each message (MB)")
    p.add_argument("--count", type=int, default=3, help="oversized messages (default 3)")
    p.add_argument("--settle", type=float, default=5.0, help="seconds to wait after them")
    p.add_argument("--robot-env", action="append", default=[], metavar="NAME=VALUE",
                   help="an environment variable for the robot process (repeatable)")
    p.add_argument("--without-memory-env", action="store_true",
                   help="leave out gaca_ros.ros.runner.memory's variables (the robot as before)")
    p.add_argument("--between-worlds", action="store_true",
                   help="send no world first: the robot is idle, between two worlds")
    args = p.parse_args(argv)
    robot_env = dict(item.split("=", 1) for item in args.robot_env)

    from gaca_ros.ros.runner.netns import dds_env, isolate_current_thread, isolation

    mode = isolate_current_thread()  # before rclpy: this process and the robot share it
    import rclpy
    from std_msgs.msg import String

    from gaca_ros.wire import codec
    from gaca_ros.wire.codec import WorldMessage
    from gaca_ros.core.generate import random_world
    from gaca_ros.ros.protocol import params, topics
    from gaca_ros.ros.nodes import qos
    from gaca_ros.ros.runner.domain import DomainLease
    from gaca_ros.ros.runner.spec import NodeSpec
    from gaca_ros.ros.runner.memory import memory_env
    from gaca_ros.ros.runner.supervise import start_node, stop_processes

    with DomainLease() as lease, tempfile.TemporaryDirectory(prefix="gaca-oversized-") as tmp:
        spec = NodeSpec("robot", "robot_0", params.merged(params.ROBOT, {"robot_ids": [0]}))
        env = dds_env(lease.domain_id)
        if args.without_memory_env:
            for name in memory_env({}):
                env.pop(name, None)
        robot = start_node(spec, run_dir=Path(tmp), env=env | robot_env,
                           isolation_=isolation("auto"))
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=lease.domain_id)
        node = rclpy.create_node("oversized", context=context)
        try:
            world_pub = node.create_publisher(String, topics.WORLD, qos.world())
            state_pub = node.create_publisher(String, topics.STATE, qos.state(20))
            while state_pub.get_subscription_count() < 1:
                time.sleep(0.1)
            if not args.between_worlds:  # a 3-robot world the others never join: the
                world_pub.publish(String(data=codec.encode_world(WorldMessage(  # robot waits
                    "oversized:1", random_world(3, 6, seed=0), "cbba"))))  # in it
            time.sleep(3.0)
            before, before_map = _rss_mb(robot.popen.pid), _where(robot.popen.pid)
            blob = String(data='{"kind":"state","pad":"' + "x" * int(args.mb * 1e6) + '"}')
            for _ in range(args.count):
                state_pub.publish(blob)
                time.sleep(1.0)
            after = _rss_mb(robot.popen.pid)
            time.sleep(args.settle)
            settled, settled_map = _rss_mb(robot.popen.pid), _where(robot.popen.pid)
            dropped = "dropped a state message (size" in robot.log_path.read_text()
        finally:
            node.destroy_node()
            rclpy.try_shutdown(context=context)
            stop_processes([robot])
    how = [*args.robot_env, *(["without memory env"] if args.without_memory_env else []),
           *(["between worlds"] if args.between_worlds else [])]
    print(f"isolation {mode}{' ' + ', '.join(how) if how else ''}; "
          f"robot VmRSS: before {before:.0f} MB, after {args.count} x "
          f"{args.mb:g} MB messages {after:.0f} MB, {args.settle:g} s later {settled:.0f} MB "
          f"(+{settled - before:.0f} MB); the robot "
          f"{'logged' if dropped else 'did NOT log'} dropping one as size")
    print(f"  resident MB before:  {_show(before_map)}")
    print(f"  resident MB settled: {_show(settled_map)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
