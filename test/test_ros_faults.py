"""Robot dropouts, restarts and late joins over the round protocol and over ROS.

Three levels: the round synchroniser on a fake bus (every algorithm, many kill rounds,
fast), the coordinator's bookkeeping of a job with lost robots (pure), and whole fleets of
processes whose robots are SIGKILLed, restarted and started late (``FaultPlan``).

The rule the tests pin down: a *planned* kill is a fault experiment - the survivors finish
a conflict-free allocation of every task and the record names the lost robot - while an
*unplanned* process death fails the fleet at once (``test_ros_fleet``); neither hangs.
"""

from __future__ import annotations

import importlib.util
import random
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import pytest

from gaca_ros.cli import main
from gaca_ros.wire.codec import Counters, ResultMessage, StateMessage, WorldMessage
from gaca_ros.core.algorithms import ALGORITHMS
from gaca_ros.core.generate import random_world
from gaca_ros.core.metrics import allocation_problems
from gaca_ros.core.simulator import Faults, simulate
from gaca_ros.core.world import dump_worlds
from gaca_ros.lab.records import read_records
from gaca_ros.ros.runner import experiment as fleet
from gaca_ros.ros.protocol import params
from gaca_ros.ros.nodes.coordinator import Job, job_run
from gaca_ros.ros.runner.experiment import FleetConfig, run_ros_experiment
from gaca_ros.ros.protocol.faults import FaultInjector, FaultSettings
from gaca_ros.ros.runner import supervise
from gaca_ros.ros.runner.spec import FaultPlan, fleet_nodes, parse_fault
from gaca_ros.ros.runner.supervise import FleetProcess, Supervisor
from gaca_ros.ros.protocol.rounds import Outcome, RoundSync, RoundTiming, start_world

WORLD = random_world(5, 10, seed=1, name="faults")
#: Short waits for a dead robot, as a fault experiment would set them.
QUICK = RoundTiming(round_timeout=1.0, dropout_timeout=3.0, resend_period=0.2)
#: A dropout timeout far beyond a restart, so the others wait for the robot to come back.
PATIENT = RoundTiming(round_timeout=0.5, dropout_timeout=60.0, resend_period=0.1)


# -------------------------------------------------------- the synchroniser's bus

@dataclass
class FaultBus:
    """Robots on one shared topic with a fake clock, and process faults: ``kill`` (robot
    -> round it never publishes: it dies instead, like ``kill_at_round``), ``restart``
    (robot -> seconds after its death a fresh robot starts) and ``late`` (robot ->
    seconds before it starts; its synchroniser exists ``match`` seconds earlier and
    buffers what it hears, as the node's does while DDS matches)."""

    world: WorldMessage
    timing: RoundTiming
    kill: dict[int, int] = field(default_factory=dict)
    restart: dict[int, float] = field(default_factory=dict)
    late: dict[int, float] = field(default_factory=dict)
    match: float = 0.3
    seed: int = 0
    now: float = 0.0
    first_rounds: dict[int, int] = field(default_factory=dict)

    def run(self, max_steps: int = 400_000) -> dict[int, RoundSync]:
        rng = random.Random(self.seed)
        robots: dict[int, RoundSync] = {}
        pending = {i: self.late.get(i, 0.0) for i in range(self.world.world.n_agents)}
        waiting: dict[int, float] = {}  # created, not started
        queue: list[StateMessage] = []

        def post(robot: int, messages: list[StateMessage]) -> None:
            for m in messages:
                if robot in self.kill and m.round >= self.kill[robot] and robot in robots:
                    del robots[robot]  # dies instead of publishing this round
                    self.kill.pop(robot)
                    if robot in self.restart:
                        pending[robot] = self.now + self.restart.pop(robot)
                    return
                self.first_rounds.setdefault(robot, m.round)
                queue.append(m)

        for _ in range(max_steps):
            for i, at in list(pending.items()):
                if self.now >= at - (self.match if i in self.late else 0.0):
                    del pending[i]
                    sync = start_world(self.world, i, now=self.now, timing=self.timing)
                    assert isinstance(sync, RoundSync)
                    robots[i] = sync
                    waiting[i] = at
            for i, at in list(waiting.items()):
                if self.now >= at and i in robots:
                    del waiting[i]
                    self.first_rounds.pop(i, None)
                    post(i, robots[i].start(self.now))
            if not pending and not waiting and all(r.finished for r in robots.values()):
                return robots
            if queue and rng.random() < 0.9:
                msg = queue.pop(rng.randrange(len(queue)))
                for i, robot in list(robots.items()):
                    post(i, robot.offer(msg, self.now))
            else:
                self.now += 0.05
                for i, robot in list(robots.items()):
                    if i not in waiting:
                        post(i, robot.tick(self.now))
        raise AssertionError("the bus did not finish")


