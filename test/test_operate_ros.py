"""Operating a serving fleet end to end: ``gaca fleet --serve`` with the CLI and the client.

The serving fleet runs in the test session's private network namespace (conftest) on the
session's leased domain, so the CLI processes and the in-process ``FleetClient`` reach it
exactly as a shell beside it would. One signed fleet (``$GACA_KEYSTORE``) is shared by the
module; an unsigned fleet checks the keystore-off path.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from collections import Counter
from pathlib import Path
from typing import Any, Iterator

import pytest

pytest.importorskip("rclpy")

from fleet_nodes import signed_fleet_robot  # noqa: E402

from gaca_ros.ros.runner.domain import DomainLease  # noqa: E402
from gaca_ros.wire.trust import create_keystore  # noqa: E402

slow = pytest.mark.slow
GACA = str(Path(sys.executable).parent / "gaca")
ROBOTS = [[0.0, 0.0], [20.0, 0.0], [0.0, 20.0], [20.0, 20.0]]
SCENARIO = {"name": "serve", "speed": 1.0,
            "robots": [{"id": i, "start": p, **({"capabilities": ["lift"]} if i == 3 else {})}
                       for i, p in enumerate(ROBOTS)],
            "tasks": [{"id": "s0", "position": [2.0, 2.0], "release": 0.0},
                      {"id": "s1", "position": [18.0, 18.0], "release": 0.0}]}


class Serving:
    """A ``gaca fleet --serve`` process and the environment that reaches it."""

    def __init__(self, tmp: Path, domain: int, keystore: Path | None) -> None:
        self.tmp, self.domain, self.keystore = tmp, domain, keystore
        (tmp / "scenario.json").write_text(json.dumps(SCENARIO))
        self.env = {**os.environ, "ROS_DOMAIN_ID": str(domain)}
        self.env.pop("GACA_KEYSTORE", None)
        if keystore is not None:
            self.env["GACA_KEYSTORE"] = str(keystore)
        self.proc = subprocess.Popen(
            [GACA, "fleet", str(tmp / "scenario.json"), "--out", str(tmp / "out"), "--serve",
             "--time-scale", "10"], env=self.env, stdout=subprocess.PIPE,
            stderr=open(tmp / "fleet.err", "w"), text=True)
        self.ready = self._ready_line()

    def _ready_line(self) -> dict[str, Any]:
        box: list[str] = []
        reader = threading.Thread(target=lambda: box.append(self.proc.stdout.readline()),
                                  daemon=True)
        reader.start()
        reader.join(timeout=180)
        assert box and box[0], f"no ready line; see {self.tmp / 'fleet.err'}"
        return json.loads(box[0])

    def gaca(self, *args: str, env: dict[str, str] | None = None
             ) -> subprocess.CompletedProcess[str]:
        return subprocess.run([GACA, *args], env=env or self.env, capture_output=True,
                              text=True, timeout=180, check=False)

    def lines(self, *args: str) -> list[dict[str, Any]]:
        done = self.gaca(*args)
        assert done.returncode == 0, (args, done.stdout, done.stderr)
        return [json.loads(line) for line in done.stdout.splitlines()]

    def stop(self) -> int:
        self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout=120)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()


@pytest.fixture(scope="module")
def signed(tmp_path_factory: pytest.TempPathFactory, ros_domain_id: int) -> Iterator[Serving]:
    tmp = tmp_path_factory.mktemp("serve")
    keys = create_keystore(tmp / "keys", robots=len(ROBOTS))
    fleet = Serving(tmp, ros_domain_id, keys)
    try:
        yield fleet
    finally:
        fleet.stop()  # a no-op after the test of the exit


@pytest.fixture(scope="module")
def client(signed: Serving) -> Iterator[Any]:
    from gaca_ros.client import FleetClient

    with FleetClient(domain=signed.domain, keystore=signed.keystore) as fleet_client:
        fleet_client.wait_for_fleet(60)
        yield fleet_client


@slow
def test_a_serving_fleet_says_it_is_ready_on_the_callers_domain(signed):
    assert signed.ready == {"ready": True, "domain": signed.domain}
    robots = signed.lines("robots")
    assert [r["id"] for r in robots] == [0, 1, 2, 3]
    assert all(r["state"] == "active" and len(r["pose"]) == 2 for r in robots)
    assert [r["capabilities"] for r in robots] == [[], [], [], ["lift"]]


@slow
def test_submit_wait_and_status_from_the_shell(signed):
    (line,) = signed.lines("task", "submit", "--position", "19", "1", "0", "--id", "cli-1")
    assert line == {"id": "cli-1"}
    (final,) = signed.lines("task", "wait", "cli-1", "--timeout", "120")
    assert final["status"] == "done" and final["robot"] == 1  # the nearest robot
    assert final["finish"] is not None and set(final) == {
        "id", "status", "robot", "expected_finish", "finish"}
    statuses = {s["id"]: s for s in signed.lines("task", "status")}
    assert statuses["cli-1"] == final and {"s0", "s1"} <= set(statuses)
    assert signed.lines("task", "status", "cli-1") == [final]


@slow
def test_a_task_that_needs_a_capability_goes_to_a_robot_that_has_it(signed, client):
    (line,) = signed.lines("task", "submit", "--position", "1", "2", "--requires", "lift")
    (final,) = signed.lines("task", "wait", line["id"], "--timeout", "120")
    assert (final["status"], final["robot"]) == ("done", 3)  # robot 0 is next to it
    nobody = client.submit((2.0, 2.0), requires=["fly"], timeout=60)
    deadline = time.monotonic() + 120
    while handle_status(nobody) != "unassignable" and time.monotonic() < deadline:
        time.sleep(0.2)
    (line,) = signed.lines("task", "status", nobody.id)
    assert line["status"] == "unassignable" and line["robot"] is None


def handle_status(handle: Any) -> str | None:
    info = handle.status()
    return None if info is None else info.status


@slow
def test_a_pinned_task_is_done_by_its_robot(signed):
    (line,) = signed.lines("task", "submit", "--position", "1", "1", "--robot", "3")
    (final,) = signed.lines("task", "wait", line["id"], "--timeout", "120")
    assert (final["status"], final["robot"]) == ("done", 3)  # robot 0 was next to it


@slow
def test_a_task_cancelled_before_the_robot_arrives_is_never_done(signed, client):
    handle = client.submit((60.0, 60.0), timeout=60)  # minutes away at this speed
    assert client.cancel(handle.id, timeout=60).status == "cancelled"
    assert handle.wait(timeout=60).status == "cancelled"
    later = client.submit((1.0, 19.0), timeout=60)  # a task after it: the fleet went on
    assert later.wait(timeout=120).status == "done"
    assert not [e for e in client.view.events if e.get("event") == "done"
                and e.get("task") == handle.id]


@slow
def test_drain_reassign_gives_every_task_to_others_each_done_once(signed, client):
    # a chain beside robot 1 (at 20, 0), seconds of driving: it holds some when drained
    ids = [client.submit((24.0 + 4 * k, 2.0 * k), timeout=60).id for k in range(5)]
    drained = client.drain(1, "reassign", timeout=60)
    assert drained.state == "draining" and drained.route == ()  # it gave everything back
    finals = [client.wait(i, timeout=180) for i in ids]
    assert all(f.status == "done" for f in finals)
    # robot 1 did only what it had finished before the drain took effect
    assert all(f.robot != 1 or f.finish <= drained.time for f in finals)
    assert any(f.robot != 1 for f in finals)
    done = Counter(e["task"] for e in client.view.events if e.get("event") == "done")
    assert all(done[i] == 1 for i in ids)
    late = client.submit((20.0, 1.0), timeout=60)  # at the drained robot's door
    assert late.wait(timeout=180).robot != 1
    assert client.resume(1, timeout=60).state == "active"


@slow
def test_pause_and_resume_from_the_shell(signed):
    (paused,) = signed.lines("robot", "pause", "2")
    assert (paused["id"], paused["state"]) == (2, "paused")
    assert {r["id"]: r["state"] for r in signed.lines("robots")}[2] == "paused"
    (resumed,) = signed.lines("robot", "resume", "2")
    assert resumed["state"] == "active"


@slow
def test_an_unsigned_submission_to_a_signed_fleet_is_not_taken(signed):
    env = {k: v for k, v in signed.env.items() if k != "GACA_KEYSTORE"}
    done = signed.gaca("task", "submit", "--position", "1", "1", "--timeout", "4", env=env)
    assert done.returncode == 1 and "no answer from the fleet" in done.stderr


@slow
def test_a_client_on_a_running_node_gets_futures_and_never_blocks(signed, ros_context):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from gaca_ros.client import FleetClient

    node = rclpy.create_node("operator_node", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    try:
        client = FleetClient(node, domain=signed.domain, keystore=signed.keystore)
        future = client.submit_async((3.0, 18.0))
        assert not future.done()  # nothing was waited for in the call
        deadline = time.monotonic() + 120
        while not future.done() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        handle = future.result()
        final = handle.wait_async()
        while not final.done() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        assert final.result().status == "done" and final.result().robot == 2
        client.close()
    finally:
        executor.shutdown()
        node.destroy_node()


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def chromium(*args: str) -> subprocess.CompletedProcess[str]:
    """Debian's chromium, headless (root needs --no-sandbox); scripts/setup.sh installs it."""
    browser = shutil.which("chromium")
    assert browser, "chromium is not installed (scripts/setup.sh installs it)"
    return subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu",
                           "--virtual-time-budget=2000", *args], capture_output=True,
                          text=True, timeout=180, check=False)


