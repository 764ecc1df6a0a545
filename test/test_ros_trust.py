"""Issue 12 on the robot side, against real robot processes in the session's private network
namespace: a forged state under robot 2's id (with and without a keystore), a schema-valid
state with owner 999, a world far beyond the robot's limits, node names, and the memory a
robot keeps after oversized states.

The test process stands in for the coordinator (it publishes worlds, signed when the fleet
has a keystore, and reads the results); robots run as fleet processes
(:func:`~gaca_ros.ros.runner.supervise.start_node`); the attacker is ``test/ros_forger.py``.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator

import pytest

from gaca_ros.core.generate import random_world
from gaca_ros.ros.protocol import params
from gaca_ros.ros.runner.spec import fleet_nodes, node_table
from gaca_ros.ros.protocol.limits import WorkLimits
from gaca_ros.ros.runner.memory import MMAP_THRESHOLD, PROFILE, configure_process, memory_env
from gaca_ros.ros.runner.netns import dds_env, isolation
from gaca_ros.wire.trust import COORDINATOR_IDENTITY, Keystore, Trust, create_keystore


# ------------------------------------------------------------------ pure parts

def test_the_fleet_hands_its_keystore_to_every_node_that_declares_one():
    specs = fleet_nodes(robots=3, robots_per_process=2, oracle={}, keystore="/keys",
                        robot={"inject_loss": 0.1})
    for spec in specs:  # the coordinator and oracle once they declare one too
        declares = any(p.name == "keystore" for p in node_table(spec.executable))
        assert spec.parameters.get("keystore") == ("/keys" if declares else None), spec.label
    assert all(s.parameters["keystore"] == "/keys" for s in specs if s.is_robot)
    assert all(s.parameters["keystore"] == "" for s in fleet_nodes(robots=2) if s.is_robot)


def test_fleet_processes_get_the_memory_settings_unless_the_operator_has_their_own():
    ours = {"MALLOC_MMAP_THRESHOLD_": str(MMAP_THRESHOLD),
            "FASTRTPS_DEFAULT_PROFILES_FILE": str(PROFILE), "RMW_FASTRTPS_USE_QOS_FROM_XML": "1"}
    assert memory_env({}) == ours and ours.items() <= dds_env(7, base={}).items()
    assert memory_env({"MALLOC_MMAP_THRESHOLD_": "4096"}).keys() == ours.keys() - {
        "MALLOC_MMAP_THRESHOLD_"}
    mine = {"FASTDDS_DEFAULT_PROFILES_FILE": "/etc/mine.xml"}
    assert memory_env(mine) == {"MALLOC_MMAP_THRESHOLD_": str(MMAP_THRESHOLD)}
    assert dds_env(7, base=mine)["FASTDDS_DEFAULT_PROFILES_FILE"] == "/etc/mine.xml"
    assert "<historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>" in PROFILE.read_text()


def test_a_node_started_by_hand_gives_itself_the_memory_settings():
    """Before: only processes started by the fleet runner (``dds_env``) had them; a node
    from ``ros2 run`` in a plain shell kept +40 MB after three 20 MB states."""
    shell: dict[str, str] = {}
    assert configure_process(shell) == memory_env({}) and shell == memory_env({})
    mine = {"FASTDDS_DEFAULT_PROFILES_FILE": "/etc/mine.xml", "MALLOC_MMAP_THRESHOLD_": "4096"}
    assert configure_process(dict(mine)) == {}


#: Three 20 MB blocks malloc-ed, written and freed; prints the resident growth in MB.
_THREE_BLOCKS = """
import ctypes, sys
from gaca_ros.ros.runner.memory import configure_process
if sys.argv[1] == "configured":
    configure_process({})
libc = ctypes.CDLL(None)
libc.malloc.restype, libc.free.argtypes = ctypes.c_void_p, [ctypes.c_void_p]
def rss():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096 / 2**20
before = rss()
for _ in range(3):
    block = libc.malloc(20 << 20)
    ctypes.memset(block, 1, 20 << 20)
    libc.free(block)
