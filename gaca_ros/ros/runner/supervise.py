"""Process supervision: start fleet processes, watch them, stop every one of them.

Each node runs in its own process group with a parameter file and a log file of its own;
children die with this process (``PR_SET_PDEATHSIG``). The :class:`Supervisor` starts late
robots when due, restarts planned kills and fails the run on any other early exit;
:func:`stop_processes` tears a fleet down SIGINT -> SIGTERM -> SIGKILL and reaps it all.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Callable, Mapping, Protocol, Sequence, TextIO

import yaml

from gaca_ros.ros.runner.spec import FleetError, NodeSpec

#: Seconds each teardown step (SIGINT, SIGTERM) waits before the next, harsher one.
GRACE = (5.0, 3.0)
_PR_SET_PDEATHSIG = 1


def _die_with_parent(parent: int, death_signal: int) -> None:
    """``preexec_fn``: signal this child when its parent dies, however it dies."""
    ctypes.CDLL(None).prctl(_PR_SET_PDEATHSIG, death_signal)
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)


class Host(Protocol):
    """Where a process runs (``netns.Isolation``, a LAN host): the command that starts
    ``argv`` there and the descriptors it must inherit. A protocol, so this module does not
    import ``netns``, which builds on it."""

    def command(self, argv: Sequence[str]) -> tuple[list[str], tuple[int, ...]]: ...


@dataclass
class FleetProcess:
    spec: NodeSpec
    popen: subprocess.Popen
    log_path: Path
    _log: IO[bytes] = field(repr=False)
    peak_rss_mb: float | None = None
    rss_mb: float | None = None

    def sample(self) -> None:
        """Note the peak (``VmHWM``) and current (``VmRSS``) resident memory while the
        process lives; the fleet samples every poll, so the figures survive its exit."""
        try:
            status = Path(f"/proc/{self.popen.pid}/status").read_text()
        except OSError:
            return
        for line in status.splitlines():
            if line.startswith("VmHWM:"):
                self.peak_rss_mb = int(line.split()[1]) / 1024
            elif line.startswith("VmRSS:"):
                self.rss_mb = int(line.split()[1]) / 1024


def write_params_file(spec: NodeSpec, path: Path) -> Path:
    """A ROS parameter file for ``spec`` (``/**`` applies it to every node of the process)."""
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": dict(spec.parameters)}},
                                   sort_keys=True), encoding="utf-8")
    return path


def start_node(spec: NodeSpec, *, run_dir: Path, env: Mapping[str, str], isolation_: Host,
               death_signal: int = signal.SIGTERM) -> FleetProcess:
    """Start one node process in its own process group; output goes to a log file.

    ``death_signal`` reaches it if this process dies first: SIGTERM lets a node shut down
    as on Ctrl-C, but a node inside a long callback reads it only once that returns."""
    params_file = write_params_file(spec, run_dir / f"{spec.label}.params.yaml")
    argv = [sys.executable, "-m", spec.module, "--ros-args", "--params-file", str(params_file)]
    command, fds = isolation_.command(argv)
    parent = os.getpid()
    log_path = run_dir / f"{spec.label}.log"
    log = open(log_path, "wb")
    popen = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=log,
                             stderr=subprocess.STDOUT, env=dict(env), pass_fds=fds,
                             start_new_session=True, cwd=run_dir,
                             preexec_fn=lambda: _die_with_parent(parent, death_signal))
    return FleetProcess(spec, popen, log_path, log)


def stop_processes(processes: Sequence[FleetProcess], *,
                   grace: tuple[float, float] = GRACE) -> None:
    """SIGINT every process group, then SIGTERM, then SIGKILL, waiting ``grace`` between.

    Whole groups are signalled, so anything a node started goes too; every process is
    reaped, so nothing is left behind as a zombie or an orphan.
    """
    for sig, wait in ((signal.SIGINT, grace[0]), (signal.SIGTERM, grace[1]),
                      (signal.SIGKILL, 5.0)):
        alive = [p for p in processes if p.popen.poll() is None]
        if not alive:
            break
        for proc in alive:
            try:
                os.killpg(proc.popen.pid, sig)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + wait
        for proc in alive:
            try:
                proc.popen.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
    for proc in processes:
        try:  # a node's own children left in its group after it exited
            os.killpg(proc.popen.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        proc._log.close()


class _Tail:
    """Copies new lines of a log file to a stream (the coordinator's progress)."""

    def __init__(self, path: Path, stream: TextIO | None) -> None:
        self.path, self.stream, self.offset = path, stream, 0

    def pump(self) -> None:
        if self.stream is None or not self.path.exists():
            return
        with self.path.open("rb") as fh:
            fh.seek(self.offset)
            data = fh.read()
        end = data.rfind(b"\n") + 1
        if end:
            self.stream.write(data[:end].decode(errors="replace"))
            self.stream.flush()
            self.offset += end


class Supervisor:
    """Starts the fleet's processes (late ones when due) into ``processes`` and watches
    them: a planned kill is noted and, when the plan restarts the robot, followed by a
    fresh process; any other exit before the coordinator's is a :class:`FleetError`.

    ``placement`` says where each process runs: one isolation for a whole fleet, or a
    host namespace per process for a fleet spread over a LAN (``gaca_ros.ros.runner.netns``).
    Each process is in ``processes`` as soon as it runs, so the caller's
    :func:`stop_processes` stops them also when a later one fails to start.

    A late process's ``delay`` counts from the moment ``work_began`` first returns True
    (e.g. the coordinator sent its first world), so it arrives mid-work however long the
    fleet took to start; without ``work_began`` it counts from this supervisor's start.
    """

    def __init__(self, specs: Sequence[NodeSpec], processes: list[FleetProcess], *,
                 run_dir: Path, env: Mapping[str, str],
                 placement: Callable[[NodeSpec], Host],
                 work_began: Callable[[], bool] | None = None) -> None:
        self.processes = processes
        self.killed: list[str] = []
        self.restarted: list[str] = []
        self._run_dir, self._env, self._placement = run_dir, env, placement
        self._work_began = work_began
        self._began: float | None = time.monotonic() if work_began is None else None
        self._late = [spec for spec in specs if spec.delay > 0]
        #: (monotonic time it is due, process to start, whether it replaces a killed one)
        self._due: list[tuple[float, NodeSpec, bool]] = []
        self._start_late()
        for spec in specs:
            if spec.delay <= 0:
                self.processes.append(self._spawn(spec))
        self._coordinator = self.processes[-1]
        self._watched = [p for p in self.processes if p is not self._coordinator]

    def wait(self, *, started: float, timeout: float | None,
             monitor: Callable[[Sequence[FleetProcess]], None] | None = None,
             progress: TextIO | None = None) -> int:
        """The coordinator's exit code; a FleetError if another process dies unplanned or
        the whole run exceeds ``timeout`` (seconds since ``started``). The coordinator's
        log is copied to ``progress`` meanwhile."""
        tail = _Tail(self._coordinator.log_path, progress)
        while True:
            tail.pump()
            for proc in self.processes:
                proc.sample()
            if monitor is not None:
                monitor([p for p in self.processes if p.popen.poll() is None])
            code = self._coordinator.popen.poll()
            if code is not None:
                tail.pump()
                return code
            self._check(time.monotonic())
            if timeout is not None and time.monotonic() - started > timeout:
                raise FleetError(f"the fleet did not finish within {timeout} s")
            time.sleep(0.1)

    def _start_late(self) -> None:
        """Schedule the late processes once the work began."""
        if self._began is None and self._work_began is not None and self._work_began():
            self._began = time.monotonic()
        if self._began is not None:
            self._due += [(self._began + spec.delay, spec, False) for spec in self._late]
            self._late = []

    def _check(self, now: float) -> None:
        self._start_late()
        for proc in list(self._watched):
            code = proc.popen.poll()
            if code is None:
                continue
            if not (proc.spec.planned_kill and code == -signal.SIGKILL):
                raise FleetError(f"{proc.spec.label} exited with code {code} before the "
                                 f"coordinator finished; see {proc.log_path}")
            self._watched.remove(proc)
            self.killed.append(proc.spec.label)
            if proc.spec.restart is not None:
                self._due.append((now + proc.spec.restart, proc.spec.replacement(), True))
        for entry in [e for e in self._due if e[0] <= now]:
            self._due.remove(entry)
            _, spec, replaces = entry
            proc = self._spawn(spec)
            self.processes.insert(-1, proc)  # the coordinator stays last
            self._watched.append(proc)
            if replaces:
                self.restarted.append(spec.label)

    def _spawn(self, spec: NodeSpec) -> FleetProcess:
        return start_node(spec, run_dir=self._run_dir, env=self._env,
                          isolation_=self._placement(spec))