def assert_conflict_free(world, robots: dict[int, RoundSync], lost: set[int]) -> None:
    """Every survivor stopped converged on the same round and owners; every task is in
    exactly one survivor's route; the survivors name exactly ``lost``."""
    outs = {i: r.outcome for i, r in robots.items()}
    assert set(outs) == set(range(world.n_agents)) - lost
    assert all(o.converged for o in outs.values()), {i: o.reason for i, o in outs.items()}
    assert len({o.iterations for o in outs.values()}) == 1
    assert len({o.owners for o in outs.values()}) == 1
    assert not lost & set(next(iter(outs.values())).owners)
    routes = [list(outs[i].route) if i in outs else [] for i in range(world.n_agents)]
    assert allocation_problems(world, routes) == []
    assert all(r.lost == lost for r in robots.values())


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_survivors_release_a_killed_robots_tasks_wherever_it_dies(algorithm):
    clean = simulate(WORLD, algorithm)
    assert simulate(WORLD, algorithm, faults=Faults(kill={2: 3})).converged
    # mid-run, in the last round before convergence, and in the handshake's extra round
    for when in (2, 3, clean.iterations, clean.iterations + 1):
        msg = WorldMessage("w", WORLD, algorithm)
        robots = FaultBus(msg, QUICK, kill={2: when}, seed=when).run()
        assert_conflict_free(WORLD, robots, {2})
        assert all(r.counters.timeouts >= 1 for r in robots.values())


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_a_restarted_robot_catches_up_and_keeps_its_share(algorithm):
    msg = WorldMessage("w", WORLD, algorithm)
    robots = FaultBus(msg, PATIENT, kill={2: 3}, restart={2: 1.5}).run()
    assert_conflict_free(WORLD, robots, set())
    assert robots[2].counters.catch_ups >= 1  # it started at round 1, the others had not
    assert all(r.counters.catch_ups == 0 for i, r in robots.items() if i != 2)


def test_a_late_robot_joins_the_round_the_others_are_in():
    msg = WorldMessage("w", WORLD, "gaca")
    bus = FaultBus(msg, PATIENT, late={4: 2.0})
    robots = bus.run()
    assert_conflict_free(WORLD, robots, set())
    assert bus.first_rounds[0] == 1 and bus.first_rounds[4] > 2  # straight into their round
    assert robots[4].counters.catch_ups == 1  # joined once, at its start: no round wasted


def test_a_robot_that_comes_back_after_the_others_stopped_leaves_without_a_say():
    msg = WorldMessage("w", WORLD, "gaca")
    bus = FaultBus(msg, QUICK, kill={2: 3}, restart={2: 60.0})
    robots = bus.run()
    back = robots.pop(2)
    assert_conflict_free(WORLD, robots, {2})
    assert not back.outcome.converged and "without this robot" in back.outcome.reason
    assert back.round < min(r.round for r in robots.values())


def test_a_world_superseded_before_it_started_ends_quietly():
    sync = start_world(WorldMessage("w", WORLD, "cbba"), 0, now=0.0)
    final = sync.abort("superseded by w2")
    assert final is None and sync.outcome == Outcome(None, 0, False, (), (),
                                                     "superseded by w2")


# ------------------------------------------------------------- the coordinator

def result(robot: int, owners: tuple[int, ...], *, lost: tuple[int, ...] = (),
           converged: bool = True, iterations: int | None = 9) -> ResultMessage:
    route = tuple(t for t, o in enumerate(owners) if o == robot)
    return ResultMessage("j", robot, route, iterations, 10, converged, 0.0, owners,
                         counters=Counters(lost_peers=lost))