print(rss() - before)
"""


def test_the_mmap_threshold_set_in_process_returns_freed_blocks():
    """glibc reads ``MALLOC_MMAP_THRESHOLD_`` only at exec; ``configure_process`` sets the
    same with ``mallopt``: freed 20 MB blocks go back. (Without it the raised dynamic
    threshold usually keeps the second block's 20 MB on the heap, but not always: where
    the heap cannot grow glibc maps the block anyway, so that case is not asserted here;
    ``test_a_robots_memory_returns_after_oversized_states[by hand]`` is the real check.)"""
    env = {k: v for k, v in os.environ.items() if k not in memory_env({})}
    done = subprocess.run([sys.executable, "-c", _THREE_BLOCKS, "configured"], env=env,
                          check=True, capture_output=True, text=True)
    assert float(done.stdout) < 2


def test_a_flood_of_dropped_messages_is_said_once_per_window():
    """Before: each drop was logged throttled by kind, one line per 5 s, the same for three
    forged states as for 25,000: nothing told an operator the robots were flooded."""
    from gaca_ros.ros.protocol.rejects import FloodMeter

    meter = FloodMeter(window=5.0, threshold=100)
    said = [meter.dropped("semantics" if k % 4 else "spoofed", 0.01 * k) for k in range(300)]
    assert [k for k, text in enumerate(said) if text] == [99]  # once in the window
    assert said[99] == ("flooded: 100 messages dropped in 1.0 s (75 semantics, 25 spoofed); "
                        "honest states may be lost with them (docs/trust.md, floods)")
    assert all(meter.dropped("unauthenticated", 6.0 + 0.05 * k) is None for k in range(99))
    assert meter.dropped("unauthenticated", 11.5) is None  # a new window: 99 were not one
    assert not meter.flooded("unauthenticated", 11.5)


def test_a_robot_is_flooded_by_one_reason_while_its_drops_keep_the_rate():
    """Issue 23: a robot with a keystore must know it is flooded with forgeries (it then
    does not take a neighbour's drowned states for silence): from the 100th drop of a
    reason within a window until a window after the latest drop at that rate."""
    from gaca_ros.ros.protocol.rejects import FloodMeter

    meter = FloodMeter(window=5.0, threshold=100)
    for k in range(99):
        meter.dropped("unauthenticated", 0.01 * k)
        meter.dropped("semantics", 0.01 * k)
    assert not meter.flooded("unauthenticated", 1.0)  # 198 drops, 99 of each reason
    meter.dropped("unauthenticated", 1.0)
    assert meter.flooded("unauthenticated", 1.0) and not meter.flooded("semantics", 1.0)
    for k in range(1, 40):  # drops at 4.9905 ... 5.0095: from 5.0 on a new window
        meter.dropped("unauthenticated", 4.99 + k * 5e-4)
    assert meter.flooded("unauthenticated", 9.99)  # 4.9995: the latest in a flooded window
    assert not meter.flooded("unauthenticated", 10.0)  # 19 in the new one: silence counts


def test_limits_refuse_a_world_with_the_reason():
    limits = WorkLimits(max_agents=50, max_tasks=1000, max_tasks_per_agent=200)
    assert limits.refusal(5, 1000) is None and limits.refusal(50, 1000) is None
    assert limits.refusal(51, 100) == "refused: 51 agents > limit 50"
    assert limits.refusal(5, 3000) == "refused: 3000 tasks > limit 1000"
    assert limits.refusal(2, 401) == "refused: 401 tasks for 2 agents > limit 200 per agent"
    robot = WorkLimits.of(type("P", (), params.defaults(params.ROBOT))())
    assert robot.refusal(5, 3000) is not None  # issue 12's world is beyond the defaults


# ----------------------------------------------------------- robot processes

rclpy = pytest.importorskip("rclpy")

from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from gaca_ros.wire import codec  # noqa: E402
from gaca_ros.wire.codec import ResultMessage, WorldMessage  # noqa: E402
from gaca_ros.core.simulator import simulate  # noqa: E402
from gaca_ros.ros.nodes import qos  # noqa: E402
from gaca_ros.ros.protocol import topics  # noqa: E402
from gaca_ros.ros.runner.supervise import FleetProcess, start_node, stop_processes  # noqa: E402

FORGER = Path(__file__).with_name("ros_forger.py")
ROBOTS = 5
#: The attacked world: enough rounds that the forger's states land mid-allocation.
WORLD = random_world(ROBOTS, 300, seed=4, name="attacked")
VICTIM = 2
SMALL = random_world(ROBOTS, 12, seed=5, name="small")


class Coordinator:
    """The test's stand-in coordinator: publishes worlds, collects results."""

    def __init__(self, context, trust: Trust, wait_until: Callable[..., None]) -> None:
        self.trust = trust
        self.node = rclpy.create_node("test_coordinator", context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.world_pub = self.node.create_publisher(String, topics.WORLD, qos.world())
        self.texts: list[str] = []
        self.node.create_subscription(String, topics.RESULT,
                                      lambda m: self.texts.append(m.data), qos.result())
        self._wait_until = wait_until

    def spin_until(self, done: Callable[[], object], what: str) -> None:
        self._wait_until(done, step=lambda: self.executor.spin_once(timeout_sec=0.05),
                         what=what)

    def publish(self, msg: WorldMessage) -> None:
        self.world_pub.publish(String(data=self.trust.seal(codec.encode_world(msg))))

    def results(self, msg: WorldMessage) -> dict[int, ResultMessage]:
        out = {}
        for text in self.texts:
            signer, body = self.trust.open(text)
            try:
                result = codec.decode_result(body, worlds={msg.world_id: msg.world})
            except codec.CodecError:
                continue  # another world's
            self.trust.admit(signer, "result", {"robot": result.robot})
            out[result.robot] = result
        return out

    def run(self, msg: WorldMessage) -> dict[int, ResultMessage]:
        """Publish ``msg`` once every robot reads the world topic; every robot's result."""
        self.spin_until(lambda: self.world_pub.get_subscription_count() >= ROBOTS,
                        "the robots to subscribe")
        self.publish(msg)
        self.spin_until(lambda: len(self.results(msg)) == msg.world.n_agents,
                        f"every result of {msg.world_id}")
        return self.results(msg)

    def close(self) -> None:
        self.node.destroy_node()
        self.executor.shutdown()


@contextmanager
def fleet(tmp_path: Path, domain_id: int, *, wait_until: Callable[..., None],
          keystore: Path | None = None, attack: str | None = None,
          world: WorldMessage | None = None, sign_as: str = "", seconds: float = 5.0,
          rate: float = 5000.0,
          robot: dict[str, object] | None = None) -> Iterator[list[FleetProcess]]:
    """Robots ``0..ROBOTS-1`` in one process (each with its own key when signing; with
    the ``robot`` parameters), plus the forger of ``world`` when ``attack`` is given, for
    ``seconds`` from the first honest state on (a flood at ``rate`` states per second);
    all stopped afterwards."""
    env = dds_env(domain_id)
    tmp_path.mkdir(parents=True, exist_ok=True)
    specs = [s for s in fleet_nodes(robots=ROBOTS, robots_per_process=ROBOTS,
                                    keystore=None if keystore is None else str(keystore),
                                    robot=robot or {})
             if s.is_robot]
    processes: list[FleetProcess] = []
    forger = None
    try:
        for spec in specs:
            processes.append(start_node(spec, run_dir=tmp_path, env=env,
                                        isolation_=isolation("auto")))
        if attack is not None:
            assert world is not None
            (tmp_path / "world.json").write_text(codec.encode_world(world), encoding="utf-8")
            argv = [sys.executable, str(FORGER), "--attack", attack, "--victim", str(VICTIM),
                    "--world", str(tmp_path / "world.json"), "--robots", str(ROBOTS),
                    "--ready", str(tmp_path / "forger.ready"), "--seconds", str(seconds),
                    "--rate", str(rate)]
            if sign_as:
                argv += ["--keystore", str(keystore), "--sign-as", sign_as]
            with open(tmp_path / "forger.log", "wb") as log:
                forger = subprocess.Popen(argv, env=env, cwd=tmp_path, start_new_session=True,
                                          stdout=log, stderr=subprocess.STDOUT)
            wait_until(lambda: (tmp_path / "forger.ready").exists() or
                       forger.poll() is not None, what="the forger to match the robots")
            assert forger.poll() is None, (tmp_path / "forger.log").read_text()
        yield processes
    finally:
        if forger is not None:
            os.killpg(forger.pid, signal.SIGKILL)
            forger.wait()
        stop_processes(processes)


@pytest.fixture
def coordinator_for(ros_context, wait_until) -> Iterator[Callable[[Path | None], Coordinator]]:
    made: list[Coordinator] = []

    def make(keystore: Path | None) -> Coordinator:
        trust = Trust(Keystore.load(keystore), COORDINATOR_IDENTITY) if keystore else Trust()
        made.append(Coordinator(ros_context, trust, wait_until))
        return made[-1]

    yield make
    for coordinator in made:
        coordinator.close()


def same_as_simulator(results: dict[int, ResultMessage], world) -> bool:
    sim = simulate(world, "gaca")
    return all(r.converged and r.iterations == sim.iterations and list(r.route) ==
               sim.routes[i] for i, r in results.items())


@pytest.mark.slow
def test_a_forged_state_under_another_robots_id_is_dropped_with_a_keystore(
        tmp_path, ros_domain_id, coordinator_for, wait_until):
    """Case 1. Unsigned, the forger (final states announcing a stop after iteration 1,
    under robot 2's id) changes the allocation and robot 2 logs the spoofing; with a
    keystore the forger, even holding robot 4's key, changes nothing and every robot
    counts its states as unauthenticated."""
    msg = WorldMessage("forged:1", WORLD, "gaca")
    plain = coordinator_for(None)
    with fleet(tmp_path / "plain", ros_domain_id, attack="final", world=msg,
               wait_until=wait_until) as processes:
        attacked = plain.run(msg)
        log = processes[0].log_path.read_text()
    assert not same_as_simulator(attacked, WORLD)  # the attack bites without signatures
    assert attacked[VICTIM].counters.dropped.get("spoofed", 0) > 0
    assert any(f"[robot_{VICTIM}]" in line and "spoofed" in line for line in log.splitlines())

    keystore = create_keystore(tmp_path / "keystore", robots=ROBOTS)
    signed = coordinator_for(keystore)
    msg = WorldMessage("forged:2", WORLD, "gaca")
    with fleet(tmp_path / "signed", ros_domain_id, keystore=keystore, attack="final",
               world=msg, sign_as="robot/4", wait_until=wait_until):
        results = signed.run(msg)
    assert same_as_simulator(results, WORLD)
    assert all(r.counters.dropped.get("unauthenticated", 0) > 0 for r in results.values()), \
        {i: (r.counters.dropped, r.seconds, r.rounds) for i, r in results.items()}


@pytest.mark.slow
def test_a_state_with_owner_999_is_dropped_and_nobody_gives_the_world_up(
        tmp_path, ros_domain_id, coordinator_for, wait_until):
    """Case 3: before the semantic check every robot raised IndexError and gave up."""
    msg = WorldMessage("z999:1", WORLD, "gaca")
    with fleet(tmp_path, ros_domain_id, attack="z999", world=msg,
               wait_until=wait_until):
        results = coordinator_for(None).run(msg)
    assert same_as_simulator(results, WORLD), {i: r.reason for i, r in results.items()}
    assert all(r.counters.dropped.get("semantics", 0) > 0
               for i, r in results.items() if i != VICTIM)
    assert results[VICTIM].counters.dropped.get("spoofed", 0) > 0


@pytest.mark.slow
def test_robots_under_a_flood_of_forged_states_keep_running_and_say_they_are_flooded(
        tmp_path, ros_domain_id, coordinator_for, wait_until):
    """Issue 23: the forger floods the state topic (robot 2's id, owners 999, 5,000 per
    second asked) for 5 s from the first honest state on, with no keystore. Every robot
    still finishes the world (none crashes or hangs), says it is flooded, and allocates
    the next world like the simulator; before, each drop reason got its throttled line and
    nothing said how many there were."""
    msg, after = WorldMessage("flood:1", SMALL, "gaca"), WorldMessage("flood:2", SMALL, "gaca")
    coordinator = coordinator_for(None)
    with fleet(tmp_path, ros_domain_id, attack="flood", world=msg,
               wait_until=wait_until) as processes:
        results = coordinator.run(msg)
        log = processes[0].log_path.read_text()
        assert same_as_simulator(coordinator.run(after), SMALL)
    assert sorted(results) == list(range(ROBOTS))
    flooded = {line.split("]")[2].strip(" [:") for line in log.splitlines()
               if "flooded: 100 messages dropped" in line}
    assert flooded >= {f"robot_{i}" for i in range(ROBOTS) if i != VICTIM}, flooded


@pytest.mark.slow
def test_a_flood_of_forged_states_leaves_a_signed_fleets_allocation_the_simulators(
        tmp_path, ros_domain_id, coordinator_for, wait_until):
    """Issue 23: the forger floods the state topic of a fleet with a keystore (robot 2's
    id, 1,000 per second) for the whole world, and each robot loses 3 in 5 of the states it
    receives (``inject_loss``): what a flood too heavy for the robots' readers does, as
    honest states drown in the history before they are read (``bench_flood.py`` measures
    the real thing). Before, the robots took the drowned states for slow or lost
    neighbours (round timeouts, dropouts) and ended unlike the simulator; now every
    forgery is dropped and counted as unauthenticated, the robots know they are flooded,
    wait and resend on the clock, and allocate like the simulator, the unflooded run."""
    keystore = create_keystore(tmp_path / "keystore", robots=ROBOTS)
    msg = WorldMessage("drowned:1", SMALL, "gaca")
    with fleet(tmp_path / "fleet", ros_domain_id, keystore=keystore, attack="flood",
               world=msg, seconds=1e9, rate=1000.0,
               robot={"inject_loss": 0.6, "round_timeout": 2.0, "dropout_timeout": 4.0},
               wait_until=wait_until):
        results = coordinator_for(keystore).run(msg)
    why = {i: (r.iterations, r.counters.timeouts, r.counters.lost_peers, r.counters.dropped)
           for i, r in results.items()}
    assert same_as_simulator(results, SMALL), why
    assert all(r.counters.timeouts == 0 and not r.counters.lost_peers and
               r.counters.dropped.get("unauthenticated", 0) >= 100
               for r in results.values()), why


@pytest.mark.slow
def test_a_world_beyond_the_limits_is_refused_at_once_and_the_robots_go_on(
        tmp_path, ros_domain_id, coordinator_for, wait_until):
    """Case 4: 3000 tasks for 5 robots (within the schema's 5000) used to keep a robot in
    one callback for minutes; now each robot refuses it with the reason, then allocates
    the next world like the simulator."""
    coordinator = coordinator_for(None)
    huge = WorldMessage("huge:1", random_world(ROBOTS, 3000, seed=1, name="huge"), "gaca")
    small = WorldMessage("huge:2", SMALL, "gaca")
    with fleet(tmp_path, ros_domain_id, wait_until=wait_until):
        refused = coordinator.run(huge)
        after = coordinator.run(small)
    assert all(not r.converged and r.reason.startswith("refused: 3000 tasks")
               for r in refused.values()), {i: r.reason for i, r in refused.items()}
    assert all(r.rounds == 0 and r.iterations == 0 for r in refused.values())  # not tried
    assert same_as_simulator(after, SMALL)


@pytest.mark.slow
def test_robots_started_with_a_robot_id_get_unique_node_names(ros_context, ros_domain_id,
                                                             wait_until, tmp_path):
    """Case 9: ``-p robot_id:=K`` used to name every robot node ``/robot``."""
    env = dds_env(ros_domain_id)
    procs = [subprocess.Popen([sys.executable, "-m", "gaca_ros.ros.nodes.robot", "--ros-args",
                               "-p", f"robot_id:={k}"], env=env, cwd=tmp_path,
                              start_new_session=True, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL) for k in (1, 3)]
    node = rclpy.create_node("name_probe", context=ros_context)
    try:
        def others() -> list[str]:  # the processes' nodes: their robots and nothing else
            return sorted(n for n in node.get_node_names() if n != "name_probe")

        wait_until(lambda: len(others()) >= 2, what="two robot nodes in the graph")
        assert others() == ["robot_1", "robot_3"]
    finally:
        node.destroy_node()
        for proc in procs:
            os.killpg(proc.pid, signal.SIGINT)
        for proc in procs:
            proc.wait(timeout=30)


def _rss_mb(pid: int) -> float:
    status = Path(f"/proc/{pid}/status").read_text()
    return int(next(line for line in status.splitlines() if line.startswith("VmRSS:"))
               .split()[1]) / 1024


#: Oversized states sent, and their size: far over the robot's 8 MB limit.
OVERSIZED, OVERSIZED_MB = 3, 20
#: Resident memory a robot may keep after them (before the fix: ~60 MB for good).
KEPT_MB = 10
#: Seconds the robot waits for its absent neighbour: the oversized states land meanwhile.
DROPOUT = 10.0


def test_an_oversized_state_between_worlds_is_not_kept_for_the_next(ros_context):
    """Case 9: a robot between worlds keeps states for the next one (a neighbour may start
    it first); it used to keep oversized ones too, each for good until that world began."""
    from gaca_ros.ros.nodes.robot import RobotNode

    robot = RobotNode(0, context=ros_context)
    try:
        limit = robot.params.max_message_bytes
        robot._on_state(String(data="x" * (limit + 1)))
        robot._on_state(String(data='{"kind": "state"}'))
        assert list(robot._early) == ['{"kind": "state"}']
        assert robot._early_dropped == {"size": 1}  # counted in the next world's result
    finally:
        robot.destroy_node()


@pytest.mark.slow
@pytest.mark.parametrize("started", ["by the fleet", "by hand"])
def test_a_robots_memory_returns_after_oversized_states(tmp_path, ros_context, ros_domain_id,
                                                        wait_until, started):
    """Case 9: three 20 MB states, each dropped as ``size``, used to leave a robot ~60 MB
    larger for good (glibc's raised mmap threshold kept 40 MB of heap, Fast DDS's reader
    pool one 20 MB payload; ``gaca_ros.ros.runner.memory``); now it is back within 10 MB. The
    robot's result counts all three, so the memory is measured after it took them. Started
    by hand (an environment without the memory variables, as ``ros2 run`` from a plain
    shell) it stayed +40 MB until the node set them itself (issue 23)."""
    spec, = (s for s in fleet_nodes(robots=1, robot={"dropout_timeout": DROPOUT})
             if s.is_robot)
    env = dds_env(ros_domain_id)
    if started == "by hand":
        env = {k: v for k, v in env.items() if k not in memory_env({})}
    robot = start_node(spec, run_dir=tmp_path, env=env, isolation_=isolation("auto"))
    node = rclpy.create_node("oversized", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    states: list[str] = []
    results: list[str] = []
    try:
        world_pub = node.create_publisher(String, topics.WORLD, qos.world())
        state_pub = node.create_publisher(String, topics.STATE, qos.state(20))
        node.create_subscription(String, topics.STATE, lambda m: states.append(m.data),
                                 qos.state(20))
        node.create_subscription(String, topics.RESULT, lambda m: results.append(m.data),
                                 qos.result())

        def spin() -> None:
            executor.spin_once(timeout_sec=0.05)

        wait_until(lambda: state_pub.get_subscription_count() >= 1, step=spin,
                   what="the robot to subscribe")
        # a 2-robot world robot 1 never joins: robot 0 waits in it, reading states, until
        # it gives robot 1 up (DROPOUT) and reports
        world = WorldMessage("oversized:1", random_world(2, 6, seed=0), "cbba")
        world_pub.publish(String(data=codec.encode_world(world)))
        wait_until(lambda: states, step=spin, what="robot 0's first state")
        before = _rss_mb(robot.popen.pid)
        blob = String(data='{"kind":"state","pad":"' + "x" * OVERSIZED_MB * 10**6 + '"}')
        for _ in range(OVERSIZED):
            state_pub.publish(blob)
        wait_until(lambda: results, step=spin, what="the robot's result")
        result = codec.decode_result(results[0], worlds={world.world_id: world.world})
        assert result.counters.dropped.get("size") == OVERSIZED, result.counters
        wait_until(lambda: _rss_mb(robot.popen.pid) < before + KEPT_MB, step=spin,
                   what=f"the robot's memory to return (before {before:.0f} MB)")
    finally:
        node.destroy_node()
        executor.shutdown()
        stop_processes([robot])
