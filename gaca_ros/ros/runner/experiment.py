"""Scripted ROS experiments: robots, oracle and coordinator as processes, isolated DDS.

:func:`run_ros_experiment` is what ``gaca experiment --transport ros`` calls, with one
:class:`FleetConfig`. It describes the fleet (:func:`~gaca_ros.ros.runner.spec.fleet_nodes`;
the launch file uses the same description through :mod:`gaca_ros.ros.runner.launch_args`),
leases a domain id (:mod:`gaca_ros.ros.runner.domain`), isolates DDS
(:mod:`gaca_ros.ros.runner.netns`), starts and watches the processes
(:mod:`gaca_ros.ros.runner.supervise`) until the coordinator finishes, and tears
every process down, also on Ctrl-C, SIGTERM or a failure.

More (design notes, measurements): docs/modules.md, ``gaca_ros.ros.runner.experiment``.
"""

from __future__ import annotations

import json
import shutil
import signal
import tempfile
import threading
import time
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence, TextIO

from gaca_ros.core.world import World, dump_worlds, load_worlds
from gaca_ros.lab.records import Record, read_records
from gaca_ros.ros.runner.domain import DomainLease
from gaca_ros.ros.runner.spec import FaultPlan, FleetError, NodeSpec, fleet_nodes, parse_fault
from gaca_ros.ros.runner.netns import Isolation, dds_env, isolation
from gaca_ros.ros.protocol.rounds import RoundTiming
from gaca_ros.ros.runner.supervise import FleetProcess, Supervisor, stop_processes
from gaca_ros.service import ORACLE_LABEL, RunSettings

__all__ = ["FaultPlan", "FleetConfig", "FleetError", "FleetSummary", "RoundTiming",
           "parse_fault", "run_ros_experiment"]


@dataclass
class FleetSummary:
    """What a fleet run leaves besides its records file."""

    exit_code: int
    coordinator: dict[str, Any]
    records: list[Record]
    isolation: str
    domain_id: int
    seconds: float
    startup_seconds: float | None
    peak_rss_mb: dict[str, float]
    run_dir: Path | None
    killed: list[str] = field(default_factory=list)
    restarted: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.exit_code == 0


def _sigterm_as_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


@dataclass
class FleetSession:
    """A leased domain and an isolation for one scripted fleet, and its processes."""

    domain_id: int
    isolation: Isolation
    run_dir: Path
    processes: list[FleetProcess] = field(default_factory=list)

    def start(self, specs: Sequence[NodeSpec], env: Mapping[str, str], *,
              work_began: Callable[[], bool] | None = None) -> Supervisor:
        """Start ``specs`` in this session's isolation under one supervisor (late ones
        ``delay`` seconds after ``work_began``, see :class:`Supervisor`)."""
        iso = self.isolation
        return Supervisor(specs, self.processes, run_dir=self.run_dir, env=env,
                          placement=lambda spec: iso, work_began=work_began)


@contextmanager
def fleet_session(run_dir: Path, *, isolation_mode: str, keep: bool,
                  progress: TextIO | None, domain: int | None = None
                  ) -> Iterator[FleetSession]:
    """The life of a scripted fleet (experiments and ``gaca fleet`` alike): lease a domain
    (unless given ``domain``, the caller's), isolate, take SIGTERM as Ctrl-C; on the way out
    stop every process, whatever happened, and remove ``run_dir`` after a clean run unless
    ``keep`` (otherwise say where the logs are)."""
    ok = False
    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _sigterm_as_interrupt) if in_main else None
    session: FleetSession | None = None
    try:
        with ExitStack() as stack:
            domain_id = domain if domain is not None else \
                stack.enter_context(DomainLease()).domain_id
            iso = isolation(isolation_mode)
            stack.callback(iso.close)
            session = FleetSession(domain_id, iso, run_dir)
            yield session
            ok = True
    finally:
        stop_processes(session.processes if session is not None else [])
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        if ok and not keep:
            shutil.rmtree(run_dir, ignore_errors=True)
        elif not ok and progress is not None:
            progress.write(f"fleet logs kept in {run_dir}\n")


@dataclass(frozen=True)
class FleetConfig:
    """Everything a fleet run is configured by, besides its worlds, labels and output.

    ``settings``: how each world is run (topology, simulated loss and delay, seed,
    max_rounds, solver, time_limit). ``robots`` defaults to the largest world's agent count;
    ``robots_per_process`` robots share one process. ``timing``: the robots' round timing.
    ``inject_loss``: each robot drops that share of the states it receives (fault
    injection, unlike the simulator's ``settings.loss``). ``world_timeout``,
    ``oracle_timeout`` and ``startup_timeout`` go to the coordinator; ``timeout`` bounds the
    whole run. ``isolation``: ``auto``, ``netns`` or ``localhost`` (see
    :func:`~gaca_ros.ros.runner.netns.isolation`). ``run_dir`` keeps parameter files and logs
    there (default: a temporary directory, removed on success). ``faults`` kills, restarts
    and delays robot processes (see :class:`FaultPlan`). ``keystore``: a keystore directory
    (``gaca keystore create``) every node signs and verifies with (None: signing off).
    """

    settings: RunSettings = field(default_factory=RunSettings)
    robots: int | None = None
    robots_per_process: int = 1
    timing: RoundTiming = field(default_factory=RoundTiming)
    inject_loss: float = 0.0
    world_timeout: float = 60.0
    oracle_timeout: float = 300.0
    startup_timeout: float = 60.0
    timeout: float | None = None
    isolation: str = "auto"
    run_dir: str | Path | None = None
    faults: FaultPlan = field(default_factory=FaultPlan)
    keystore: str | Path | None = None

    def __post_init__(self) -> None:
        if not 0.0 <= self.inject_loss < 1.0:
            raise ValueError(f"inject_loss must be in [0, 1), got {self.inject_loss!r}")
        if self.robots is not None and self.robots < 1:
            raise ValueError(f"robots must be at least 1, got {self.robots}")

    def with_(self, **changes: Any) -> FleetConfig:
        """A copy with ``changes`` applied and validated again."""
        return replace(self, **changes)


