"""Robots on separate hosts: network namespaces joined by veth links, real IP between them.

Each test builds a :class:`~gaca_ros.ros.runner.netns.Lan` of its own: three host namespaces on a
bridge in a switch namespace, addresses on 10.77.0.0/24 and no other route, so DDS crosses
real links and can reach nothing outside. The fleet runs on UDPv4 only (shared memory would
carry the data past the links) with discovery over the subnet: the coordinator and robot 0
on host 0, robots 1 and 2 on host 1, robot 3 alone on host 2, the host whose cable is cut.

Where the machine does not allow namespaces (no root, no ``ip``), the tests are skipped
with the reason; everything else that goes wrong fails them.
"""

from __future__ import annotations

import ipaddress
import os
import re
import subprocess
import sys
import textwrap
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Mapping, Sequence

import pytest

from gaca_ros.core.generate import random_world
from gaca_ros.core.metrics import allocation_problems
from gaca_ros.core.simulator import simulate
from gaca_ros.core.world import World, dump_worlds
from gaca_ros.lab.records import Record, read_records
from gaca_ros.ros.runner.domain import DomainLease
from gaca_ros.ros.runner.spec import fleet_nodes
from gaca_ros.ros.runner.netns import MULTICAST_ROUTE
from gaca_ros.ros.runner.supervise import FleetProcess, stop_processes
from gaca_ros.ros.runner.netns import (SUBNET, Host, Isolation, Lan, LanUnavailable, lan_env,
                                       processes_in, start_fleet)

pytestmark = pytest.mark.slow  # namespaces, links and fleets of processes

#: Which host (index) runs which process of ``fleet_nodes(robots=4)``.
PLACEMENT = {"coordinator": 0, "robot_0": 0, "robot_1": 1, "robot_2": 1, "robot_3": 2}
#: The host whose cable the cut test pulls: robot 3's, alone on it.
CUT_HOST = 2
#: The robots' timing in the cut test: a round waits for a live neighbour as long as a
#: silent one takes to be lost (a round timeout shorter than that only adds timeouts).
CUT_TIMING = {"round_timeout": 2.0, "dropout_timeout": 2.0}
#: The coordinator's wait for a world's results in the cut test. The world in progress at
#: the cut can take all of it (the survivors were done, robot 3's result never comes); one
#: without robot 3 takes its dropout and a few rounds (2.6-4.4 s measured under a CPU hog).
CUT_WORLD_TIMEOUT = 6.0
#: How long the cable stays out: longer than the world in progress at the cut and the next
#: world may take together (each is bounded by ``world_timeout``), so that next world runs
#: from start to end without robot 3; well inside Fast DDS's participant lease (20 s), so
#: robot 3 is not forgotten and rediscovered but heard again on the same match (a 17 s cut
#: was not).
CUT_SECONDS = 2 * CUT_WORLD_TIMEOUT + 1.0
#: A closed job in the coordinator's log ("[3/8] lan-2 gaca: cost ...").
JOB_LINE = re.compile(r"\]: \[\d+/\d+\] ")

PROBE = textwrap.dedent("""
    import socket, sys, time
    mode, address = sys.argv[1:]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    if mode == "recv":
        sock.bind((address, 7777))
        sock.settimeout(1.0)
        print("ready", flush=True)
        try:
            print(sock.recv(16).decode())
        except TimeoutError:
            print("silence")
    else:
        for _ in range(40):
            try:
                sock.sendto(b"ping", (address, 7777))
            except OSError:  # host unreachable while the cable is out
                pass
            time.sleep(0.05)
""")


def lan_worlds(count: int) -> list[World]:
    return [random_world(4, 8, seed=s, name=f"lan-{s}") for s in range(count)]


def namespace_inode(fd: int) -> int:
    return os.stat(f"/proc/self/fd/{fd}").st_ino


def live_namespaces(inodes: set[int]) -> set[int]:
    """Which of the namespaces ``inodes`` a process is still in or this process holds."""
    found = set()
    links = [*Path("/proc").glob("[0-9]*/ns/net"), *Path("/proc/self/fd").iterdir()]
    for link in links:
        try:
            target = os.readlink(link)
        except OSError:  # a process that exited meanwhile, or a closed fd
            continue
        if target.startswith("net:["):
            found.add(int(target[5:-1]))
    return found & inodes


