"""The ``robot`` node: one robot of the fleet, a thin adapter around one allocator.

On every world message the robot builds its allocator with ``make_allocator`` (used
unchanged) and a :class:`~gaca_ros.ros.protocol.rounds.RoundSync`, which owns the round protocol
and the termination handshake. This node only turns messages into core types and back, runs
the timer and applies QoS; every rule lives in pure, tested modules. When the robot stops it
publishes its result (``result.v1``) and its route as ``nav_msgs/Path`` on
``robot_<id>/route``, then waits for the next world.

``robot_ids`` runs several robots in one process on one executor (large fleets on one
machine); each is its own node ``robot_<id>`` with its own subscriptions. A robot started
alone is ``robot_<robot_id>`` too, so logs and the graph tell every robot apart.

More (design notes, measurements): docs/modules.md, ``gaca_ros.ros.nodes.robot``.
"""

from __future__ import annotations

import threading
import time
from collections import Counter, deque
from contextlib import suppress
from dataclasses import dataclass, field
from functools import lru_cache, partial
from typing import Callable, Protocol, Sequence

import rclpy
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from gaca_ros.wire import codec
from gaca_ros.wire.codec import CodecError, Counters, ResultMessage, StateMessage, WorldMessage
from gaca_ros.core.state_checks import StateError, check_state
from gaca_ros.ros.nodes import startup
from gaca_ros.ros.protocol import params, topics
from gaca_ros.ros.nodes import qos
from gaca_ros.ros.protocol.limits import WorkLimits
from gaca_ros.ros.protocol.rejects import log_rejected
from gaca_ros.ros.protocol.rounds import Outcome, RoundSync, RoundTiming, start_world
from gaca_ros.ros.nodes.diagnostics import publish_status
from gaca_ros.ros.nodes.worker import Worker
from gaca_ros.ros.protocol.status import NodeStatus
from gaca_ros.ros.runtime import spin_until_shutdown, start_process
from gaca_ros.service import ORACLE_LABEL
from gaca_ros.wire.trust import UNAUTHENTICATED, Trust, TrustError, robot_identity
from gaca_ros.ros.protocol.rejects import FloodMeter, warn_if_insecure

#: World ids remembered as done, so a re-delivered world is not run twice.
DONE_MEMORY = 256
#: Own publications remembered to recognise their echo: a round's state, its previous
#: round's and their resends, plus the final state, with room for a slow delivery (an
#: echo that arrives after its text was forgotten is counted as ``spoofed``).
ECHO_MEMORY = 32
#: Encoded states remembered per world for resends: a round's, the previous round's (both
#: resent while a neighbour waits) and the final state.
ENCODED_MEMORY = 4
#: Drop reason of a state the schema accepts but the world's semantics do not.
SEMANTICS = "semantics"
#: Drop reason of a state claiming this robot's own id that is not its echo.
SPOOFED = "spoofed"
#: Texts longer than this are decoded without the shared cache, which holds its keys: 512
#: cached messages near the byte limit would pin gigabytes.
LARGE_TEXT = 256 * 1024
#: Seconds ``destroy_node`` waits for a worker inside a long step before it goes on.
WORKER_JOIN = 2.0
#: States of a world this robot has not started yet (per robot of the world): kept and
#: taken when it starts, as DDS would not deliver them again.
EARLY_PER_ROBOT = 4


def _decode_checked(text: str, world_id: str, algorithm: str, n_agents: int, n_tasks: int,
                    max_bytes: int) -> tuple[StateMessage, StateError | None]:
    """A received state, decoded, with what is wrong with it in this world (if anything):
    the receiver judges the sender before the content."""
    msg = codec.decode_state(text, world_id=world_id, algorithm=algorithm, n_agents=n_agents,
                             n_tasks=n_tasks, max_bytes=max_bytes)
    try:
        check_state(msg.state, n_agents, n_tasks)
    except StateError as exc:
        return msg, exc
    return msg, None


#: Decoded states are immutable, so robots sharing a process decode each message once.
_decode_cached = lru_cache(maxsize=512)(_decode_checked)


@lru_cache(maxsize=4)
def _decode_world(text: str, max_bytes: int) -> WorldMessage:
    """One :class:`World` per world message and process: robots sharing a process then
    share their allocators' per-world memo (GACA's candidate tables and commits, see
    ``core.gaca.engine``) as the simulator's agents do, instead of each computing them."""
    return codec.decode_world(text, max_bytes=max_bytes)