def test_a_job_closes_once_every_robot_reported_or_is_named_lost():
    world = random_world(3, 4, seed=0)
    job = Job(world, "gaca", WorldMessage("j", world, "gaca"), published=0.0)
    owners = (0, 1, 1, 0)
    job.results[0] = result(0, owners, lost=(2,))
    assert not job.complete  # robot 1 neither reported nor was named
    job.results[1] = result(1, owners, lost=(2,))
    assert job.complete and job.lost == [2]
    run = job_run(job, seconds=1.0)
    assert run.converged and run.extra["lost"] == [2] and run.routes[2] == []
    assert run.cost == pytest.approx(world.allocation_cost(run.routes))


def test_a_job_whose_survivors_still_count_on_the_dead_robot_fails_with_the_reason():
    world = random_world(3, 4, seed=0)
    job = Job(world, "gaca", WorldMessage("j", world, "gaca"), published=0.0)
    owners = (0, 1, 2, 0)
    job.results = {0: result(0, owners, lost=(2,)), 1: result(1, owners, lost=(2,))}
    run = job_run(job, seconds=1.0)
    assert not run.converged and run.reason == "tasks still held by lost robots [2]"


def test_a_lost_robots_late_unconverged_report_does_not_spoil_the_survivors_result():
    world = random_world(3, 4, seed=0)
    job = Job(world, "gaca", WorldMessage("j", world, "gaca"), published=0.0)
    owners = (0, 1, 1, 0)
    job.results = {0: result(0, owners, lost=(2,)), 1: result(1, owners, lost=(2,)),
                   2: result(2, (2, 2, 2, 2), converged=False, iterations=None)}
    run = job_run(job, seconds=1.0)
    assert job.lost == [2] and run.converged and run.routes[2] == []


def test_a_silent_robot_nobody_names_is_waited_for_until_the_timeout():
    world = random_world(3, 4, seed=0)
    job = Job(world, "gaca", WorldMessage("j", world, "gaca"), published=0.0)
    owners = (0, 1, 1, 0)
    job.results = {0: result(0, owners), 1: result(1, owners)}
    assert not job.complete
    run = job_run(job, seconds=5.0, timeout=5.0)
    assert not run.converged and run.reason == "no result from robot(s) [2] within 5.0 s"


# ------------------------------------------------------------- the fault injector

def test_the_injector_drops_holds_and_releases_states_repeatably():
    """Its draws are the robot's own stream (seed, robot id): the same states are dropped
    and held on every run; held ones come back in arrival order once their delay is over."""
    def run():
        injector = FaultInjector(FaultSettings(loss=0.3, delay=0.3, delay_seconds=1.0,
                                               seed=5), 2, kill=lambda: None)
        verdicts = [injector.receive(f"s{i}", now=float(i) / 10) for i in range(40)]
        return injector, verdicts
    injector, verdicts = run()
    assert verdicts == run()[1] and {"take", "drop", "hold"} == set(verdicts)
    held = [f"s{i}" for i, v in enumerate(verdicts) if v == "hold"]
    early = injector.due(now=1.0)  # states received by 0.0 s are due
    assert early == held[:len(early)] and injector.due(now=1.0) == []
    assert early + injector.due(now=100.0) == held
    plain = FaultInjector(FaultSettings(), 0, kill=lambda: None)
    assert {plain.receive("s", now=0.0) for _ in range(50)} == {"take"}


def test_the_injector_crashes_before_publishing_the_planned_round():
    kills = []
    injector = FaultInjector(FaultSettings(kill_at_round=3), 1, kill=lambda: kills.append(1))
    for round_ in (1, 2):
        injector.publishing(round_)
    assert kills == []
    injector.publishing(3)
    assert kills == [1]
    with pytest.raises(ValueError, match=r"\[0, 1\)"):
        FaultSettings(loss=1.0)


# ----------------------------------------------------------- fault plans, CLI

