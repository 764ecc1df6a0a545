"""``gaca fleet``: a whole simulated fleet in mode fleet, isolated, observed, torn down.

:func:`run_fleet` leases a domain id, isolates DDS in the fleet's private network
namespace (the project's :mod:`~gaca_ros.ros.runner.netns`; DDS never leaves the machine) and
starts, under the project's :class:`~gaca_ros.ros.runner.supervise.Supervisor`, the simulated
fleet (which starts the robot processes, see :mod:`gaca_ros.ros.nodes.fleet_sim`), the task
feeder and the observer. The run ends when the observer has seen every task done (or its
deadline pass; a serving fleet, ``serve``: when interrupted); every process is then stopped.
What the observer saw becomes ``gaca online``'s outputs (:mod:`.report`), beside the
in-process online run of the same scenario.

The fleet is signed unless told otherwise: without a ``keystore`` (and not ``insecure``)
:func:`run_fleet` creates one for the run in its run directory (docs/trust.md).
More (design notes, measurements): docs/modules.md, ``gaca_ros.ros.runner.fleet_mode``.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence, TextIO

from gaca_ros.core.online.robot import OnlineSettings
from gaca_ros.core.online.scenario import Scenario, load_scenario
from gaca_ros.ros.protocol import params
from gaca_ros.ros.runner.experiment import fleet_session
from gaca_ros.ros.protocol.fleet_params import FEEDER, FLEET_ROBOT, FLEET_SIM, OBSERVER
from gaca_ros.ros.runner.spec import FleetError, NodeSpec
from gaca_ros.ros.runner.netns import dds_env
from gaca_ros.ros.runner.supervise import FleetProcess, stop_processes
from gaca_ros.wire.trust import create_keystore


@dataclass(frozen=True)
class ModeSpec(NodeSpec):
    """A fleet-mode process: a module of :mod:`gaca_ros.ros.nodes`; ``restartable``
    processes may be SIGKILLed from outside and come back after ``restart`` seconds."""

    module_name: str = ""
    restartable: bool = False

    @property
    def module(self) -> str:
        return self.module_name

    @property
    def planned_kill(self) -> bool:
        return self.restartable

    def replacement(self) -> ModeSpec:
        return replace(self, label=f"{self.label}-restart", delay=0.0)


@dataclass(frozen=True)
class WallTiming:
    """Wall-clock margins of a run, scaled by the time scale into ROS-time parameters."""

    dropout: float = 2.0
    heartbeat: float = 0.4
    #: silence of a roster member after which an allocation round goes on without it (a
    #: member that is heard, however slow, is waited for); as long as the dropout, so the
    #: round that goes on is the one that drops the member and restarts the epoch: a round
    #: that went on with a member still in the roster could end in an allocation the
    #: roster does not share (measured: tasks done twice under a load average of 40)
    round_timeout: float = 2.0

    def effective(self, scale: float, settings: OnlineSettings) -> OnlineSettings:
        """The online rules the robots run by: dropout and heartbeat no shorter than the
        wall margins at this time scale (the in-process comparison uses the same)."""
        return replace(settings, dropout=max(settings.dropout, self.dropout * scale),
                       heartbeat=max(settings.heartbeat, self.heartbeat * scale))

    def robot(self, scale: float, settings: OnlineSettings) -> dict[str, float]:
        rules = self.effective(scale, settings)
        return {"dropout_timeout": rules.dropout, "heartbeat": rules.heartbeat,
                "round_timeout": self.round_timeout * scale,
                "round_time": rules.round_time}


@dataclass(frozen=True)
class FleetModeConfig:
    """How ``gaca fleet`` runs a scenario.

    ``algorithm``: gaca or cbba; ``exchange``: its exchange phase. ``time_scale``:
    simulated seconds per wall second. ``robots_per_process``: initial robots sharing one
    process. ``record``: write a bag.
    ``deadline``: scenario seconds after which the run ends undone (None: derived from
    the scenario). ``timeout``: wall seconds for the whole run (None: none).
    ``settings``: the online rules (round time, dropout, heartbeat, discovery, tolerance,
    re-allocation, delivery: at most once by default), as ``gaca online`` takes them.
    ``wall``: wall-clock margins.
    ``cancels``: (task, scenario time) the feeder cancels. ``feeder_restart``: seconds after
    which the supervisor restarts a feeder that was SIGKILLed (None: a dead feeder fails
    the run). ``isolation`` and ``run_dir`` as for
    :class:`~gaca_ros.ros.runner.experiment.FleetConfig`.
    ``keystore``: the fleet's keystore directory; None: one is created for the run, unless
    ``insecure`` (nothing sealed or checked).
    ``serve``: keep running after the scenario, taking tasks from outside, until SIGINT or
    SIGTERM; ``domain``: the ROS domain id to run on (None: a leased one).
    ``udp``: in a namespace of its own, carry DDS data over UDP on the loopback, where
    :mod:`~gaca_ros.ros.runner.cuts` can cut it (partition experiments, see
    :func:`fleet_env`); off by default, the transport every other fleet run is tested on.
    """

    algorithm: str = "gaca"
    exchange: bool = False
    time_scale: float = 10.0
    robots_per_process: int = 1
    record: bool = False
    deadline: float | None = None
    timeout: float | None = None
    settings: OnlineSettings = field(
        default_factory=lambda: OnlineSettings(delivery="at_most_once"))
    wall: WallTiming = field(default_factory=WallTiming)
    cancels: tuple[tuple[str, float], ...] = ()
    feeder_restart: float | None = None
    isolation: str = "auto"
    run_dir: str | Path | None = None
    keystore: str | Path | None = None
    insecure: bool = False
    serve: bool = False
    domain: int | None = None
    udp: bool = False

    @property
    def rules(self) -> OnlineSettings:
        """The online settings the robots actually run by (see :class:`WallTiming`)."""
        return self.wall.effective(self.time_scale, self.settings)

    def __post_init__(self) -> None:
        if self.algorithm not in ("gaca", "cbba"):
            raise ValueError(f"algorithm must be gaca or cbba, got {self.algorithm!r}")
        if not self.time_scale > 0:
            raise ValueError(f"time_scale must be positive, got {self.time_scale!r}")
        if self.robots_per_process < 1:
            raise ValueError("robots_per_process must be at least 1")
        if self.insecure and self.keystore is not None:
            raise ValueError("keystore and insecure exclude each other")
        if self.domain is not None and not 0 <= self.domain <= 232:
            raise ValueError(f"domain must be a ROS domain id 0..232, got {self.domain!r}")
        if self.udp and self.isolation in ("localhost", "none"):
            raise ValueError(f"udp needs a network namespace of the fleet's own (isolation "
                             f"auto or netns), got isolation {self.isolation!r}")


@dataclass
class FleetRun:
    """What a fleet run leaves: the observation, where things went, how it went."""

    exit_code: int
    observed: dict[str, Any]
    out: Path
    isolation: str
    domain_id: int
    seconds: float
    run_dir: Path | None
    peak_rss_mb: dict[str, float]
    restarted: list[str]


def robot_spec(ids: Sequence[int], extra: Mapping[str, Any]) -> NodeSpec:
    """The ``fleet_robot`` process of robots ``ids`` (one profile: ``extra`` holds their
    ``speed``, ``capabilities`` and ``capacity``, see ``fleet_sim.robot_groups``)."""
    values = {**extra, "robot_ids": list(ids)}
    label = f"robot_{ids[0]}" if len(ids) == 1 else f"robots_{ids[0]}-{ids[-1]}"
    return NodeSpec("fleet_robot", label, {**params.merged(FLEET_ROBOT, values),
                                     "use_sim_time": True})


def deadline_for(scenario: Scenario) -> float:
    """When a run that still has tasks open is given up (scenario seconds): long after
    any sane finish, as the in-process simulator's own deadline."""
    from gaca_ros.core.online.sim import _deadline

    return _deadline(scenario)