def _decode_state(text: str, *args) -> tuple[StateMessage, StateError | None]:
    decode = _decode_checked if len(text) > LARGE_TEXT else _decode_cached
    return decode(text, *args)


class _Spoofed(ValueError):
    reason = SPOOFED

    def __str__(self) -> str:
        return f"{SPOOFED}: {super().__str__()}"


@dataclass
class WorldRun:
    """One world this robot plays, and what its traffic did (reset per world)."""

    world: WorldMessage
    started: float
    sync: RoundSync | None = None
    waiting_since: float | None = None  # world received, DDS not matched yet
    tick_pending: bool = False
    sent: int = 0
    sent_bytes: int = 0
    received: int = 0
    dropped: Counter[str] = field(default_factory=Counter)
    route: tuple[int, ...] | None = None  # once reported
    #: the texts of the latest states published, for their resends (see ``_publish``)
    encoded: dict[StateMessage, str] = field(default_factory=dict)

    def drop_counts(self) -> dict[str, int]:
        """Messages dropped in this world, per reason (node and synchroniser).

        Other threads count into both counters while this reads them: each is copied by one
        C-level ``dict()`` (atomic under the GIL) before any Python-level iteration, which a
        new reason arriving mid-loop would break ("dictionary changed size")."""
        out = Counter(dict(self.dropped))
        if self.sync is not None:
            out.update(dict(self.sync.counters.dropped))
        return dict(out)


class Traffic(Protocol):
    """What a robot's received and published states pass through, when it is given one
    (``RobotNode.traffic``): the fault injector of test and experiment fleets."""

    def receive(self, text: str, now: float) -> str:
        """``take`` the state now, ``drop`` it, or ``hold`` it until :meth:`due`."""

    def due(self, now: float) -> Sequence[str]:
        """Held states whose time has come, to take now."""

    def publishing(self, round_: int) -> None:
        """Called before each state of round ``round_`` is published."""