def test_a_late_robot_starts_its_delay_after_the_work_began_however_long_start_up_took(
        monkeypatch, tmp_path):
    """``late`` counts from the coordinator's first world, not from the spawn: a fleet that
    took 30 s to start still gets its late robot mid-world (a fake clock and processes)."""
    clock, began, started = [100.0], [False], []

    class Running:
        def poll(self):
            return None

    def fake_start(spec, **_):
        started.append((spec.label, clock[0]))
        return FleetProcess(spec, Running(), tmp_path / f"{spec.label}.log", None)

    monkeypatch.setattr(supervise, "start_node", fake_start)
    monkeypatch.setattr(supervise, "time", SimpleNamespace(monotonic=lambda: clock[0]))
    specs = fleet_nodes(robots=4, faults=FaultPlan(late={3: 2.0}))
    sup = Supervisor(specs, [], run_dir=tmp_path, env={}, placement=lambda spec: None,
                     work_began=lambda: began[0])
    assert "robot_3" not in [label for label, _ in started]
    for clock[0] in (110.0, 130.0):  # start-up: no world yet, however long it takes
        sup._check(clock[0])
    assert "robot_3" not in [label for label, _ in started]
    began[0] = True
    for clock[0] in (131.0, 132.9):
        sup._check(clock[0])
    assert "robot_3" not in [label for label, _ in started]
    clock[0] = 133.1
    sup._check(clock[0])
    assert started[-1] == ("robot_3", 133.1) and sup.processes[-1].spec.label == "coordinator"


def test_fault_plans_give_faulty_robots_processes_of_their_own():
    plan = FaultPlan(kill={1: 4}, restart={1: 0.5}, late={4: 2.0})
    specs = fleet_nodes(robots=6, robots_per_process=3, faults=plan)
    robots = {s.label: s for s in specs if s.is_robot}
    assert sorted(robots) == ["robot_1", "robot_4", "robot_5", "robots_0-3"]
    assert robots["robots_0-3"].parameters["robot_ids"] == [0, 2, 3]
    assert robots["robot_1"].parameters["kill_at_round"] == 4 and robots["robot_1"].restart
    assert robots["robot_1"].replacement().parameters["kill_at_round"] == 0
    assert robots["robot_4"].delay == 2.0 and not robots["robot_4"].planned_kill
    assert {label: s.executable for label, s in robots.items()} == {
        "robot_1": "fault_robot", "robot_4": "robot", "robot_5": "robot",
        "robots_0-3": "robot"}
    assert "kill_at_round" not in robots["robot_4"].parameters
    assert specs[-1].parameters["expected_nodes"] == 5  # the late robot is not waited for
    with pytest.raises(ValueError, match="no kill stops"):
        FaultPlan(restart={1: 0.5})
    with pytest.raises(ValueError, match="outside 0..5"):
        fleet_nodes(robots=6, faults=FaultPlan(kill={6: 2}))
    with pytest.raises(ValueError, match="count from 1"):
        FaultPlan(kill={0: 0})
    assert parse_fault("2@3", int) == (2, 3) and parse_fault("0@1.5") == (0, 1.5)
    with pytest.raises(ValueError, match="ROBOT@INT"):
        parse_fault("2", int)


@pytest.mark.parametrize("changes", [{"robot": {"inject_loss": 0.3}},
                                     {"robot": {"inject_delay": 0.2}},
                                     {"coordinator": {"loss": 0.1}}])
def test_only_fleets_that_inject_faults_start_the_fault_robot(changes):
    """Injected loss or delay, or worlds that ask for simulated loss, make every robot a
    ``fault_robot``; without them the fleet runs the production ``robot``, which declares
    no fault parameter (a zero fault value is simply not passed)."""
    faulty = fleet_nodes(robots=3, robots_per_process=2, **changes)
    assert [s.executable for s in faulty if s.is_robot] == ["fault_robot"] * 2
    plain = fleet_nodes(robots=3, robots_per_process=2,
                        robot={"inject_loss": 0.0, "inject_delay": 0.0})
    assert [s.executable for s in plain if s.is_robot] == ["robot"] * 2
    assert not set(plain[0].parameters) & {p.name for p in params.FAULTS}