def fleet_specs(scenario_path: Path, directory: Path, config: FleetModeConfig,
                scenario: Scenario) -> list[NodeSpec]:
    """Sim, feeder and observer (last: its exit ends the run)."""
    scale = config.time_scale
    timing = config.wall.robot(scale, config.settings)
    keystore = {"keystore": "" if config.keystore is None else
                str(Path(config.keystore).resolve())}
    robot = {"algorithm": config.algorithm, "exchange": config.exchange,
             "objective": scenario.objective, "goal_tolerance": config.settings.tolerance,
             "discovery_rounds": config.settings.discovery_rounds,
             "reallocate": config.settings.reallocate,
             "delivery": config.settings.delivery,
             "fleet_size": config.settings.fleet_size or len(scenario.robots)
             + len(scenario.joins), **timing, **keystore}
    if scenario.map is not None:  # the robots take the map the sim publishes on /map
        robot.update({"map": "topic", "inflation_radius": scenario.map.inflation_radius})
    sim = {"scenario_file": str(scenario_path), "time_scale": float(scale),
           "run_dir": str(directory), "robot_parameters": json.dumps(robot),
           "robots_per_process": config.robots_per_process,
           "stall_timeout": timing["dropout_timeout"] / 2}
    feeder = {"scenario_file": str(scenario_path),
              "cancel": ",".join(f"{task}@{when}" for task, when in config.cancels),
              **keystore}
    deadline = config.deadline if config.deadline is not None else deadline_for(scenario)
    observer = {"scenario_file": str(scenario_path),
                "events_path": str(directory / "observed.json"),
                "bag_path": str(directory / "bag") if config.record else "",
                "deadline": 0.0 if config.serve else float(deadline), "serve": config.serve,
                "ready_path": str(directory / READY_FILE), "settle": 0.5 * scale,
                **keystore}

    def spec(label: str, module: str, table: Any, values: dict[str, Any],
             **kw: Any) -> ModeSpec:
        return ModeSpec("fleet_mode", label, {**params.merged(table, values),
                                              "use_sim_time": module != "fleet_sim"},
                        module_name=f"gaca_ros.ros.nodes.{module}", **kw)

    return [spec("fleet_sim", "fleet_sim", FLEET_SIM, sim),
            spec("task_feeder", "task_feeder", FEEDER, feeder, restart=config.feeder_restart,
                 restartable=config.feeder_restart is not None),
            spec("fleet_observer", "fleet_observer", OBSERVER, observer)]