class RobotNode(Node):
    """One robot (see the module docstring). ``robot_id`` overrides the parameter."""

    #: The parameters this node declares.
    PARAMS: tuple[params.Param, ...] = params.ROBOT
    #: Whether a world's simulated loss (``loss``/``seed``) is drawn; else it is refused.
    SIMULATES_LOSS = False

    def __init__(self, robot_id: int | None = None, **kwargs) -> None:
        if robot_id is None:  # the name is fixed now: read the id before the node exists
            robot_id = requested_parameter("robot_id", None, **kwargs)
        kwargs["parameter_overrides"] = [*kwargs.get("parameter_overrides", ()),
                                         Parameter("robot_id", value=robot_id)]
        super().__init__(topics.robot_node_name(robot_id), **kwargs)
        self.params = params.declare(self, self.PARAMS)
        self.robot_id: int = self.params.robot_id
        self.limits = WorkLimits.of(self.params)
        self.trust = Trust.from_parameter(self.params.keystore, robot_identity(self.robot_id))
        warn_if_insecure(self.trust, f"robot {self.robot_id}", node=self)
        self.timing = RoundTiming(self.params.round_timeout, self.params.dropout_timeout,
                                  self.params.resend_period)
        state_qos = qos.state(self.params.fleet_size)
        self._world_sub = self.create_subscription(String, topics.WORLD, self._on_world,
                                                   qos.world_reader())
        self._state_sub = self.create_subscription(String, topics.STATE, self._on_state,
                                                   state_qos)
        self._state_pub = self.create_publisher(String, topics.STATE, state_qos)
        self._result_pub = self.create_publisher(String, topics.RESULT, qos.result())
        self._route_pub = self.create_publisher(Path, topics.route_topic(self.robot_id),
                                                qos.latched())
        self._timer = self.create_timer(self.timing.resend_period / 2, self._on_tick)
        self._run: WorldRun | None = None
        self._done: list[str] = []
        self._echoes: deque[str] = deque(maxlen=ECHO_MEMORY)
        self._echo_lock = threading.Lock()
        self._worker: Worker[tuple[WorldRun, StateMessage]] = Worker(
            f"{self.get_name()}-allocator", self._offer_states, on_error=lambda exc: (
                self.get_logger().error(f"allocation job failed: {exc!r}")))
        self._stopped = threading.Event()
        self._ticker = threading.Thread(target=self._run_clock,
                                        name=f"{self.get_name()}-clock", daemon=True)

        self._early: deque[str] = self._early_memory()
        self._flood = FloodMeter()
        self._early_dropped: Counter[str] = Counter()  # reason -> states dropped between worlds
        self._peers: set[int] = set()  # robots heard in any world (DDS has matched them)
        #: Where received and published states pass through (None: straight).
        self.traffic: Traffic | None = None
        publish_status(self, self.status)
        self._ticker.start()

    def destroy_node(self) -> None:
        self._stopped.set()
        self._ticker.join(WORKER_JOIN)
        self._worker.close(WORKER_JOIN)
        super().destroy_node()

    def status(self) -> NodeStatus:
        """This robot's public status (also on ``/diagnostics``): ``idle`` without a world,
        ``matching`` until its peers are matched, ``running``, then ``done``."""
        run = self._run
        if run is None:
            return NodeStatus(self.get_name(), self.robot_id, peers=self._matched_peers())
        sync = run.sync
        phase = ("done" if run.route is not None else "matching" if sync is None
                 else "running")
        return NodeStatus(self.get_name(), self.robot_id, phase, run.world.world_id,
                          sync.round if sync is not None else 0, run.received, run.sent,
                          run.drop_counts(), None if run.route is None else len(run.route),
                          self._matched_peers())

    def _matched_peers(self) -> tuple[int, ...]:
        """The robots whose state endpoints this node's graph holds, itself included: whom
        it can hear (a coordinator waits for every robot to match every other one)."""
        return tuple(sorted(startup.robots_heard(self) | {self.robot_id}))

    # -------------------------------------------------------------- callbacks

    def _on_world(self, msg: String) -> None:
        try:
            signer, body = self.trust.open(msg.data)
            self.trust.admit(signer, "world", {})
            world_msg = _decode_world(body, self.params.max_message_bytes)
        except (CodecError, TrustError) as exc:
            log_rejected("world", exc, node=self)
            return
        old = self._run
        if world_msg.world_id in self._done or (old is not None and
                                                world_msg.world_id == old.world.world_id):
            return  # a re-delivery (transient local) of a world already run
        if old is not None:
            self._worker.submit(lambda: self._supersede(old, world_msg.world_id))
        self._run = None
        if world_msg.algorithm == ORACLE_LABEL:
            return  # a world only the oracle answers
        n_agents, n_tasks = world_msg.world.n_agents, world_msg.world.n_tasks
        if not 0 <= self.robot_id < n_agents:
            self.get_logger().info(f"idle in world {world_msg.world_id}: robot "
                                   f"{self.robot_id} is not one of its {n_agents} agents")
            return
        run = self._run = WorldRun(world_msg, started=time.monotonic())
        refusal = self.limits.refusal(n_agents, n_tasks)
        if refusal is not None:
            self.get_logger().warning(f"world {world_msg.world_id}: {refusal}")
            self._worker.submit(lambda: self._report(run, Outcome(0, 0, False, (), (),
                                                                  refusal)))
            return
        peers = frozenset(self._peers)
        self._worker.submit(lambda: self._start(run, peers))
        early, self._early = self._early, self._early_memory()
        dropped, self._early_dropped = self._early_dropped, Counter()
        run.received += len(early) + sum(dropped.values())
        run.dropped.update(dropped)
        for text in early:  # offered after the start job, in arrival order; they passed
            self._take_state(text, early=True)  # the traffic hook when they arrived

    def _on_state(self, msg: String) -> None:
        if self._is_echo(msg.data):
            return
        if self._run is not None:
            self._run.received += 1
        verdict = "take" if self.traffic is None else \
            self.traffic.receive(msg.data, time.monotonic())
        if verdict == "take":
            self._take_state(msg.data)
        elif verdict == "drop" and self._run is not None:
            self._run.dropped["injected"] += 1

    def _take_state(self, text: str, *, early: bool = False) -> None:
        """Authenticate, decode and check one received state of the current world and hand
        it to the rounds (on the worker).

        A state of another world may be of the next one, which a neighbour started before
        this robot got its world message: it is kept (:data:`EARLY_PER_ROBOT`) and taken
        (``early``) when that world starts, instead of waiting for a resend.
        """
        run = self._run
        if run is None:
            try:  # an oversized text is never kept for a world that would refuse it anyway
                codec.check_size(text, self.params.max_message_bytes)
            except CodecError as exc:
                log_rejected("state", exc, node=self)
                self._early_dropped[exc.reason] += 1  # counted in the next world's result
                return
            self._early.append(text)
            return
        world = run.world
        try:
            signer, body = self.trust.open(text)
            state, wrong = _decode_state(body, world.world_id, world.algorithm,
                                         world.world.n_agents, world.world.n_tasks,
                                         self.params.max_message_bytes)
            self.trust.admit(signer, "state", {"sender": state.sender})
            if state.sender == self.robot_id:  # not our echo (see above): not ours at all
                raise _Spoofed(f"a state under this robot's own id {self.robot_id} that it "
                               "did not send")
            if wrong is not None:
                raise wrong
        except (CodecError, TrustError, StateError, _Spoofed) as exc:
            reason = SEMANTICS if isinstance(exc, StateError) else exc.reason
            if reason == "world_id":  # routine: the previous world's, or the next's
                if not early:
                    self._early.append(text)
                    run.dropped[reason] += 1
                return
            log_rejected("state", exc, node=self)
            run.dropped[reason] += 1
            if (flooded := self._flood.dropped(reason, time.monotonic())) is not None:
                self.get_logger().warning(flooded)
            return
        self._peers.add(state.sender)
        self._worker.submit_item((run, state))

    def _on_tick(self) -> None:
        if self.traffic is not None:
            for text in self.traffic.due(time.monotonic()):  # held back long enough
                self._take_state(text)

    def _run_clock(self) -> None:
        """Queue the synchroniser's timer work on the worker every half resend period, from
        a thread of its own: a ROS timer's turn waits in the events executor's queue behind
        an event per message received, and a flood queues them faster than the robot takes
        them (ticks seconds late, then none: no resend, no round ever completed)."""
        while not self._stopped.wait(self.timing.resend_period / 2):
            run = self._run
            if run is not None and not run.tick_pending:
                run.tick_pending = True  # one tick queued at a time, however long a step is
                # states failing the seal check by the hundred: honest ones drown among them
                drowned = self._flood.flooded(UNAUTHENTICATED, time.monotonic())
                self._worker.submit(partial(self._tick, run, drowned))

    # ------------------------------------------------------ on the worker thread

    def _start(self, run: WorldRun, peers: frozenset[int]) -> None:
        """Build the allocator and the synchroniser of a world, then begin when matched
        (``peers``: robots heard in earlier worlds, which DDS has matched already)."""
        now = time.monotonic()
        try:
            started = start_world(run.world, self.robot_id, now=now, timing=self.timing,
                                  simulate_loss=self.SIMULATES_LOSS, matched=peers)
        except Exception as exc:  # noqa: BLE001 - e.g. options the algorithm refuses
            self.get_logger().error(f"world {run.world.world_id}: cannot start: {exc}")
            self._report(run, Outcome(0, 0, False, (), (), f"cannot start: {exc}"))
            return
        if isinstance(started, Outcome):
            self._report(run, started)
            return
        run.sync = started
        run.waiting_since = now
        self._start_when_matched(run, now)

    def _offer_states(self, batch: Sequence[tuple[WorldRun, StateMessage]]) -> None:
        """Offer received states to their worlds' rounds, in arrival order (one batch of
        :meth:`Worker.submit_item`), each as its own step."""
        for run, state in batch:
            self._step(run, partial(self._offer, run, state))

    def _offer(self, run: WorldRun, state: StateMessage, now: float) -> Sequence[StateMessage]:
        return run.sync.offer(state, now) if run.sync is not None else ()

    def _tick(self, run: WorldRun, drowned: bool) -> None:
        """The synchroniser's timer work; ``drowned``: see :meth:`RoundSync.tick`."""
        run.tick_pending = False
        if run.sync is None:
            return
        if run.waiting_since is not None:
            self._start_when_matched(run, time.monotonic())
        else:
            self._step(run, partial(run.sync.tick, drowned=drowned))

    def _start_when_matched(self, run: WorldRun, now: float) -> None:
        """Begin round 1 once DDS has matched the state topic with every robot of the world
        (or after a round timeout): a state published before matching reaches nobody, and
        would cost a resend period per unmatched peer. States that arrive meanwhile wait
        in the synchroniser's inbox."""
        assert run.sync is not None and run.waiting_since is not None
        n = run.world.world.n_agents
        matched = self._state_pub.get_subscription_count() >= n and \
            self._state_sub.get_publisher_count() >= n
        if matched or now - run.waiting_since > self.timing.round_timeout:
            run.waiting_since = None
            self._step(run, run.sync.start)

    def _supersede(self, run: WorldRun, by: str) -> None:
        """A new world arrived: stop the old one and tell its neighbours (no result)."""
        sync = run.sync
        if sync is None or sync.finished:
            return
        self.get_logger().warning(f"world {run.world.world_id} superseded by {by}")
        with suppress(CodecError):
            self._publish_states(run, [sync.abort(f"superseded by {by}")])

    def _step(self, run: WorldRun, action: Callable[[float], Sequence[StateMessage]]) -> None:
        """Run one synchroniser step, publish what it returns, report when it stops.

        The allocator and the payload it produces are beyond this node's control: if either
        fails (an exception, or a state the schema refuses), this robot gives the world up
        and reports why, but the node lives on for the next world.
        """
        sync = run.sync
        if sync is None:
            return  # a state queued before the world could start
        if sync.finished:  # a laggard's state: the synchroniser answers with our final one
            with suppress(CodecError):
                self._publish_states(run, list(action(time.monotonic())))
            return
        timeouts, lost = sync.counters.timeouts, set(sync.counters.lost_peers)
        try:
            out = list(action(time.monotonic()))
            self._publish_states(run, out)
        except Exception as exc:  # noqa: BLE001 - see the docstring
            self.get_logger().error(f"world {sync.world_id}: giving up: {exc!r}")
            final = sync.abort(f"{type(exc).__name__}: {exc}")
            out = [final] if final is not None else []
            with suppress(CodecError):
                self._publish_states(run, out)
        if sync.counters.timeouts > timeouts:
            self.get_logger().warning(f"world {sync.world_id}: round {sync.round} timed out "
                                      "waiting for neighbours; proceeding with what it has")
        for peer in sorted(set(sync.counters.lost_peers) - lost):
            self.get_logger().warning(f"world {sync.world_id}: neighbour {peer} lost "
                                      f"(silent for {self.timing.dropout_timeout} s)")
        if sync.finished:
            assert sync.outcome is not None
            if sync.final_message is not None and sync.final_message not in out:
                with suppress(CodecError):
                    self._publish_states(run, [sync.final_message])
            self._report(run, sync.outcome)

    # ---------------------------------------------------------------- helpers

    def _early_memory(self) -> deque[str]:
        return deque(maxlen=EARLY_PER_ROBOT * self.params.fleet_size)

    def _is_echo(self, text: str) -> bool:
        with self._echo_lock:
            return text in self._echoes

    def _publish_states(self, run: WorldRun, messages: Sequence[StateMessage | None]) -> None:
        for message in messages:
            if message is not None:
                self._publish(run, message)

    def _publish(self, run: WorldRun, message: StateMessage) -> None:
        """Publish one state of ``run``'s world, sealed (remembered, to skip its echo)."""
        if self.traffic is not None:
            self.traffic.publishing(message.round)
        world = run.world.world
        body = run.encoded.get(message)
        if body is None:  # a resend (the same message again) is not encoded again
            body = codec.encode_state(message, n_agents=world.n_agents, n_tasks=world.n_tasks)
            if len(run.encoded) >= ENCODED_MEMORY:
                del run.encoded[next(iter(run.encoded))]
            run.encoded[message] = body
        text = self.trust.seal_to_robots(body, range(world.n_agents))
        with self._echo_lock:
            self._echoes.append(text)
        self._state_pub.publish(String(data=text))
        run.sent += 1
        run.sent_bytes += len(text)

    def _report(self, run: WorldRun, outcome: Outcome) -> None:
        """Publish the result and the route of the world just finished."""
        world_msg = run.world
        world = world_msg.world
        route = list(outcome.route)
        if world_msg.refine and outcome.converged and route:
            from gaca_ros.core.refine import refine_routes

            mine = [route if i == self.robot_id else [] for i in range(world.n_agents)]
            route = list(refine_routes(world, mine)[self.robot_id])
        sync = run.sync
        resends = timeouts = catch_ups = 0
        lost: tuple[int, ...] = ()
        if sync is not None:
            resends, timeouts = sync.counters.resends, sync.counters.timeouts
            catch_ups = sync.counters.catch_ups
            lost = tuple(sorted(sync.lost))
            self._peers.difference_update(sync.counters.lost_peers)  # DDS may re-match them
        result = ResultMessage(
            world_id=world_msg.world_id, robot=self.robot_id, route=tuple(route),
            iterations=outcome.iterations, rounds=outcome.rounds, converged=outcome.converged,
            cost=world.route_cost(self.robot_id, route),
            owners=outcome.owners if outcome.owners else (-1,) * world.n_tasks,
            reason=outcome.reason, seconds=time.monotonic() - run.started,
            counters=Counters(sent=run.sent, sent_bytes=run.sent_bytes,
                              received=run.received, resends=resends, timeouts=timeouts,
                              catch_ups=catch_ups, lost_peers=lost,
                              dropped=run.drop_counts()))
        # done before the result is out: whoever got the result reads the status "done"
        run.route = tuple(route)
        self._done = [*self._done[-DONE_MEMORY + 1:], world_msg.world_id]
        self._result_pub.publish(String(data=self.trust.seal(
            codec.encode_result(result, n_tasks=world.n_tasks))))
        self._route_pub.publish(self._path(world_msg, route))
        self.get_logger().info(
            f"world {world_msg.world_id}: {len(route)} task(s), cost {result.cost:.3f}, "
            f"iterations {outcome.iterations}, rounds {outcome.rounds}, "
            f"{'converged' if outcome.converged else 'NOT converged: ' + str(outcome.reason)}")

    def _path(self, world_msg: WorldMessage, route: Sequence[int]) -> Path:
        """The route as poses at the task positions, in visiting order."""
        tasks = world_msg.world.tasks
        path = Path()
        path.header.frame_id = topics.FRAME_ID
        path.header.stamp = self.get_clock().now().to_msg()
        for task in route:
            pose = PoseStamped()
            pose.header = path.header
            pose.pose.position.x, pose.pose.position.y = (float(v) for v in tasks[task])
            pose.pose.orientation.w = 1.0
            path.poses.append(pose)
        return path