@pytest.fixture
def lan() -> Iterator[Lan]:
    """Three hosts; afterwards every namespace of the LAN must be gone."""
    try:
        network = Lan(3)
    except LanUnavailable as exc:
        pytest.skip(f"cannot build hosts from network namespaces on this machine: {exc}")
    inodes = {namespace_inode(h.isolation.netns_fd) for h in network.hosts} | \
        {namespace_inode(network.switch.netns_fd)}
    with network:
        yield network
    assert not live_namespaces(inodes), \
        f"a namespace of the LAN outlived it (pid -> namespace: {processes_in(inodes)})"


def test_closing_the_lan_waits_until_nothing_is_left_in_its_namespaces(wait_until):
    """Before: ``close`` dropped the namespaces and returned while a process was still in
    one (2 of 50 cut-test runs under a CPU hog ended with a namespace outliving the LAN)."""
    try:
        network = Lan(1)
    except LanUnavailable as exc:
        pytest.skip(f"cannot build hosts from network namespaces on this machine: {exc}")
    host, = network.hosts
    inodes = {namespace_inode(host.isolation.netns_fd)}
    command, fds = host.isolation.command(["sleep", "600"])
    straggler = subprocess.Popen(command, pass_fds=fds)
    try:
        wait_until(lambda: straggler.pid in processes_in(inodes), what="the process inside")
        network.close()
        assert not processes_in(inodes) and not live_namespaces(inodes)
        assert straggler.wait(timeout=10) == -9  # SIGKILL
    finally:
        straggler.kill()
        straggler.wait()


def udp_arrives(src: Host, dst: Host) -> bool:
    """Whether a datagram sent from ``src`` reaches ``dst`` within a second."""
    command, fds = dst.isolation.command([sys.executable, "-c", PROBE, "recv", dst.address])
    with subprocess.Popen(command, pass_fds=fds, stdout=subprocess.PIPE, text=True) as recv:
        assert recv.stdout is not None and recv.stdout.readline().strip() == "ready"
        command, fds = src.isolation.command([sys.executable, "-c", PROBE, "send",
                                              dst.address])
        with subprocess.Popen(command, pass_fds=fds) as send:
            answer = recv.stdout.read().strip()
            send.kill()
    return answer == "ping"


def test_hosts_talk_ip_over_their_own_links_only(lan):
    """Only the addresses given, no route out, datagrams cross the links; a cut silences."""
    loopback = ipaddress.ip_network("127.0.0.0/8")
    for host in lan.hosts:
        assert lan.host_addresses(host) == [f"{host.address}/24", "127.0.0.1/8"]
        for destination in lan.routes(host):  # "default" would fail to parse
            network = ipaddress.ip_network(destination)
            local = network.subnet_of(SUBNET) or network.subnet_of(loopback)
            assert local or destination == MULTICAST_ROUTE, destination  # (that one: lo)
    h0, h1, h2 = lan.hosts
    before = lan.counters(h1)
    assert udp_arrives(h0, h1) and udp_arrives(h2, h1)
    assert lan.counters(h1).rx_bytes > before.rx_bytes
    lan.set_link(h1, False)
    assert not udp_arrives(h0, h1)
    lan.set_link(h1, True)
    assert udp_arrives(h0, h1)


# ---------------------------------------------------------------- fleet runs

class LinkCut(threading.Thread):
    """Pulls ``host``'s cable once ``after_jobs`` jobs are done and plugs it back
    ``seconds`` later, noting how many jobs were done just before and just after each
    change (``ip`` takes a while, longer on a busy machine, and a job may close meanwhile):
    which worlds ran entirely with every link up, and which entirely without robot 3's,
    are then known from the coordinator's log alone."""

    def __init__(self, lan: Lan, host: Host, log: Path, *, after_jobs: int,
                 seconds: float) -> None:
        super().__init__(name="link-cut", daemon=True)
        self.lan, self.host, self.log = lan, host, log
        self.after_jobs, self.seconds = after_jobs, seconds
        #: Jobs done (just before, just after) the cable was pulled, and put back.
        self.at_cut: tuple[int, int] | None = None
        self.at_restore: tuple[int, int] | None = None
        self.error: BaseException | None = None
        self.halt = threading.Event()

    def hit(self, worlds: Sequence[World]) -> list[World]:
        """The worlds that may have run while a cable change happened or DDS was still
        repairing after it: every one not done before the cut began, up to the first that
        started after the restore (in 2 of 3 failures of this test under a CPU hog, that
        one's rounds timed out waiting for a robot across the restored link)."""
        assert self.at_cut is not None and self.at_restore is not None
        return list(worlds[self.at_cut[0]:self.at_restore[1] + 2])

    def without(self, worlds: Sequence[World]) -> list[World]:
        """The worlds that started after the cut had taken (the one in progress then had
        ended) and were done before the restore began."""
        assert self.at_cut is not None and self.at_restore is not None
        return list(worlds[self.at_cut[1] + 1:self.at_restore[0]])

    def jobs_done(self) -> int:
        try:
            return len(JOB_LINE.findall(self.log.read_text(errors="replace")))
        except FileNotFoundError:
            return 0

    def run(self) -> None:
        try:
            while self.jobs_done() < self.after_jobs:
                if self.halt.wait(0.01):
                    return
            before = self.jobs_done()
            self.lan.set_link(self.host, False)
            self.at_cut = (before, self.jobs_done())
            try:
                self.halt.wait(self.seconds)
            finally:
                before = self.jobs_done()
                self.lan.set_link(self.host, True)
                self.at_restore = (before, self.jobs_done())
        except BaseException as exc:  # noqa: BLE001 - re-raised in the test's thread
            self.error = exc

    def finish(self) -> None:
        self.halt.set()
        self.join()
        if self.error is not None:
            raise self.error