def run_ros_experiment(
    worlds: Sequence[World] | str | Path,
    labels: Sequence[str],
    out: str | Path,
    config: FleetConfig = FleetConfig(),
    *,
    progress: TextIO | None = None,
    monitor: Callable[[Sequence[FleetProcess]], None] | None = None,
) -> FleetSummary:
    """Run ``labels`` on ``worlds`` over ROS as ``config`` says; append the records to ``out``.

    ``labels`` are record labels as ``experiment.parse_algorithms`` returns them; the oracle
    runs when ``milp`` is among them. Worlds already in ``out`` are skipped (resume). The
    coordinator's log is copied to ``progress``; ``monitor`` is called with the live
    processes every poll (about 10 Hz), e.g. to sample their memory over a long run.

    Returns the summary, whose ``exit_code`` is the coordinator's (0: every record
    converged, 1: some did not). Raises :class:`FleetError` when the fleet itself fails
    (a process died unplanned, a time limit passed, bad input); ``KeyboardInterrupt`` on
    Ctrl-C or SIGTERM. Every process is stopped before this returns or raises; the run
    directory (parameter files, one log per process) is removed on success and kept
    otherwise.
    """
    settings, timing = config.settings, config.timing
    if not isinstance(worlds, (str, Path)):
        world_list = list(worlds)
    else:
        world_list = load_worlds(worlds)
    if not world_list:
        raise ValueError("no worlds to run")
    robots = config.robots or max(w.n_agents for w in world_list)
    use_oracle = ORACLE_LABEL in labels
    started = time.monotonic()
    keep = config.run_dir is not None
    directory = Path(config.run_dir) if config.run_dir is not None else Path(
        tempfile.mkdtemp(prefix="gaca-fleet-"))
    directory.mkdir(parents=True, exist_ok=True)
    out = Path(out).resolve()
    (directory / "worlds.json").write_text(dump_worlds(world_list), encoding="utf-8")
    summary_path = directory / "summary.json"
    started_path = directory / "started"  # the coordinator's: late robots count from it
    started_path.unlink(missing_ok=True)  # a kept run directory's earlier run
    specs = fleet_nodes(
        robots=robots, robots_per_process=config.robots_per_process,
        coordinator={"worlds_file": str(directory / "worlds.json"), "out": str(out),
                     "algorithms": ",".join(labels), "topology": settings.topology,
                     "loss": float(settings.loss), "seed": int(settings.seed),
                     "max_rounds": int(settings.max_rounds or 0),
                     "world_timeout": float(config.world_timeout),
                     "oracle_timeout": float(config.oracle_timeout),
                     "startup_timeout": float(config.startup_timeout),
                     "summary_path": str(summary_path),
                     "started_path": str(started_path)},
        oracle={"solver": settings.solver, "time_limit": float(settings.time_limit),
                "log_path": str(out.with_suffix(".oracle.jsonl"))} if use_oracle else None,
        robot={"round_timeout": timing.round_timeout,
               "dropout_timeout": timing.dropout_timeout,
               "resend_period": timing.resend_period,
               "inject_loss": float(config.inject_loss),
               "inject_delay": float(settings.delay)},
        faults=config.faults,
        keystore=None if config.keystore is None else str(Path(config.keystore).resolve()))
    with fleet_session(directory, isolation_mode=config.isolation, keep=keep,
                       progress=progress) as session:
        env = dds_env(session.domain_id)
        spawned = time.time()
        supervisor = session.start(specs, env, work_began=started_path.exists)
        processes = session.processes
        coordinator = processes[-1]
        code = supervisor.wait(started=started, timeout=config.timeout, monitor=monitor,
                               progress=progress)
        rss = {p.spec.label: p.peak_rss_mb for p in processes if p.peak_rss_mb is not None}
        if code not in (0, 1):
            raise FleetError(f"coordinator exited with code {code}; see "
                             f"{coordinator.log_path}")
        report = json.loads(summary_path.read_text(encoding="utf-8"))
        first = report.get("first_job_at")
        return FleetSummary(
            exit_code=code, coordinator=report, records=read_records(out),
            isolation=session.isolation.mode, domain_id=session.domain_id,
            seconds=time.monotonic() - started,
            startup_seconds=None if first is None else first - spawned,
            peak_rss_mb=rss, run_dir=None if not keep else directory,
            killed=supervisor.killed, restarted=supervisor.restarted)
