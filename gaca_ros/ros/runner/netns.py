"""Network namespaces: a fleet's private loopback, and several "hosts" joined by veth links.

DDS traffic never leaves the machine. :func:`isolation` gives a fleet a private network
namespace with only loopback up (:func:`new_netns`; needs root), which also keeps
concurrent runs apart; where that is not possible, discovery is pinned to loopback
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``). :func:`isolate_current_thread` does the same
for a test session, :func:`dds_env` is the environment of every fleet process.

More (design notes, measurements): docs/modules.md, ``gaca_ros.ros.runner.netns``.
"""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import ipaddress
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

from gaca_ros.ros.runner.spec import FleetError, NodeSpec
from gaca_ros.ros.runner.memory import memory_env
from gaca_ros.ros.runner.supervise import FleetProcess, Supervisor

_CLONE_NEWNET = 0x40000000
_SIOCGIFFLAGS, _SIOCSIFFLAGS, _IFF_UP, _IFF_MULTICAST = 0x8913, 0x8914, 0x1, 0x1000
#: IPv4 multicast, routed through the fleet namespace's loopback for DDS discovery.
MULTICAST_ROUTE = "224.0.0.0/4"


def only_loopback() -> bool:
    """True when the calling thread's network namespace has no interface but loopback."""
    return all(name == "lo" for _, name in socket.if_nameindex())


def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(None, use_errno=True)


def _check(ret: int, what: str) -> None:
    if ret != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"{what}: {os.strerror(err)}")