def test_a_job_closing_while_the_cable_is_pulled_is_not_taken_as_run_without_it(tmp_path):
    """``ip`` takes a while on a busy machine: a job that closes while it pulls the cable
    was in progress at the cut, so the first world run wholly without the cable is the
    one after the next. The cut test used to take the world after the last job seen
    before the cut, and failed under load when that job closed just then."""
    log = tmp_path / "coordinator.log"

    def close_job() -> None:
        done = len(JOB_LINE.findall(log.read_text())) if log.exists() else 0
        with log.open("a") as fh:
            fh.write(f"[INFO] [gaca_coordinator]: [{done + 1}/12] lan-{done} gaca: cost 1\n")

    class SlowSwitch:  # every cable change lets one job close meanwhile
        def set_link(self, host: Host, up: bool) -> None:
            close_job()

    close_job(), close_job()
    host = Host(CUT_HOST, "10.77.0.3", Isolation("localhost"), "stub")  # never run on
    cut = LinkCut(SlowSwitch(), host, log, after_jobs=2, seconds=0.0)  # type: ignore[arg-type]
    cut.start()
    cut.finish()
    worlds = lan_worlds(12)
    assert (cut.at_cut, cut.at_restore) == ((2, 3), (3, 4))
    assert cut.hit(worlds) == worlds[2:6] and cut.without(worlds) == []


@dataclass
class LanRun:
    """What a fleet run on the LAN left: the exit code, the records by world, the bytes
    its hosts received over their links, and where each robot process ran and with which
    Fast DDS shared-memory segments mapped (there must be none)."""

    code: int
    records: dict[str, Record]
    received: int
    namespaces: dict[str, str]
    shm_segments: dict[str, list[str]]


def fastdds_segments(pid: int) -> list[str]:
    """The Fast DDS shared-memory segments process ``pid`` maps: any would mean data can
    pass between hosts through ``/dev/shm`` instead of over the links."""
    maps = Path(f"/proc/{pid}/maps").read_text()
    return sorted({line.split()[-1] for line in maps.splitlines() if "/dev/shm/fastrtps_" in line})


def run_on_lan(lan: Lan, worlds: Sequence[World], run_dir: Path, *, env: Mapping[str, str],
               timeout: float, robot: Mapping[str, float] | None = None,
               cut: LinkCut | None = None, world_timeout: float = 20.0) -> LanRun:
    """Run gaca on ``worlds`` with the fleet spread over the LAN (:data:`PLACEMENT`),
    ``cut`` pulling a cable meanwhile, failing after ``timeout`` s; every process is
    stopped before this returns."""
    (run_dir / "worlds.json").write_text(dump_worlds(worlds), encoding="utf-8")
    out = run_dir / "records.jsonl"
    specs = fleet_nodes(robots=4, robot=robot, coordinator={
        "worlds_file": str(run_dir / "worlds.json"), "out": str(out), "algorithms": "gaca",
        "use_oracle": False, "world_timeout": world_timeout, "startup_timeout": 30.0})
    placement = {label: lan.hosts[index] for label, index in PLACEMENT.items()}
    before = sum(lan.counters(h).rx_bytes for h in lan.hosts)
    processes: list[FleetProcess] = []
    try:
        supervisor = start_fleet(specs, placement, run_dir=run_dir, env=env,
                                 processes=processes)
        if cut is not None:
            cut.start()
        try:
            code = supervisor.wait(started=time.monotonic(), timeout=timeout)
        finally:
            if cut is not None:
                cut.finish()
        robots = {p.spec.label: p.popen.pid for p in processes if p.spec.is_robot}
        namespaces = {label: os.readlink(f"/proc/{pid}/ns/net") for label, pid in robots.items()}
        segments = {label: fastdds_segments(pid) for label, pid in robots.items()}
    finally:
        stop_processes(processes)
    received = sum(lan.counters(h).rx_bytes for h in lan.hosts) - before
    return LanRun(code, {r.world: r for r in read_records(out)}, received, namespaces,
                  segments)


