"""A coordinator's campaign: the jobs of a ROS experiment and the records they make.

Pure bookkeeping without rclpy, so it is tested without ROS; ``ros/nodes/coordinator.py``
only moves messages in and out of it. Each (world, algorithm label) pair is one *job*: the
world is published with its algorithm configuration, every agent's robot answers with its
result, and the robots' results are judged by ``core.metrics.judge_run`` - the very
function the in-process simulator uses - and turned into the :class:`~gaca_ros.lab.records.
Record` the in-process experiment writes (``transport="ros"``). A job's record is handed
out as soon as its run ends, with the world's optimum if it is already known; when the
oracle's optimum arrives later the record is handed out again with it (the records file
keeps the last line of each key, see ``records.latest``), so a coordinator killed mid-run
leaves every finished job on disk. Jobs run one after another; the oracle works on earlier
worlds meanwhile, so it never holds the robots up.

More (design notes, measurements): docs/modules.md, ``gaca_ros.lab.campaign``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Sequence

from gaca_ros.wire import codec
from gaca_ros.wire.codec import DEFAULT_MAX_BYTES, OracleMessage, ResultMessage, WorldMessage
from gaca_ros.core.metrics import judge_run
from gaca_ros.core.simulator import RunResult
from gaca_ros.core.world import World
from gaca_ros.lab.experiment import Optimum, pending_work
from gaca_ros.lab.records import Record, record_from_run, with_optimum
from gaca_ros.service import (CENTRALIZED, ORACLE_LABEL, InputError, RunSettings,
                              algorithm_options, label_settings)


@dataclass
class Job:
    """One world run with one algorithm label (or, with the oracle's label, the oracle only)."""

    world: World
    label: str
    message: WorldMessage
    results: dict[int, ResultMessage] = field(default_factory=dict)
    published: float | None = None
    finished: float | None = None
    run: RunResult | None = None
    #: Its record was handed out; ``final``: with the world's optimum as it will stay.
    recorded: bool = False
    final: bool = False
    #: Times it was published; the foreign world that arrived while it ran, if any.
    attempts: int = 0
    contested_by: str | None = None

    @property
    def robots(self) -> int:
        """Results this job waits for: every agent's robot, none for an oracle-only job."""
        return 0 if self.label == ORACLE_LABEL else self.world.n_agents

    @property
    def lost(self) -> list[int]:
        """Agents a robot which did report names lost, unless they reported convergence
        themselves: the survivors finished without them (see the module docstring). A lost
        robot's own late, unconverged report (it came back after the others had stopped)
        does not count against the survivors' allocation."""
        named = {p for r in self.results.values() for p in r.counters.lost_peers}
        return sorted(i for i in named.intersection(range(self.robots))
                      if i not in self.results or not self.results[i].converged)

    @property
    def complete(self) -> bool:
        """Every agent has reported or is lost."""
        return len(self.results) + len(self.lost) >= self.robots


@dataclass
class WorldEntry:
    """One world of the campaign: its jobs, whether it needs the oracle, its optimum."""

    world: World
    jobs: list[Job]
    write_oracle: bool
    known: Optimum | None
    #: Records of earlier runs (a resumed campaign) still without an optimum: written
    #: again with it when it arrives.
    earlier: list[Record] = field(default_factory=list)
    oracle: OracleMessage | None = None
    oracle_given_up: bool = False
    written: bool = False

    @property
    def needs_oracle(self) -> bool:
        return self.known is None and not self.oracle_given_up

    @property
    def settled(self) -> bool:
        """The world's optimum is what it will stay: known, answered or given up."""
        return self.oracle is not None or not self.needs_oracle


class Campaign:
    """The jobs of one coordinator run and the records they make.

    ``done`` are the records already in the output: finished (world, label) pairs are not
    run again, and a recorded oracle optimum is reused rather than solved again. Messages
    longer than ``max_bytes`` are refused by the decoders (``codec.CodecError``).
    """

    def __init__(self, worlds: Sequence[World], labels: Sequence[str], done: Sequence[Record],
                 *, settings: RunSettings, run_id: str, use_oracle: bool,
                 max_bytes: int = DEFAULT_MAX_BYTES) -> None:
        remote = [label for label in labels if label in CENTRALIZED and label != ORACLE_LABEL]
        if remote:
            raise InputError(f"{', '.join(remote)}: centralized solvers run in-process only "
                             "(--transport inproc); over ROS only the oracle node solves")
        self.settings = settings
        self.max_bytes = max_bytes
        self.entries: list[WorldEntry] = []
        self.jobs: list[Job] = []
        #: The last record handed out by :meth:`ready_records` per key, for the summary.
        self.written: dict[tuple[str, str], Record] = {}
        self._by_id: dict[str, Job] = {}
        order = {world.name: index for index, world in enumerate(worlds)}
        work = sorted(pending_work(worlds, labels, done), key=lambda t: order[t[0].name])
        unsettled: dict[str, list[Record]] = {}
        for record in done:
            if record.optimum is None and record.algorithm != ORACLE_LABEL:
                unsettled.setdefault(record.world, []).append(record)
        for world, missing, known in work:
            index = order[world.name]
            wanted = use_oracle and known is None
            if not use_oracle:
                known = known or (None, False)
            robot_labels = [label for label in missing if label != ORACLE_LABEL]
            write_oracle = ORACLE_LABEL in missing and use_oracle
            jobs = [self._job(world, index, label, wanted, run_id)
                    for label in (robot_labels or ([ORACLE_LABEL] if wanted else []))]
            if not jobs:
                continue
            earlier = unsettled.get(world.name, []) if wanted else []
            self.entries.append(WorldEntry(world, jobs, write_oracle, known, earlier))
            self.jobs.extend(jobs)
        #: Every world id this campaign publishes -> its world (what answers are checked on).
        self._worlds_by_id = {wid: job.world for wid, job in self._by_id.items()}
        self._next = 0
        self._retry: list[Job] = []

    def _job(self, world: World, index: int, label: str, oracle: bool, run_id: str) -> Job:
        algorithm, s = label_settings(label, self.settings)
        options = {} if label == ORACLE_LABEL else algorithm_options(algorithm, s)
        message = WorldMessage(
            world_id=f"{run_id}:{index}:{label}", world=world, algorithm=algorithm,
            options=options, topology=s.topology, loss=s.loss, seed=s.seed,
            max_rounds=s.max_rounds, refine=s.refine, oracle=oracle, label=label)
        job = Job(world, label, message)
        self._by_id[message.world_id] = job
        return job

    def decode_result(self, text: str) -> ResultMessage:
        """A robot's result about one of this campaign's worlds (``CodecError`` if not)."""
        return codec.default_codec().decode_result(text, worlds=self._worlds_by_id,
                                                   max_bytes=self.max_bytes)

    def decode_oracle(self, text: str) -> OracleMessage:
        """The oracle's answer about one of this campaign's worlds (``CodecError`` if not)."""
        return codec.default_codec().decode_oracle(text, worlds=self._worlds_by_id,
                                                   max_bytes=self.max_bytes)

    def owns(self, world_id: str) -> bool:
        """Whether ``world_id`` is one of this campaign's (else another coordinator's)."""
        return world_id in self._by_id

    def next_job(self) -> Job | None:
        """The next job to publish: a superseded one first, then in world order; None when
        all were published."""
        if self._retry:
            job = self._retry.pop(0)
        elif self._next < len(self.jobs):
            job = self.jobs[self._next]
            self._next += 1
        else:
            return None
        job.attempts += 1
        return job

    def requeue(self, job: Job) -> None:
        """Run ``job`` again: another coordinator's world superseded it on the robots, so
        what it has is no verdict on them (its results are forgotten). It goes out under a
        new world id, so no robot takes it for the one it has already seen."""
        job.results.clear()
        job.published = job.finished = None
        job.contested_by = None
        base = job.message.world_id if job.attempts <= 1 else \
            job.message.world_id.rsplit("~", 1)[0]
        job.message = replace(job.message, world_id=f"{base}~{job.attempts + 1}")
        self._by_id[job.message.world_id] = job
        self._worlds_by_id[job.message.world_id] = job.world
        self._retry.append(job)

    def add_result(self, msg: ResultMessage, now: float) -> Job | None:
        """File a robot's result; returns its job (only results of published jobs count)."""
        job = self._by_id.get(msg.world_id)
        if job is None or job.published is None or job.run is not None:
            return None
        job.results.setdefault(msg.robot, msg)
        job.finished = now
        return job

    def finish(self, job: Job, now: float, *, timeout: float | None = None,
               why: str | None = None) -> RunResult:
        """Close ``job`` with the results it has (``timeout`` or ``why``: why some are
        missing)."""
        assert job.published is not None
        job.run = job_run(job, seconds=(job.finished or now) - job.published, timeout=timeout,
                          why=why)
        return job.run

    @property
    def pending(self) -> bool:
        """Jobs are left to publish (new or run again)."""
        return bool(self._retry) or self._next < len(self.jobs)

    def add_oracle(self, msg: OracleMessage) -> None:
        for entry in self.entries:
            if entry.world.name == msg.world and entry.oracle is None and entry.needs_oracle:
                entry.oracle = msg

    def awaiting_oracle(self) -> list[WorldEntry]:
        return [e for e in self.entries if not e.written and e.needs_oracle and e.oracle is None]

    def give_up_oracle(self) -> None:
        """Record the worlds still without an optimum as having none (the oracle is late)."""
        for entry in self.awaiting_oracle():
            entry.oracle_given_up = True

    def ready_records(self) -> list[list[Record]]:
        """Records to write now, each world's together: every job whose run has just ended
        (with the optimum if the world's is settled), and, once the optimum arrives, the
        records written before it again with it, plus the oracle's own record."""
        out = []
        for entry in self.entries:
            if entry.written:
                continue
            optimum, proven, oracle_run = self._optimum(entry)
            rewrite = entry.settled and optimum is not None
            jobs = [job for job in entry.jobs if job.run is not None and job.label !=
                    ORACLE_LABEL and (not job.recorded or (rewrite and not job.final))]
            batch = [self._record(entry, label=job.label, run=job.run, optimum=optimum,
                                  proven=proven) for job in jobs if job.run is not None]
            for job in jobs:
                job.recorded, job.final = True, entry.settled
            if entry.settled and all(job.run is not None for job in entry.jobs):
                entry.written = True
                if optimum is not None:
                    batch.extend(with_optimum(r, optimum, proven=proven) for r in entry.earlier)
                if entry.write_oracle and oracle_run is not None and \
                        oracle_run.cost is not None:
                    batch.append(self._record(entry, label=ORACLE_LABEL, run=oracle_run,
                                              optimum=optimum, proven=proven))
            if batch:
                out.append(batch)
                for record in batch:
                    self.written[record.key] = record
        return out

    @staticmethod
    def _optimum(entry: WorldEntry) -> tuple[float | None, bool, RunResult | None]:
        """(optimum, proven, the oracle's run) of a world as far as they are known."""
        if entry.oracle is None:
            optimum, proven = entry.known or (None, False)
            return optimum, proven, None
        oracle_run = oracle_as_run(entry.oracle, entry.world)
        proven = bool(entry.oracle.optimal) and oracle_run.cost is not None
        return oracle_run.cost, proven, oracle_run

    def _record(self, entry: WorldEntry, *, label: str, run: RunResult,
                optimum: float | None, proven: bool) -> Record:
        return record_from_run(entry.world, run, label, optimum=optimum, proven=proven,
                               transport="ros", topology=self.settings.topology,
                               loss=self.settings.loss)

    @property
    def done(self) -> bool:
        return not self.pending and all(e.written for e in self.entries)

    def progress(self, job: Job) -> str:
        """One log line about a closed job: its place in the campaign and its outcome."""
        run = job.run
        assert run is not None
        done = sum(j.run is not None for j in self.jobs)
        status = f"cost {run.cost:.3f}" if run.cost is not None else f"FAILED: {run.reason}"
        return (f"[{done}/{len(self.jobs)}] {job.world.name} {job.label}: {status}, "
                f"iterations {run.iterations}, {run.seconds:.3f} s")

    def summary(self, *, seconds: float) -> dict[str, Any]:
        """The run's summary: counts, failures and ROS wall time per world."""
        records = list(self.written.values())
        failed = [f"{r.world} {r.algorithm}: {r.reason}" for r in records if not r.converged]
        walls = [r.seconds for r in records if r.algorithm != ORACLE_LABEL and r.converged]
        return {
            "jobs": len(self.jobs), "records": len(records), "failed": len(failed),
            "failures": failed[:20], "seconds": round(seconds, 3),
            "world_seconds_mean": round(sum(walls) / len(walls), 4) if walls else None,
            "world_seconds_max": round(max(walls), 4) if walls else None,
        }


@dataclass
class ForeignWorld:
    """A world another coordinator published on this fleet's world topic."""

    world_id: str
    world: World
    seen: float
    reported: set[int] = field(default_factory=set)


class Traffic:
    """Other coordinators' worlds on the same robots, so this one takes turns with them.

    A robot runs the newest world it hears, so a world another coordinator publishes while
    one of ours runs supersedes ours on the robots: ours is then *contested*. Whichever of
    the two the robots finish decides it: if theirs completes (every agent reported) ours
    lost and is run again (:meth:`Campaign.requeue`), never recorded as a robot timeout.
    A coordinator publishes only while no foreign world is in flight, and waits ``backoff``
    seconds after one ends, so the one whose world just ended goes first and the two do
    not collide again. A foreign world no longer counts once ``timeout`` seconds passed.
    """

    def __init__(self, *, timeout: float, backoff: float) -> None:
        self.timeout, self.backoff = timeout, backoff
        self.current: ForeignWorld | None = None
        self._ended: float | None = None
        #: Every foreign world id seen, so a re-delivery is not taken for a new one.
        self.seen_ids: set[str] = set()

    def world(self, world_id: str, world: World, now: float) -> bool:
        """Note a foreign world; False for a re-delivery of one seen before."""
        if world_id in self.seen_ids:
            return False
        self.seen_ids.add(world_id)
        self.current = ForeignWorld(world_id, world, now)
        return True

    def result(self, world_id: str, robot: int, now: float) -> bool:
        """Note a robot's result about a foreign world; True when it completes that world."""
        current = self.current
        if current is None or current.world_id != world_id:
            return False
        current.reported.add(robot)
        if len(current.reported) >= current.world.n_agents:
            self.current, self._ended = None, now
            return True
        return False

    def busy(self, now: float) -> bool:
        """A foreign world is in flight, or ended less than ``backoff`` seconds ago."""
        current = self.current
        if current is not None and now - current.seen > self.timeout:
            self.current, self._ended = None, current.seen + self.timeout
        if self.current is not None:
            return True
        return self._ended is not None and now - self._ended < self.backoff


def job_run(job: Job, *, seconds: float, timeout: float | None = None,
            why: str | None = None) -> RunResult:
    """The robots' results of one job as the simulator's :class:`RunResult`.

    The robots must all have stopped on convergence at the same round (or be lost); the
    rest of the verdict is ``core.metrics.judge_run``'s, as in the simulator. Missing
    results are put down to ``why``, else to ``timeout``.
    """
    world, msg = job.world, job.message
    n = world.n_agents
    lost = job.lost
    results = {i: r for i, r in sorted(job.results.items()) if i not in lost}
    routes = [list(results[i].route) if i in results else [] for i in range(n)]
    iterations = sorted({r.iterations for r in results.values() if r.iterations is not None})
    missing = [i for i in range(n) if i not in results and i not in lost]
    stopped = False
    reason: str | None
    if missing:
        reason = why or f"no result from robot(s) {missing[:10]} within {timeout} s"
    elif len(iterations) > 1:
        reason = f"robots stopped at different rounds {iterations}"
    else:
        stopped = bool(results) and all(r.converged for r in results.values())
        reason = next((r.reason for r in results.values() if r.reason), None)
    verdict = judge_run(world, routes, [r.owners for r in results.values()], lost=lost,
                        stopped=stopped, reason=reason)
    extra: dict[str, Any] = {"lost": lost} if lost else {}
    extra["ros"] = ros_counters(job, rounds=max((r.rounds for r in results.values()),
                                                default=0))
    return RunResult(world.name, msg.algorithm, verdict.cost, routes,
                     iterations[-1] if iterations else None, verdict.converged, seconds,
                     msg.refine, reason=verdict.reason, extra=extra)


def ros_counters(job: Job, *, rounds: int) -> dict[str, Any]:
    """The transport figures of every robot that reported, summed (``extra["ros"]``)."""
    counters = [r.counters for r in job.results.values()]
    dropped: dict[str, int] = {}
    for c in counters:
        for key, value in c.dropped.items():
            dropped[key] = dropped.get(key, 0) + value
    return {
        "world_id": job.message.world_id,
        "rounds": rounds,
        "messages": sum(c.sent for c in counters),
        "bytes": sum(c.sent_bytes for c in counters),
        "resends": sum(c.resends for c in counters),
        "timeouts": sum(c.timeouts for c in counters),
        "catch_ups": sum(c.catch_ups for c in counters),
        "lost_peers": sorted({p for c in counters for p in c.lost_peers}),
        "dropped": dropped,
    }


def oracle_as_run(msg: OracleMessage, world: World) -> RunResult:
    """The oracle's answer as ``OracleResult.as_run`` makes it in-process."""
    routes = [list(r) for r in msg.routes] or [[] for _ in range(world.n_agents)]
    return RunResult(world.name, ORACLE_LABEL, msg.cost, routes, iterations=None,
                     converged=msg.cost is not None, seconds=msg.seconds, reason=msg.error,
                     extra={"optimal": msg.optimal, "gap": msg.gap})
