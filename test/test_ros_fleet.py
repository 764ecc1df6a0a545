"""Multi-process fleets: full runs against the simulator, teardown, isolation, launch wiring."""

from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import textwrap
import types
from pathlib import Path

import pytest
import yaml

from gaca_ros.core.algorithms import ALGORITHMS
from gaca_ros.core.generate import random_world
from gaca_ros.core.simulator import simulate
from gaca_ros.core.world import dump_worlds
from gaca_ros.lab.records import read_records
from gaca_ros.ros.runner import netns, supervise
from gaca_ros.ros.protocol import params
from gaca_ros.ros.runner.domain import DOMAIN_RANGE, DomainLease
from gaca_ros.ros.runner.experiment import FleetConfig, FleetError, run_ros_experiment
from gaca_ros.ros.runner.spec import fleet_nodes
from gaca_ros.ros.runner.launch_args import launch_arguments, nodes_from_launch_arguments
from gaca_ros.service import RunSettings

ROOT = Path(__file__).resolve().parents[1]


def fleet_pids(marker: Path) -> list[int]:
    """Live processes whose command line names ``marker`` (a run directory)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmdline = (entry / "cmdline").read_bytes()
            except OSError:
                continue
            if str(marker).encode() in cmdline and int(entry.name) != os.getpid():
                pids.append(int(entry.name))
    return pids


# ---------------------------------------------------------------- full runs

@pytest.mark.slow
@pytest.mark.parametrize("algorithm, robots_per_process, topology, loss", [
    *((a, 1, "full", 0.0) for a in ALGORITHMS),
    ("cbba", 2, "ring", 0.2),
])
def test_fleet_allocates_exactly_like_the_simulator(tmp_path, hang_guard, algorithm,
                                                    robots_per_process, topology, loss):
    worlds = [random_world(4, 8, seed=s, name=f"fleet-{s}") for s in range(3)]
    settings = RunSettings(topology=topology, loss=loss, seed=3)
    label = "cbba-minsum" if algorithm == "cbba" else algorithm
    out = tmp_path / "records.jsonl"
    run_dir = tmp_path / "run"  # names this run's processes: others may run beside it
    summary = run_ros_experiment(worlds, [label, "milp"], out, FleetConfig(
        settings=settings, robots_per_process=robots_per_process, timeout=hang_guard,
        run_dir=run_dir))
    assert summary.ok and summary.isolation in ("inherited", "netns")
    assert set(summary.peak_rss_mb) == {"oracle", "coordinator"} | {
        s.label for s in fleet_nodes(robots=4, robots_per_process=robots_per_process)
        if s.is_robot}
    records = {(r.world, r.algorithm): r for r in read_records(out)}
    for world in worlds:
        sim = simulate(world, algorithm, topology=topology, loss=loss, seed=3)
        ros = records[(world.name, label)]
        assert (ros.routes, ros.iterations, ros.converged) == \
            (sim.routes, sim.iterations, sim.converged)
        assert ros.cost == pytest.approx(sim.cost, abs=1e-9)
        assert (ros.transport, ros.topology, ros.loss) == ("ros", topology, loss)
        assert records[(world.name, "milp")].proven
        assert ros.extra["ros"]["messages"] > 0
    assert out.with_suffix(".oracle.jsonl").exists()
    assert not fleet_pids(run_dir)
    if robots_per_process == 1 and algorithm == ALGORITHMS[0]:
        again = run_ros_experiment(worlds, [label, "milp"], out, FleetConfig(
            settings=settings, timeout=hang_guard))  # resume: nothing left to run
        assert again.ok and again.coordinator["jobs"] == 0
        assert len(read_records(out)) == len(records)


@pytest.mark.slow
def test_injected_loss_is_recovered_by_resends(tmp_path, hang_guard):
    worlds = [random_world(4, 8, seed=7, name="lossy")]
    out = tmp_path / "r.jsonl"
    summary = run_ros_experiment(worlds, ["gaca"], out, FleetConfig(
        inject_loss=0.3, robots_per_process=4, timeout=hang_guard))
    record, = read_records(out)
    sim = simulate(worlds[0], "gaca")
    assert summary.ok and (record.routes, record.iterations) == (sim.routes, sim.iterations)
    assert record.extra["ros"]["dropped"]["injected"] > 0
    assert record.extra["ros"]["resends"] > 0


@pytest.mark.slow
def test_late_reordered_states_leave_the_allocation_unchanged(tmp_path, hang_guard):
    worlds = [random_world(4, 8, seed=7, name="late")]
    out = tmp_path / "r.jsonl"
    summary = run_ros_experiment(worlds, ["gaca"], out, FleetConfig(
        settings=RunSettings(delay=0.3), robots_per_process=4, timeout=hang_guard))
    record, = read_records(out)
    sim = simulate(worlds[0], "gaca")
    assert summary.ok and (record.routes, record.iterations) == (sim.routes, sim.iterations)


def test_a_robot_process_says_it_started_and_was_heard_and_shows_its_stacks(
        ros_context, ros_domain_id, wait_until, hang_guard, tmp_path):
    """Issue 24: a robot that started and was never heard printed nothing. Its first line
    is now written before any DDS work, its second once another process's node is on its
    graph, and SIGUSR1 dumps its threads' stacks into the same log."""
    rclpy = pytest.importorskip("rclpy")
    from gaca_ros.ros.nodes import startup

    log = tmp_path / "robot_4.log"
    with log.open("wb") as out:
        proc = subprocess.Popen([sys.executable, "-m", "gaca_ros.ros.nodes.robot",
                                 "--ros-args", "-p", "robot_id:=4"],
                                env=netns.dds_env(ros_domain_id), cwd=tmp_path,
                                start_new_session=True, stdout=out, stderr=subprocess.STDOUT)
    other = rclpy.create_node("another_process", context=ros_context)  # for it to hear
    try:
        wait_until(lambda: "heard on the graph" in log.read_text(), what="the heard line")
        first, *rest = log.read_text().splitlines()
        assert first == f"[RobotNode] {startup.START_MARK}: pid {proc.pid}"
        assert any("[robot_4]: heard on the graph" in line for line in rest)
        proc.send_signal(signal.SIGUSR1)
        wait_until(lambda: "in spin_until_shutdown" in log.read_text(), what="its stacks")
        assert proc.poll() is None  # the dump does not stop it
    finally:
        other.destroy_node()
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=hang_guard)