def _loopback_up() -> None:
    """Bring the namespace's loopback up with multicast, and route multicast through it.

    DDS participant discovery is multicast. Without it on loopback, Fast DDS falls back to
    unicast announcements to the first few participant ids only (and to shared memory,
    which crosses namespaces and, measured with 22 processes here, left some robots
    undiscovered by others for whole runs). The route goes through ``ip`` when present;
    without it discovery keeps the unicast fallback.
    """
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        request = struct.pack("16sH22x", b"lo", 0)
        flags = struct.unpack("16sH22x", fcntl.ioctl(sock, _SIOCGIFFLAGS, request))[1]
        fcntl.ioctl(sock, _SIOCSIFFLAGS,
                    struct.pack("16sH22x", b"lo", flags | _IFF_UP | _IFF_MULTICAST))
    ip = shutil.which("ip")
    if ip is not None:  # a child of this thread runs in its namespace
        subprocess.run([ip, "route", "add", MULTICAST_ROUTE, "dev", "lo"], check=False,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def new_netns() -> int:
    """A new network namespace with loopback up, as an fd; the caller stays where it is.

    A namespace belongs to a thread, so a short-lived helper thread creates it and hands
    back a handle; the namespace lives as long as the fd or a process in it does.
    Raises ``OSError`` without the privilege (root or CAP_SYS_ADMIN).
    """
    box: dict[str, Any] = {}

    def create() -> None:
        try:
            _check(_libc().unshare(_CLONE_NEWNET), "unshare(CLONE_NEWNET)")
            _loopback_up()
            box["fd"] = os.open("/proc/thread-self/ns/net", os.O_RDONLY | os.O_CLOEXEC)
        except OSError as exc:
            box["error"] = exc

    helper = threading.Thread(target=create, name="netns")
    helper.start()
    helper.join()
    if "error" in box:
        raise box["error"]
    return box["fd"]


def enter_netns(fd: int) -> None:
    """Move the calling thread (and the threads and processes it starts) into ``fd``."""
    _check(_libc().setns(fd, _CLONE_NEWNET), "setns(CLONE_NEWNET)")


def isolate_current_thread() -> str:
    """Put the calling thread's DDS traffic on a private loopback, as far as allowed.

    Returns ``"inherited"`` (already only loopback), ``"netns"`` (moved into a fresh
    namespace) or ``"localhost"`` (no privilege: discovery pinned to loopback through the
    environment, which rclpy reads at ``init``). Test sessions call this before rclpy.
    """
    if only_loopback():
        return "inherited"
    try:
        fd = new_netns()
        enter_netns(fd)
        os.close(fd)
        return "netns"
    except OSError:
        os.environ.update(localhost_env())
        return "localhost"


def localhost_env() -> dict[str, str]:
    """Environment that keeps Jazzy's discovery on this machine's loopback."""
    return {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_STATIC_PEERS": ""}


@dataclass
class Isolation:
    """How the fleet's processes are isolated: ``netns`` (a namespace of their own, fd
    ``netns_fd``), ``inherited`` (this process is already isolated) or ``localhost``."""

    mode: str
    netns_fd: int | None = None

    def command(self, argv: Sequence[str]) -> tuple[list[str], tuple[int, ...]]:
        """``argv`` run inside the isolation, and the fds it must inherit."""
        if self.netns_fd is None:
            return list(argv), ()
        return (["nsenter", f"--net=/proc/self/fd/{self.netns_fd}", "--", *argv],
                (self.netns_fd,))

    def close(self) -> None:
        if self.netns_fd is not None:
            os.close(self.netns_fd)
            self.netns_fd = None


def isolation(mode: str = "auto") -> Isolation:
    """``auto``: a private namespace when possible (or already inside one), else
    ``localhost``; ``netns`` insists on a namespace; ``localhost`` skips it; ``none``: the
    caller's namespace, whatever it is (a serving fleet that clients in the caller's shell
    reach; :func:`dds_env` still pins discovery to loopback)."""
    if mode not in ("auto", "netns", "localhost", "none"):
        raise ValueError(f"unknown isolation mode {mode!r}")
    if mode == "none":
        return Isolation("none")
    if mode != "localhost":
        if only_loopback():
            return Isolation("inherited")
        try:
            if shutil.which("nsenter") is None:
                raise OSError("nsenter (util-linux) is not installed")
            return Isolation("netns", new_netns())
        except OSError as exc:
            if mode == "netns":
                raise FleetError(f"cannot create a network namespace: {exc}") from None
    return Isolation("localhost")


def dds_env(domain_id: int, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """The environment of a fleet process: its domain, loopback discovery, Fast DDS."""
    env = dict(os.environ if base is None else base)
    env.update(localhost_env())
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env.update(memory_env(env))  # memory returns after an oversized message
    env["PYTHONUNBUFFERED"] = "1"
    package_root = str(Path(__file__).resolve().parents[3])
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [package_root, env.get("PYTHONPATH")]))
    return env


# ------------------------------------------------------------------ a LAN of hosts

#: The private subnet of the LAN (RFC 1918; it exists only inside the namespaces).
SUBNET = ipaddress.ip_network("10.77.0.0/24")
#: Name of the bridge in the switch namespace and of each host's interface.
BRIDGE, HOST_IF = "br0", "eth0"
#: ``ip`` errors that mean the kernel or the sandbox lacks a feature, not a bug here.
_UNSUPPORTED = ("Operation not supported", "Operation not permitted", "Unknown device type")


class NetnsError(RuntimeError):
    """An ``ip`` command inside one of the LAN's namespaces failed."""


class LanUnavailable(NetnsError):
    """This machine does not allow the LAN (no privilege, tools or kernel support)."""


@dataclass(frozen=True)
class LinkCounters:
    """Bytes through one interface, from the kernel's statistics."""

    rx_bytes: int
    tx_bytes: int


@dataclass
class Host:
    """One host of the LAN: its namespace (as an :class:`Isolation`), address and port."""

    index: int
    address: str
    isolation: Isolation
    port: str  # its veth peer, a port of the bridge in the switch namespace


def _run(where: Isolation, *argv: str) -> str:
    """Run ``argv`` inside ``where``'s namespace; its stdout, or :class:`NetnsError`.

    ``argv`` may name ``/proc/self/fd/N`` for any open namespace fd of this process: every
    such fd is passed on, so a command can hand a link from one namespace to another.
    """
    command, fds = where.command(argv)
    result = subprocess.run(command, pass_fds=fds + _netns_fds(argv), capture_output=True,
                            text=True, check=False)
    if result.returncode != 0:
        message = f"{' '.join(argv)}: {result.stderr.strip()}"
        unsupported = any(text in result.stderr for text in _UNSUPPORTED)
        raise (LanUnavailable if unsupported else NetnsError)(message)
    return result.stdout


def _netns_fds(argv: Sequence[str]) -> tuple[int, ...]:
    prefix = "/proc/self/fd/"
    return tuple(int(arg[len(prefix):]) for arg in argv if arg.startswith(prefix))


def _new_namespace() -> Isolation:
    """A fresh namespace without IPv6, so its links carry only the addresses given here
    (no link-local addresses, router solicitations or multicast listener reports)."""
    try:
        where = Isolation("netns", new_netns())
    except OSError as exc:
        raise LanUnavailable(f"cannot create a network namespace: {exc}") from None
    if Path("/proc/sys/net/ipv6").exists():
        try:
            _run(where, "sysctl", "-q", "-w", "net.ipv6.conf.all.disable_ipv6=1",
                 "net.ipv6.conf.default.disable_ipv6=1")
        except BaseException:
            where.close()
            raise
    return where


#: Seconds :meth:`Lan.close` waits for the processes left in its namespaces to exit.
NAMESPACE_EXIT = 10.0


def processes_in(inodes: set[int]) -> dict[int, int]:
    """pid -> namespace inode of every process in one of the network namespaces ``inodes``."""
    found = {}
    for link in Path("/proc").glob("[0-9]*/ns/net"):
        try:
            inode = os.stat(link).st_ino
        except OSError:  # exited meanwhile
            continue
        if inode in inodes:
            found[int(link.parent.parent.name)] = inode
    return found


def empty_namespaces(inodes: set[int], *, timeout: float) -> None:
    """SIGKILL whatever is still inside the namespaces ``inodes`` (ours: nothing else can
    enter a namespace only this process held) until none is left or ``timeout`` passes."""
    deadline = time.monotonic() + timeout
    while (left := processes_in(inodes)) and time.monotonic() < deadline:
        for pid in left:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, signal.SIGKILL)
        time.sleep(0.05)