#: What the observer writes in the run directory once the sim has started (every robot
#: heard): the sign that clients can reach the fleet.
READY_FILE = "ready.json"


def run_keystore(directory: Path, scenario: Scenario) -> Path:
    """A keystore for one run (``directory/keys``): every robot the scenario starts or
    joins, and the feeder's task source."""
    robots = [r for r, _ in scenario.robots] + [j.robot for j in scenario.joins]
    return create_keystore(directory / "keys", robots=max(robots) + 1).resolve()


def fleet_env(domain_id: int, *, private: bool = False) -> dict[str, str]:
    """The fleet's DDS environment: UDP on the loopback only. Measured here with 13
    processes: over Fast DDS's shared-memory transport some pairs of robots never heard
    each other for a whole run (each proposed rosters without the other, a livelock of
    epochs); with UDP alone every robot heard every other.

    rmw_fastrtps honours ``FASTDDS_BUILTIN_TRANSPORTS`` only outside the ``LOCALHOST``
    discovery range, where it installs shared memory and UDP itself (seen: every process
    held ``/dev/shm/fastrtps_port*`` and no state crossed the loopback). So a fleet in a
    namespace of its own (``private``: only a loopback, no other subnet to reach) runs with
    the ``SUBNET`` range, which there is the loopback, and its data goes over UDP, where
    ``netns`` cuts and loss reach it (``gaca_ros.ros.runner.cuts``).
    """
    env = {**dds_env(domain_id), "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
    if private:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"
    return env


@dataclass
class ReadyWatch:
    """Calls ``on_ready(domain)`` once, when the observer's ready file appears."""

    path: Path
    domain: int
    on_ready: Callable[[int], None] | None
    seen: bool = False

    def poll(self) -> None:
        if not self.seen and self.path.exists():
            self.seen = True
            if self.on_ready is not None:
                self.on_ready(self.domain)


def run_fleet(scenario_path: str | Path, out: str | Path,
              config: FleetModeConfig = FleetModeConfig(), *,
              progress: TextIO | None = None,
              monitor: Callable[[Sequence[FleetProcess], Path], None] | None = None,
              on_ready: Callable[[int], None] | None = None) -> FleetRun:
    """Run the scenario as a fleet (see the module docstring); outputs go to ``out``.

    ``monitor`` is called about 10 times a second with the live supervised processes and
    the run directory (whose ``robots.json`` names the robot processes), e.g. to signal a
    robot or sample memory; ``on_ready`` once with the domain id when the scenario starts
    (every robot heard). Raises :class:`FleetError` when the fleet itself fails;
    ``KeyboardInterrupt`` on Ctrl-C or SIGTERM (a serving fleet ends there: its outputs
    are what it observed), every process stopped first.
    """
    scenario_path = Path(scenario_path).resolve()
    scenario = load_scenario(scenario_path)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    keep = config.run_dir is not None
    directory = Path(config.run_dir) if config.run_dir is not None else Path(
        tempfile.mkdtemp(prefix="gaca-fm-"))
    directory.mkdir(parents=True, exist_ok=True)
    if config.record and (out / "bag").exists():
        raise FleetError(f"{out / 'bag'} exists; remove it or choose another --out")
    if config.keystore is None and not config.insecure:
        config = replace(config, keystore=run_keystore(directory, scenario))
    specs = fleet_specs(scenario_path, directory, config, scenario)
    started = time.monotonic()
    with fleet_session(directory, isolation_mode=config.isolation, keep=keep,
                       progress=progress, domain=config.domain) as session:
        mode = session.isolation.mode
        if config.udp and mode not in ("netns", "inherited"):
            # cuts and losses act on that loopback; without it a partition run cuts nothing
            raise FleetError(f"udp needs a network namespace of the fleet's own; isolation "
                             f"fell back to {mode!r} (run as root, or where unshare -n works)")
        # for tools that join the fleet from outside (a test, an operator's script)
        (directory / "fleet.json").write_text(json.dumps(
            {"domain_id": session.domain_id, "isolation": mode}), encoding="utf-8")
        supervisor = session.start(specs, fleet_env(session.domain_id, private=config.udp))
        ready = ReadyWatch(directory / READY_FILE, session.domain_id, on_ready)

        def watch(live: Sequence[FleetProcess]) -> None:
            ready.poll()
            if monitor is not None:
                monitor(live, directory)

        try:
            code = supervisor.wait(started=started, timeout=config.timeout, monitor=watch,
                                   progress=progress)
        except KeyboardInterrupt:
            if not config.serve:
                raise
            stop_processes(session.processes)  # SIGINT first: the observer writes its file
            code = 0
        rss = {p.spec.label: p.peak_rss_mb for p in session.processes
               if p.peak_rss_mb is not None}
        observed_path = directory / "observed.json"
        if not observed_path.exists():
            raise FleetError(f"the observer exited with code {code} and wrote nothing; "
                             f"see {directory}")
        observed = json.loads(observed_path.read_text(encoding="utf-8"))
        if config.record:
            shutil.move(str(directory / "bag"), str(out / "bag"))
        return FleetRun(code, observed, out, mode, session.domain_id,
                        time.monotonic() - started, directory if keep else None, rss,
                        supervisor.restarted)