# ---------------------------------------------------------------- teardown

def start_hanging_fleet(tmp_path: Path, wait_until) -> tuple[subprocess.Popen, Path]:
    """A fleet whose only world needs a robot that is never started: it waits until told."""
    (tmp_path / "w.json").write_text(dump_worlds([random_world(3, 5, seed=1, name="hang")]))
    run_dir = tmp_path / "run"
    script = textwrap.dedent(f"""
        from gaca_ros.ros.runner.experiment import FleetConfig, run_ros_experiment
        run_ros_experiment({str(tmp_path / 'w.json')!r}, ["cbba-minsum"],
                           {str(tmp_path / 'r.jsonl')!r}, FleetConfig(
                               robots=2, world_timeout=600.0, run_dir={str(run_dir)!r}))
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    wait_until(lambda: (run_dir / "coordinator.log").exists()
               and "job(s)" in (run_dir / "coordinator.log").read_text()
               and len(fleet_pids(run_dir)) >= 4, what="the fleet to start")  # + this script
    return proc, run_dir


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupting_the_fleet_leaves_no_process_behind(tmp_path, sig, wait_until,
                                                         hang_guard):
    proc, run_dir = start_hanging_fleet(tmp_path, wait_until)
    children = fleet_pids(run_dir)
    proc.send_signal(sig)
    output, _ = proc.communicate(timeout=hang_guard)
    assert proc.returncode != 0
    assert b"KeyboardInterrupt" in output
    assert not fleet_pids(run_dir), output.decode()
    for pid in children:
        assert not Path(f"/proc/{pid}").exists()


@pytest.mark.slow
def test_a_robot_process_dying_fails_the_run_and_stops_the_rest(tmp_path, wait_until,
                                                                hang_guard):
    proc, run_dir = start_hanging_fleet(tmp_path, wait_until)
    victim = next(pid for pid in fleet_pids(run_dir)
                  if b"robot_1.params" in Path(f"/proc/{pid}/cmdline").read_bytes())
    os.kill(victim, signal.SIGKILL)
    output, _ = proc.communicate(timeout=hang_guard)
    assert proc.returncode != 0
    assert b"FleetError" in output and b"robot_1 exited" in output
    assert not fleet_pids(run_dir)


# ------------------------------------------------------------ pure helpers

def test_fleet_nodes_group_robots_and_wait_for_every_subscriber():
    specs = fleet_nodes(robots=5, robots_per_process=2, oracle={"time_limit": 5},
                        coordinator={"algorithms": "cbba"}, robot={"round_timeout": 1})
    assert [s.label for s in specs] == ["oracle", "robots_0-1", "robots_2-3", "robot_4",
                                        "coordinator"]
    assert [s.parameters["robot_ids"] for s in specs if s.executable == "robot"] == \
        [[0, 1], [2, 3], [4]]
    robot = specs[1].parameters
    assert robot["round_timeout"] == 1.0 and isinstance(robot["round_timeout"], float)
    assert robot["fleet_size"] == 5
    assert specs[0].parameters["time_limit"] == 5.0
    coordinator = specs[-1].parameters
    assert (coordinator["expected_nodes"], coordinator["use_oracle"]) == (6, True)
    assert fleet_nodes(robots=1)[-1].parameters["expected_nodes"] == 1
    with pytest.raises(ValueError, match="unknown parameter"):
        fleet_nodes(robots=1, robot={"no_such": 1})
    with pytest.raises(ValueError, match="expected bool"):
        fleet_nodes(robots=1, coordinator={"use_oracle": 1})


def test_parameter_files_are_what_ros_reads(tmp_path):
    spec = fleet_nodes(robots=3, robots_per_process=3)[0]
    path = supervise.write_params_file(spec, tmp_path / "p.yaml")
    data = yaml.safe_load(path.read_text())
    assert data == {"/**": {"ros__parameters": dict(spec.parameters)}}


def test_launch_arguments_build_the_same_fleet():
    args = {a.name: a.default for a in launch_arguments()}
    assert args["algorithms"] == params.defaults(params.COORDINATOR)["algorithms"]
    specs = nodes_from_launch_arguments({**args, "robots": "3", "robots_per_process": "3",
                                         "oracle": "false", "sizes": "20",
                                         "round_timeout": "1.5"})
    assert [s.executable for s in specs] == ["robot", "coordinator"]
    assert specs[0].parameters["robot_ids"] == [0, 1, 2]
    assert specs[0].parameters["round_timeout"] == 1.5
    assert specs[1].parameters["sizes"] == [20] and not specs[1].parameters["use_oracle"]
    with pytest.raises(ValueError, match="launch argument oracle"):
        nodes_from_launch_arguments({"oracle": "maybe"})


def test_launch_file_declares_its_arguments_and_starts_the_fleet(monkeypatch):
    """The launch file against stand-ins for ``launch``/``launch_ros`` (not installable here):
    every argument is declared and the nodes are the ones fleet.py describes."""
    made: dict[str, list] = {}

    def recorder(kind):
        class Action:
            def __init__(self, *args, **kwargs):
                self.args, self.kwargs = args, kwargs
                made.setdefault(kind, []).append(self)
        return Action

    class LaunchConfiguration:
        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return context[self.name]

    modules = {
        "launch": {"LaunchDescription": recorder("LaunchDescription")},
        "launch.actions": {n: recorder(n) for n in ("DeclareLaunchArgument", "EmitEvent",
                                                    "OpaqueFunction", "RegisterEventHandler")},
        "launch.event_handlers": {"OnProcessExit": recorder("OnProcessExit")},
        "launch.events": {"Shutdown": recorder("Shutdown")},
        "launch.substitutions": {"LaunchConfiguration": LaunchConfiguration},
        "launch_ros.actions": {"Node": recorder("Node")},
    }
    for name, attrs in modules.items():
        module = types.ModuleType(name)
        module.__dict__.update(attrs)
        monkeypatch.setitem(sys.modules, name, module)
    monkeypatch.setitem(sys.modules, "launch_ros", types.ModuleType("launch_ros"))
    spec = importlib.util.spec_from_file_location("fleet_launch",
                                                  ROOT / "launch" / "fleet.launch.py")
    launch_file = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(launch_file)
    launch_file.generate_launch_description()
    declared = {a.args[0]: a.kwargs["default_value"] for a in made["DeclareLaunchArgument"]}
    assert declared == {a.name: a.default for a in launch_arguments()}
    opaque, = made["OpaqueFunction"]
    opaque.kwargs["function"]({**declared, "robots": "2"})
    nodes = made["Node"]
    assert [(n.kwargs["package"], n.kwargs["executable"]) for n in nodes] == \
        [("gaca_ros", "oracle"), ("gaca_ros", "robot"), ("gaca_ros", "robot"),
         ("gaca_ros", "coordinator")]
    config, values = nodes[1].kwargs["parameters"]  # the node's YAML, then the fleet's
    assert config == str(params.config_file("robot")) and values["robot_ids"] == [0]
    handler, = made["OnProcessExit"]
    assert handler.kwargs["target_action"] is nodes[-1]


def test_domain_leases_are_exclusive():
    with DomainLease() as a, DomainLease() as b:
        assert a.domain_id != b.domain_id
        assert a.domain_id in DOMAIN_RANGE and b.domain_id in DOMAIN_RANGE


def test_dds_environment_pins_discovery_to_loopback():
    env = netns.dds_env(42, base={"PATH": "/bin"})
    assert env["ROS_DOMAIN_ID"] == "42"
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert env["ROS_STATIC_PEERS"] == ""
    assert str(ROOT) in env["PYTHONPATH"].split(os.pathsep)


def test_this_session_is_isolated():
    assert netns.only_loopback() or \
        os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "LOCALHOST"


@pytest.mark.slow
def test_fleet_refuses_bad_input(tmp_path, hang_guard):
    with pytest.raises(ValueError, match="no worlds"):
        run_ros_experiment([], ["gaca"], tmp_path / "r.jsonl")
    with pytest.raises(FleetError, match="coordinator exited with code 2"):
        run_ros_experiment([random_world(2, 2, seed=0)], ["nonsense"], tmp_path / "r.jsonl",
                           FleetConfig(timeout=hang_guard))