def assert_like_simulator(record: Record, world: World) -> None:
    sim = simulate(world, "gaca")
    assert (record.routes, record.iterations, record.converged) == \
        (sim.routes, sim.iterations, sim.converged), world.name


def test_a_fleet_across_hosts_allocates_exactly_like_the_simulator(lan, tmp_path, hang_guard):
    """Multicast discovery alone; every state crosses real links, none through /dev/shm."""
    worlds = lan_worlds(4)
    with DomainLease() as lease:
        run = run_on_lan(lan, worlds, tmp_path, env=lan_env(lease.domain_id),  # multicast
                         timeout=hang_guard)
    assert run.code == 0
    for world in worlds:
        assert_like_simulator(run.records[world.name], world)
    here = os.readlink("/proc/self/ns/net")
    hosts = {label: PLACEMENT[label] for label in run.namespaces}
    assert len(set(run.namespaces.values())) == 3 and here not in run.namespaces.values()
    assert all((run.namespaces[a] == run.namespaces[b]) == (hosts[a] == hosts[b])
               for a in hosts for b in hosts)
    assert run.shm_segments == {label: [] for label in run.namespaces}
    payload = sum(r.extra["ros"]["bytes"] for r in run.records.values())
    assert run.received > payload > 0  # every state crosses at least one link


def test_cutting_a_host_link_mid_run_neither_hangs_nor_hides_it(lan, tmp_path, hang_guard):
    """Robot 3's cable is pulled once two worlds are done and plugged back
    :data:`CUT_SECONDS` later.

    What the round protocol promises: the run ends (rounds time out, a silent neighbour is
    dropped, every job is bounded by ``world_timeout``) with the exit code its records
    call for; a world that ran with every link up is allocated exactly as the simulator
    allocates it, also after the cable is back; a world that started after the cut and
    ended before the restore ran wholly without robot 3, so the survivors drop it and share
    its tasks, and the record names it lost. The worlds in progress at the cut and at the
    restore, and the first one after the restore (DDS is still repairing the link), may end
    either way (that is timing), but one a record calls converged is conflict-free.
    """
    worlds = lan_worlds(12)
    cut = LinkCut(lan, lan.hosts[CUT_HOST], tmp_path / "coordinator.log", after_jobs=2,
                  seconds=CUT_SECONDS)
    with DomainLease() as lease:
        env = lan_env(lease.domain_id, static_peers=lan.addresses)
        run = run_on_lan(lan, worlds, tmp_path, env=env, robot=CUT_TIMING, cut=cut,
                         world_timeout=CUT_WORLD_TIMEOUT, timeout=hang_guard)
    assert sorted(run.records) == sorted(w.name for w in worlds)
    assert run.code == (0 if all(r.converged for r in run.records.values()) else 1)
    assert cut.at_cut is not None and cut.at_restore is not None, \
        "the coordinator's log never showed the jobs the cut waits for"
    hit, without = cut.hit(worlds), cut.without(worlds)
    clean = [w for w in worlds if w not in hit]
    assert len(hit) >= 2 and worlds[-1] in clean  # the cut fell mid-run, the run went on
    for world in clean:
        assert_like_simulator(run.records[world.name], world)
    assert without, f"no world ran wholly with the cable out ({cut.at_cut}, {cut.at_restore})"
    for world in without:
        record = run.records[world.name]
        assert record.converged, record.reason
        assert record.extra["lost"] == [3] and record.routes[3] == []
        assert allocation_problems(world, record.routes) == []
    for world in hit:
        record = run.records[world.name]
        if record.converged:
            assert allocation_problems(world, record.routes) == [], world.name
    assert run.shm_segments == {label: [] for label in run.namespaces}