@slow
def test_the_dashboard_in_a_real_browser_shows_robots_and_a_submitted_task(signed, tmp_path):
    from gaca_ros.dashboard.server import DashboardServer

    with DashboardServer(domain=signed.domain, port=free_port(),
                         keystore=signed.keystore) as board:
        board.client.wait_for_fleet(60)
        (line,) = signed.lines("task", "submit", "--position", "40", "40", "--id", "dash-1")
        request = urllib.request.Request(f"{board.url}api/tasks", method="POST",
                                         data=json.dumps({"x": 41, "y": 2}).encode())
        with urllib.request.urlopen(request, timeout=30) as reply:
            form = json.loads(reply.read())["id"]  # what the page's form does
        deadline = time.monotonic() + 60
        while board.client.task(form) is None and time.monotonic() < deadline:
            time.sleep(0.1)
        page = chromium("--dump-dom", board.url)
        assert page.returncode == 0, page.stderr[-2000:]
        dom = page.stdout
        for robot in range(len(ROBOTS)):
            assert f'data-robot="{robot}"' in dom
        assert 'data-task="dash-1"' in dom and f'data-task="{form}"' in dom
        assert "robot(s)" in dom and "no answer" not in dom
        shot = tmp_path / "dashboard.png"
        done = chromium("--window-size=1280,800", f"--screenshot={shot}", board.url)
        assert done.returncode == 0 and shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        with urllib.request.urlopen(f"{board.url}static/app.js", timeout=30) as reply:
            script = reply.read().decode()
        assert "http" not in script.replace("http://www.w3.org/2000/svg", "")  # no CDN