class Lan:
    """``hosts`` namespaces on one bridge (see the module docstring); a context manager.

    Raises :class:`LanUnavailable` where the machine does not allow it, with the reason;
    whatever was built before a failure is torn down before the error propagates.
    """

    def __init__(self, hosts: int) -> None:
        if not 1 <= hosts < SUBNET.num_addresses - 2:
            raise ValueError(f"a LAN holds 1..{SUBNET.num_addresses - 3} hosts")
        missing = [tool for tool in ("ip", "nsenter", "sysctl") if shutil.which(tool) is None]
        if missing:
            raise LanUnavailable(f"{', '.join(missing)} not installed (iproute2, "
                                 "util-linux, procps)")
        self.hosts: list[Host] = []
        self.switch = _new_namespace()
        try:
            _run(self.switch, "ip", "link", "add", BRIDGE, "type", "bridge",
                 "mcast_snooping", "0")  # flood multicast: discovery needs no IGMP querier
            _run(self.switch, "ip", "link", "set", BRIDGE, "up")
            for index in range(hosts):
                self.hosts.append(self._add_host(index))
        except BaseException:
            self.close()
            raise

    def _add_host(self, index: int) -> Host:
        host = Host(index, str(SUBNET[index + 1]), _new_namespace(), f"port{index}")
        try:
            fd = host.isolation.netns_fd
            _run(self.switch, "ip", "link", "add", host.port, "type", "veth", "peer", "name",
                 HOST_IF, "netns", f"/proc/self/fd/{fd}")
            _run(self.switch, "ip", "link", "set", host.port, "master", BRIDGE, "up")
            _run(host.isolation, "ip", "address", "add",
                 f"{host.address}/{SUBNET.prefixlen}", "dev", HOST_IF)
            _run(host.isolation, "ip", "link", "set", HOST_IF, "up")
        except BaseException:
            host.isolation.close()
            raise
        return host

    @property
    def addresses(self) -> list[str]:
        return [host.address for host in self.hosts]

    def set_link(self, host: Host, up: bool) -> None:
        """Plug (``up``) or unplug ``host``'s cable at the switch."""
        _run(self.switch, "ip", "link", "set", host.port, "up" if up else "down")

    def counters(self, host: Host) -> LinkCounters:
        """What went through ``host``'s ``eth0`` so far (the kernel's 64-bit counters)."""
        link, = json.loads(_run(host.isolation, "ip", "-json", "-statistics", "link",
                                "show", "dev", HOST_IF))
        stats = link["stats64"]
        return LinkCounters(stats["rx"]["bytes"], stats["tx"]["bytes"])

    def routes(self, host: Host) -> list[str]:
        """The destinations of ``host``'s IPv4 routes, every table (``default`` if any)."""
        routes = json.loads(_run(host.isolation, "ip", "-json", "-4", "route", "show",
                                 "table", "all"))
        return [route["dst"] for route in routes]

    def host_addresses(self, host: Host) -> list[str]:
        """Every address of ``host`` on any interface, IPv4 and IPv6, as ``addr/prefix``."""
        links = json.loads(_run(host.isolation, "ip", "-json", "address", "show"))
        return sorted(f"{a['local']}/{a['prefixlen']}" for link in links
                      for a in link.get("addr_info", ()))

    def close(self) -> None:
        """Delete every link, drop the namespaces and wait until the kernel has freed them:
        a process still inside one (a node's child killed with its group, exiting slowly
        on a loaded machine: seen 2 in 50 cut-test runs under a CPU hog) is killed and
        waited for, up to :data:`NAMESPACE_EXIT`. Safe to call twice."""
        wheres = [host.isolation for host in self.hosts] + [self.switch]
        inodes = {os.fstat(w.netns_fd).st_ino for w in wheres if w.netns_fd is not None}
        for host in self.hosts:
            if self.switch.netns_fd is not None:
                try:
                    _run(self.switch, "ip", "link", "del", host.port)  # and its eth0 peer
                except NetnsError:
                    pass  # already gone: its namespace went first
            host.isolation.close()
        self.hosts = []
        self.switch.close()
        empty_namespaces(inodes, timeout=NAMESPACE_EXIT)

    def __enter__(self) -> Lan:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def lan_env(domain_id: int, static_peers: Sequence[str] = (),
            base: Mapping[str, str] | None = None) -> dict[str, str]:
    """The environment of a fleet process on a LAN host: :func:`dds_env`
    with discovery over the subnet instead of loopback, and Fast DDS on UDPv4 only.

    ``static_peers`` (host addresses) are contacted by unicast besides the multicast
    announcements, for networks that do not carry multicast; empty: multicast alone.
    """
    env = dds_env(domain_id, base)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"
    env["ROS_STATIC_PEERS"] = ";".join(static_peers)
    env["FASTDDS_BUILTIN_TRANSPORTS"] = "UDPv4"
    return env


def start_fleet(specs: Sequence[NodeSpec], placement: Mapping[str, Host], *, run_dir: Path,
                env: Mapping[str, str], processes: list[FleetProcess]) -> Supervisor:
    """Start every spec on the host ``placement`` names for its label (the fleet's own
    :class:`~gaca_ros.ros.runner.supervise.Supervisor`, which ``wait`` then watches: it raises
    rather than hangs when a process dies or the time limit passes). Each process is appended to
    ``processes`` as soon as it runs, for the caller's ``stop_processes``."""
    unplaced = [spec.label for spec in specs if spec.label not in placement]
    if unplaced:
        raise ValueError(f"no host for {', '.join(unplaced)}")
    return Supervisor(specs, processes, run_dir=run_dir, env=env,
                      placement=lambda spec: placement[spec.label].isolation)