def make_robots(node_class: type[RobotNode] = RobotNode, args: Sequence[str] | None = None,
                **node_kwargs) -> list[RobotNode]:
    """The robots of this process: one per ``robot_ids`` entry, else one for ``robot_id``.

    ``args``: the process's arguments as ``rclpy.init`` got them (default ``sys.argv``);
    ``node_kwargs`` go to every node (e.g. ``context=`` for tests with private contexts).
    """
    ids = requested_parameter("robot_ids", args, **node_kwargs)
    if not isinstance(ids, list) or not all(type(i) is int for i in ids):
        raise ValueError(f"robot_ids must be a list of integers, got {ids!r}")
    if len(set(ids)) != len(ids):
        raise ValueError(f"robot_ids {ids} repeats an id")
    if not ids:
        ids = [requested_parameter("robot_id", args, **node_kwargs)]
    return [node_class(robot_id, **node_kwargs) for robot_id in ids]


def requested_parameter(name: str, args: Sequence[str] | None, **node_kwargs):
    """Robot parameter ``name`` as this process sets it for every node, before any node
    exists (a node's name is fixed when it is built, so the robot's id must be known
    first): ``parameter_overrides`` in ``node_kwargs``, else the node's ``cli_args``, else
    the process's ``args`` (:func:`~gaca_ros.ros.nodes.startup.process_parameters`), else the
    default. The robot node declares it again, with its type and range.

    Not a probe node: creating and destroying one in the process before the robots (even
    one with no endpoint of its own but ``/parameter_events``) left robots unheard at
    start-up, and a RobotNode as the probe left its re-created readers deaf (measured with
    20 robot processes; ``docs/ros_reliability.md``).
    """
    for override in reversed(node_kwargs.get("parameter_overrides", ())):
        if override.name == name:
            return override.value
    given = {**startup.process_parameters(args),
             **startup.process_parameters(node_kwargs.get("cli_args") or [])}
    return given.get(name, params.defaults(params.ROBOT)[name])


def main(args: list[str] | None = None, node_class: type[RobotNode] = RobotNode) -> None:
    """Spin this process's robots until Ctrl-C or shutdown, then destroy them."""
    start_process(node_class.__name__, args)
    from gaca_ros.ros.nodes import fleet_robot

    mode, ids = fleet_robot.requested_mode(args)
    if mode == "fleet":  # the old spelling of ``ros2 run gaca_ros fleet_robot``
        rclpy.logging.get_logger("robot").warning(
            "mode:=fleet is deprecated: run the fleet_robot executable (docs/fleet_mode.md)")
        fleet_robot.main(robot_ids=ids)
        return
    try:
        nodes = make_robots(node_class, args)
    except (KeyboardInterrupt, ExternalShutdownException):
        rclpy.try_shutdown()
        return
    except BaseException:
        rclpy.try_shutdown()
        raise
    spin_until_shutdown(nodes)


if __name__ == "__main__":
    main()