@slow
def test_the_serving_fleet_writes_its_outputs_and_exits_0_on_sigterm(signed, client):
    client.close()
    assert signed.stop() == 0
    summary = json.loads((signed.tmp / "out" / "summary.json").read_text())
    assert summary["duplicated"] == 0 and summary["ros"]["isolation"] == "none"
    assert summary["ros"]["domain_id"] == signed.domain
    assert {"s0", "s1", "cli-1"} <= {e["task"] for e in map(json.loads, (
        signed.tmp / "out" / "events.jsonl").read_text().splitlines())
        if e["event"] == "done"}


#: Tasks submitted at once to the four robots, every tenth needing robot 3's 'lift' (so
#: the epochs are heterogeneous). Before the robots kept themselves heard while computing,
#: such an epoch's steps held a robot's executor for seconds: its peers dropped it, it gave
#: its route up, and the burst never finished.
BURST = 40


@slow
def test_a_burst_of_tasks_at_once_is_done_every_task_exactly_once(tmp_path):
    from gaca_ros.client import FleetClient

    with DomainLease() as lease:
        fleet = Serving(tmp_path, lease.domain_id, None)
        try:
            with FleetClient(domain=lease.domain_id) as burst:
                burst.wait_for_fleet(60)
                futures = [burst.submit_async((1.0 + (k % 10) * 2.0, 1.0 + (k // 10) * 5.0),
                                              requires=["lift"] if k % 10 == 0 else [])
                           for k in range(BURST)]
                deadline = time.monotonic() + 120
                while not all(f.done() for f in futures) and time.monotonic() < deadline:
                    time.sleep(0.1)
                assert all(f.done() for f in futures), "submissions not confirmed"
                ids = [f.result().id for f in futures]
                finals = [burst.wait(i, timeout=900) for i in ids]
            assert [f.status for f in finals] == ["done"] * BURST
        finally:
            assert fleet.stop() == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    done = Counter(e["task"] for e in map(json.loads, (
        tmp_path / "out" / "events.jsonl").read_text().splitlines()) if e["event"] == "done")
    assert summary["duplicated"] == 0 and all(done[i] == 1 for i in ids), done


@slow
def test_an_insecure_fleet_takes_unsigned_tasks_and_no_fleet_is_exit_1(tmp_path):
    with DomainLease() as lease:
        fleet = Serving(tmp_path, lease.domain_id, None)
        try:
            (line,) = fleet.lines("task", "submit", "--position", "1", "19")
            (final,) = fleet.lines("task", "wait", line["id"], "--timeout", "120")
            assert (final["status"], final["robot"]) == ("done", 2)
        finally:
            assert fleet.stop() == 0
        with DomainLease() as empty:
            env = {**fleet.env, "ROS_DOMAIN_ID": str(empty.domain_id)}
            for args in (("robots",), ("task", "status"), ("robot", "pause", "1"),
                         ("task", "submit", "--position", "1", "1")):
                done = fleet.gaca(*args, "--timeout", "2", env=env)
                assert done.returncode == 1, (args, done.stderr)
                assert f"no fleet heard on domain {empty.domain_id}" in done.stderr


@pytest.mark.parametrize("args, field", [
    (("task", "submit", "--position", "1"), "position"),
    (("task", "submit", "--position", "1", "2", "--window", "5", "1"), "window"),
    (("task", "submit", "--position", "1", "2", "--priority", "0"), "priority"),
    (("task", "submit", "--position", "1", "nan"), "position"),
    (("task", "submit", "--position", "1", "2", "--duration", "-1"), "duration"),
    (("task", "submit", "--position", "1", "2", "--id", ""), "id"),
    (("task", "submit", "--position", "1", "2", "--robot", "-2"), "robot"),
    (("robot", "drain", "-1"), "robot"),
    (("robots", "--domain", "999"), "domain"),
])
def test_bad_input_is_refused_with_the_field_named(args, field):
    done = subprocess.run([GACA, *args], capture_output=True, text=True, timeout=120,
                          check=False)
    assert done.returncode == 2 and field in done.stderr, done.stderr
    assert "Traceback" not in done.stderr


def test_a_fleet_robot_takes_a_signed_control_for_itself_only(ros_context, tmp_path):
    """The node only wires the rule: a signed word for this robot changes its mode and
    goes out at once in a state; one for another robot, or unsigned, changes nothing."""
    from std_msgs.msg import String

    from gaca_ros.wire import fleet as wire
    from gaca_ros.wire.trust import Trust

    with signed_fleet_robot(ros_context, tmp_path, robots=2) as (keys, node, sent):
        source = Trust(keys, "task_source/0")
        drain = wire.encode_control(wire.RobotControl(0, "drain", "finish"))
        node._on_control(String(data=drain))  # unsigned
        node._on_control(String(data=source.seal(wire.encode_control(
            wire.RobotControl(1, "pause")))))  # another robot's
        assert node.robot.mode == "active" and node.dropped == {"unauthenticated": 1}
        before = len(sent)
        node._on_control(String(data=source.seal(drain)))
        assert node.robot.mode == "draining" and len(sent) == before + 1
        assert wire.decode_state(Trust(keys, "robot/1").open(sent[-1])[1]).mode == "draining"


def test_a_keystore_that_cannot_be_read_is_bad_input(tmp_path):
    env = {**os.environ, "GACA_KEYSTORE": str(tmp_path / "nowhere")}
    done = subprocess.run([GACA, "robots", "--timeout", "1"], env=env, capture_output=True,
                          text=True, timeout=120, check=False)
    assert done.returncode == 2 and "keystore" in done.stderr and "Traceback" not in done.stderr