def test_cli_hands_the_fault_plan_and_timing_to_the_fleet(tmp_path, monkeypatch, capsys):
    worlds = tmp_path / "w.json"
    worlds.write_text(dump_worlds([WORLD]))
    seen: dict[str, object] = {}

    def fake_fleet(worlds, labels, out, config, *, progress):
        seen.update(timing=config.timing, faults=config.faults)
        out.write_text("")

    monkeypatch.setattr(fleet, "run_ros_experiment", fake_fleet)
    out = tmp_path / "r.jsonl"
    args = ["experiment", "--transport", "ros", "--worlds", str(worlds), "--out", str(out),
            "--algorithms", "gaca", "--dropout-timeout", "2", "--kill", "2@3",
            "--restart", "2@0.5", "--late", "4@1"]
    assert main(args) == 0
    assert seen["faults"] == FaultPlan(kill={2: 3}, restart={2: 0.5}, late={4: 1.0})
    assert seen["timing"] == RoundTiming(dropout_timeout=2.0)
    assert main([*args[:-2], "--late", "9@1"]) == 2
    assert main(["experiment", "--worlds", str(worlds), "--out", str(out), "--kill",
                 "2@3"]) == 2
    assert "need --transport ros" in capsys.readouterr().err


# ----------------------------------------------------------------- whole fleets

def fleet_run(tmp_path, algorithm: str, faults: FaultPlan, timing: RoundTiming, *,
              timeout: float):
    """Two 4-robot worlds over ROS with ``faults`` (the run failing after ``timeout`` s);
    the summary and the records of the two worlds."""
    worlds = [random_world(4, 10, seed=s, name=f"ros-faults-{s}") for s in range(2)]
    out = tmp_path / "r.jsonl"
    summary = run_ros_experiment(worlds, [algorithm], out, FleetConfig(
        faults=faults, timing=timing, world_timeout=60.0, timeout=timeout))
    records = {r.world: r for r in read_records(out)}
    for world in worlds:
        record = records[world.name]
        assert record.converged, record.reason
        assert allocation_problems(world, record.routes) == []
        assert record.cost == pytest.approx(world.allocation_cost(record.routes))
    return summary, [records[w.name] for w in worlds]


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["gaca", "cbba-minsum"])
def test_a_robot_process_killed_mid_allocation_is_released_and_named(tmp_path, algorithm,
                                                                    hang_guard):
    summary, (first, second) = fleet_run(tmp_path, algorithm, FaultPlan(kill={2: 3}),
                                         RoundTiming(0.5, 2.0, 0.1), timeout=hang_guard)
    assert summary.ok and summary.killed == ["robot_2"] and summary.restarted == []
    for record in (first, second):  # killed in the first world, gone for the second
        assert record.extra["lost"] == [2] and record.routes[2] == []
        assert record.extra["ros"]["lost_peers"] == [2]
        # closed on the survivors' results: a job the world timeout closes names the
        # missing robot and is never converged (fleet_run asserts convergence)
        assert record.reason is None


@pytest.mark.slow
def test_a_killed_robot_restarted_rejoins_and_a_late_robot_joins(tmp_path, hang_guard):
    plan = FaultPlan(kill={2: 3}, restart={2: 0.2}, late={3: 2.0})  # after world 1 began
    summary, (first, second) = fleet_run(tmp_path, "gaca", plan, PATIENT, timeout=hang_guard)
    assert summary.ok and summary.killed == ["robot_2"]
    assert summary.restarted == ["robot_2-restart"]
    assert "robot_3" in summary.peak_rss_mb
    assert "lost" not in first.extra and "lost" not in second.extra  # both back in time
    assert first.extra["ros"]["catch_ups"] >= 2  # each joined the others' round


@pytest.mark.slow
def test_the_soak_script_runs_a_small_fleet_end_to_end(capsys):
    """``scripts/soak_ros.py`` in miniature (the real soak is not a test: see its docstring);
    memory growth over a handful of worlds is warm-up, so only the plumbing is checked."""
    path = Path(__file__).resolve().parents[1] / "scripts" / "soak_ros.py"
    spec = importlib.util.spec_from_file_location("soak_ros", path)
    soak = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(soak)
    assert soak.main(["--worlds", "5", "--robots", "3", "--warm", "2",
                      "--max-growth", "1000"]) == 0
    report = capsys.readouterr().out
    for line in ("worlds run: 5 of 5", "missed results: 0", "process restarts: 0",
                 "conflict-free allocations: 5 of 5", "median optimality: ", "robot_2 ",
                 "oracle ", "targets met"):
        assert line in report, report
