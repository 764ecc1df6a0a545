"""Partitions of a ROS fleet (issue 23): robots cut off one another on the fleet's loopback.

A fleet-mode run, at most once, in its private namespace: robot 1 is cut off both ways for
longer than the dropout, then robot 3 talks but is not heard, then a minority (robots 0 and
4) is cut off both ways (``gaca_ros.ros.runner.cuts``: the sim, feeder and observer keep
hearing everyone, so cut-off robots keep driving). No task may be done twice, every task is
done once the cuts heal, and a task held back says so in its status. The cuts themselves are
checked first on bare processes, so a cut that cuts nothing fails here, not by luck above.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any, Sequence

import pytest

pytest.importorskip("rclpy")

from gaca_ros.core.online import OnlineSettings, random_scenario, summarize  # noqa: E402
from gaca_ros.ros.runner.domain import DomainLease  # noqa: E402
from gaca_ros.ros.runner.cuts import LoopbackCuts, cut_pairs, robot_pids  # noqa: E402
from gaca_ros.ros.runner.fleet_mode import FleetModeConfig, fleet_env, run_fleet  # noqa: E402
from gaca_ros.ros.runner.fleet_report import observed_run  # noqa: E402
from gaca_ros.ros.runner.netns import only_loopback  # noqa: E402

pytestmark = pytest.mark.skipif(not only_loopback(), reason="needs the private namespace")

#: Wall seconds after the scenario starts: (from, to, robots cut off, direction). Each cut
#: lasts longer than the dropout (2 s wall), so the others lose the robots cut off.
CUTS = ((2.0, 8.0, (1,), "both"), (10.0, 16.0, (3,), "unheard"),
        (18.0, 24.0, (0, 4), "both"))

TALKER = textwrap.dedent("""
    import sys, rclpy
    from std_msgs.msg import String
    rclpy.init()
    node = rclpy.create_node(f"talker_{sys.argv[1]}")
    pub = node.create_publisher(String, "cut_probe", 10)
    node.create_subscription(String, "cut_probe", lambda m: print(m.data, flush=True), 10)
    node.create_timer(0.1, lambda: pub.publish(String(data=sys.argv[1])))
    rclpy.spin(node)
""")


def test_cut_pairs_say_who_stops_hearing_whom():
    robots = range(4)
    assert cut_pairs({1}, robots, "unheard") == {(1, 0), (1, 2), (1, 3)}
    assert cut_pairs({1}, robots, "deaf") == {(0, 1), (2, 1), (3, 1)}
    assert cut_pairs({0, 1}, robots, "both") == {(a, b) for a in (0, 1) for b in (2, 3)} | \
        {(b, a) for a in (0, 1) for b in (2, 3)}
    with pytest.raises(ValueError, match="direction"):
        cut_pairs({1}, robots, "sideways")


def _hears(proc: subprocess.Popen, name: str, *, seconds: float, alone: int = 0) -> bool:
    """Whether ``proc`` prints ``name`` within ``seconds`` or, with ``alone``, whether it
    prints its own name ``alone`` times in a row without ``name`` in between within them
    (False then means it does not hear ``name`` any more). It prints what it hears, its own
    messages included, ten a second."""
    deadline = time.monotonic() + seconds
    own = 0
    while time.monotonic() < deadline:
        line = proc.stdout.readline().strip()
        if line == name:
            if not alone:
                return True
            own = 0
        elif alone and line == proc.args[-1]:
            own += 1
            if own >= alone:
                return False
    return bool(alone)


def test_a_cut_drops_one_direction_between_two_processes_and_heals():
    """Three processes on the fleet's environment (UDP on the loopback): a one-way cut of a
    to b silences a at b only; lifted, b hears a again."""
    with DomainLease() as lease:
        env = fleet_env(lease.domain_id, private=True)
        procs = {name: subprocess.Popen([sys.executable, "-c", TALKER, name], env=env,
                                        text=True, stdout=subprocess.PIPE,
                                        stderr=subprocess.DEVNULL)
                 for name in "abc"}
        cuts = LoopbackCuts(f"/proc/{procs['a'].pid}/ns/net")
        try:
            assert _hears(procs["b"], "a", seconds=30.0), "b never heard a before the cut"
            assert cuts.apply({(procs["a"].pid, procs["b"].pid)}) > 0
            assert not _hears(procs["b"], "a", seconds=20.0, alone=30), \
                "b still hears a through the cut"
            assert _hears(procs["c"], "a", seconds=5.0) and _hears(procs["a"], "b", seconds=5.0)
            cuts.close()
            assert _hears(procs["b"], "a", seconds=10.0), "b does not hear a after the heal"
        finally:
            cuts.close()
            for proc in procs.values():
                proc.kill()
                proc.wait()


class Partitions:
    """The run's monitor: draws :data:`CUTS` from the moment the scenario starts."""

    def __init__(self) -> None:
        self.start: float | None = None
        self.cuts: LoopbackCuts | None = None
        self.drawn: dict[int, int] = {}  # index of a cut in CUTS -> most filters drawn

    def __call__(self, live: Sequence[Any], directory: Path) -> None:
        if self.start is None:
            if not (directory / "ready.json").exists():
                return
            self.start = time.monotonic()
            sim, = (p for p in live if p.spec.label == "fleet_sim")
            self.cuts = LoopbackCuts(f"/proc/{sim.popen.pid}/ns/net")
        now = time.monotonic() - self.start
        pids = robot_pids(directory)
        active = [k for k, (begin, end, _, _) in enumerate(CUTS) if begin <= now < end]
        pairs = set().union(*(cut_pairs(CUTS[k][2], pids, CUTS[k][3]) for k in active))
        assert self.cuts is not None
        drawn = self.cuts.robots(pairs, pids)
        for k in active:
            self.drawn[k] = max(self.drawn.get(k, 0), drawn)

    def close(self) -> None:
        if self.cuts is not None:
            self.cuts.close()


@pytest.mark.slow
def test_at_most_once_no_task_is_done_twice_across_cuts_and_waiting_tasks_say_so(tmp_path):
    scenario = random_scenario(5, seed=3, tasks_per_robot=(3, 4), first_share=0.3,
                               horizon=80.0)
    path = tmp_path / "scenario.json"
    path.write_text(json.dumps(scenario.to_dict()), encoding="utf-8")
    monitor = Partitions()
    config = FleetModeConfig(time_scale=4.0, timeout=300, run_dir=tmp_path / "run",
                             settings=OnlineSettings(delivery="at_most_once"), udp=True)
    try:
        fleet = run_fleet(path, tmp_path / "out", config, monitor=monitor)
    finally:
        monitor.close()
    assert sorted(monitor.drawn) == [0, 1, 2] and min(monitor.drawn.values()) > 0
    run = observed_run(scenario, fleet.observed, "gaca")
    figures = summarize(run)
    assert figures["duplicated"] == 0
    assert figures["lost"] == [], "a task never done after the cuts healed"
    lost = {e["robot"] for e in run.events if e["event"] == "robot_lost"}
    assert {1, 3} <= lost, f"the cuts went unnoticed: robots lost {sorted(lost)}"
    told = {(e["task"], e["reason"]) for e in run.events
            if e["event"] == "waiting" and "task" in e}
    assert told <= {tuple(item) for item in fleet.observed["waiting"]}, \
        "a task waited without saying so in its status"
