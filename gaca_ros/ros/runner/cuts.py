"""Partitions between the processes of one fleet namespace, drawn on its loopback (issue 23).

Every process of a fleet shares the namespace's one loopback, so a cut is drawn per pair
of processes: a datagram from one of the sender's UDP ports to one of the receiver's is
dropped, in both directions for a two-way cut, in one for a one-way cut; everything else
(the simulated fleet, the observer, the feeder, DDS's multicast announcements, which keep
participants matched as a short outage does) passes. The fleet's DDS must run on UDP
(``FleetModeConfig(udp=True)``): shared memory would carry the data past the loopback.

The kernel here has no ``netem`` or ``prio`` qdisc and no filter actions, so the drop is an
``htb`` class whose queue (a ``pfifo`` of limit 0) holds nothing; ``u32`` filters classify
into it. The same class stands in for ``netem``'s loss: a blackout drops every datagram on
the loopback (a caller that switches it on for a tenth of the time, in short bursts, loses
a tenth of the traffic; the IP id cannot sample datagrams: the kernel sets it to 0 on the
DF datagrams UDP sends).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path
from collections.abc import Collection, Iterable, Mapping

from gaca_ros.ros.protocol import topics

#: The classes on the loopback: everything passes through 1:1; 1:2 drops.
_SETUP = ("qdisc add dev lo root handle 1: htb default 1",
          "class add dev lo parent 1: classid 1:1 htb rate 100gbit",
          "class add dev lo parent 1: classid 1:2 htb rate 100gbit",
          "qdisc add dev lo parent 1:2 handle 2: pfifo limit 0")
#: The filters' priority (all of them: one ``filter del`` removes every cut).
_PRIO = 7


#: How a partition cuts its side off the other robots: ``both`` ways; ``unheard``: the
#: side talks but nobody hears it; ``deaf``: the side hears nobody but is heard.
DIRECTIONS = ("both", "unheard", "deaf")


def cut_pairs(side: Collection[int], robots: Collection[int], direction: str
              ) -> set[tuple[int, int]]:
    """The (sender, receiver) pairs of robots that a partition of ``side`` from the rest of
    ``robots`` cuts."""
    if direction not in DIRECTIONS:
        raise ValueError(f"direction must be one of {', '.join(DIRECTIONS)}, "
                         f"got {direction!r}")
    rest = [r for r in robots if r not in side]
    out = {(a, b) for a in side for b in rest} if direction != "deaf" else set()
    if direction != "unheard":
        out |= {(b, a) for a in side for b in rest}
    return out


def robot_pids(run_dir: Path) -> dict[int, int]:
    """Robot id -> pid of its process, from a fleet run's ``robots.json`` (one robot per
    process); empty before the sim has started them."""
    try:
        labels = json.loads((run_dir / "robots.json").read_text(encoding="utf-8"))
    except (FileNotFoundError, json.JSONDecodeError):
        return {}
    return {robot: pid for label, pid in labels.items()
            if (robot := topics.robot_id_of(label)) is not None}


class CutsUnavailable(RuntimeError):
    """This machine cannot draw cuts (no ``tc``, no privilege, or no ``htb``)."""


def udp_ports(pid: int) -> frozenset[int]:
    """The UDP ports process ``pid`` has bound (its DDS participant's sockets), read from
    its socket inodes and its namespace's ``/proc/net/udp``; empty once it has exited."""
    try:
        inodes = set()
        for fd in Path(f"/proc/{pid}/fd").iterdir():
            target = os.readlink(fd)
            if target.startswith("socket:["):
                inodes.add(int(target[8:-1]))
        lines = Path(f"/proc/{pid}/net/udp").read_text().splitlines()[1:]
    except (FileNotFoundError, ProcessLookupError):
        return frozenset()
    ports = set()
    for line in lines:
        fields = line.split()
        if int(fields[9]) in inodes:
            ports.add(int(fields[1].rsplit(":", 1)[1], 16))
    return frozenset(ports)


class LoopbackCuts:
    """The cuts on the loopback of the network namespace ``netns`` (a path such as
    ``/proc/<pid>/ns/net``): :meth:`apply` replaces them all, :meth:`close` lifts them."""

    def __init__(self, netns: str) -> None:
        if shutil.which("tc") is None or shutil.which("nsenter") is None:
            raise CutsUnavailable("tc (iproute2) or nsenter (util-linux) is not installed")
        self.netns = netns
        self._installed = False
        self._drawn: list[str] = []

    def robots(self, cut: Iterable[tuple[int, int]], pids: Mapping[int, int], *,
               blackout: bool = False) -> int:
        """:meth:`apply` for (sender, receiver) pairs of robots, ``pids`` their processes
        (a robot without one, down for now, is cut once it is back: call again)."""
        return self.apply({(pids[a], pids[b]) for a, b in cut if a in pids and b in pids},
                          blackout=blackout)

    def apply(self, cut: Collection[tuple[int, int]], *, blackout: bool = False) -> int:
        """Drop every datagram from the first pid of a pair of ``cut`` to the second (with
        ``blackout``, every datagram at all); returns the number of filters drawn. A pair
        whose process has exited draws nothing; filters already drawn are not drawn again,
        so calling on every tick is cheap and draws a restarted process's new ports."""
        if not self._installed:
            self._tc(_SETUP)
            self._installed = True
        ports = {pid: udp_ports(pid) for pair in cut for pid in pair}
        lines = [self._drop(f"match ip sport {s} 0xffff match ip dport {d} 0xffff")
                  for sender, receiver in sorted(cut)
                  for s in sorted(ports[sender]) for d in sorted(ports[receiver])]
        if blackout:
            lines.append(self._drop("match u32 0 0"))
        if lines != self._drawn:
            self._tc([f"filter del dev lo parent 1: prio {_PRIO}", *lines],
                     tolerate_first=True)
            self._drawn = lines
        return len(lines)

    def close(self) -> None:
        """Lift every cut and remove the classes (safe to call twice)."""
        if self._installed:
            self._installed, self._drawn = False, []
            self._tc(["qdisc del dev lo root"], tolerate_first=True)

    @staticmethod
    def _drop(match: str) -> str:
        return f"filter add dev lo parent 1: protocol ip prio {_PRIO} u32 {match} flowid 1:2"

    def _tc(self, lines: Iterable[str], *, tolerate_first: bool = False) -> None:
        """Run ``lines`` as one ``tc -batch`` inside the namespace; the first line may
        fail when ``tolerate_first`` (deleting what is not there yet)."""
        lines = list(lines)
        if tolerate_first:
            self._batch(lines[:1], check=False)
            lines = lines[1:]
        if lines:
            self._batch(lines, check=True)

    def _batch(self, lines: list[str], *, check: bool) -> None:
        result = subprocess.run(["nsenter", f"--net={self.netns}", "--", "tc", "-batch", "-"],
                                input="\n".join(lines) + "\n", capture_output=True,
                                text=True, check=False)
        if check and result.returncode != 0:
            raise CutsUnavailable(f"tc in {self.netns}: {result.stderr.strip()}")

