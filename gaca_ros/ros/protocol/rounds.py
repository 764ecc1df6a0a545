"""Synchronous rounds over an asynchronous transport, ending exactly where the simulator ends.

Pure Python (no rclpy): the robot node feeds it decoded states and clock ticks and publishes
what it returns, so every rule here is tested without ROS.

More (design notes, measurements): docs/modules.md, ``gaca_ros.ros.protocol.rounds``.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Collection, Mapping

import numpy as np

from gaca_ros.wire.codec import StateMessage, WorldMessage
from gaca_ros.core.algorithms import make_allocator
from gaca_ros.core.interface import Allocator, AgentState
from gaca_ros.core.simulator import default_max_rounds
from gaca_ros.core.topology import Adjacency, components, diameter, world_adjacency

#: Longest wait between two resends that brought nothing new, in resend periods.
RESEND_BACKOFF = 2
#: Why the synchroniser dropped a decoded state (counted beside the codec's reasons).
DROP_REASONS = ("stale", "duplicate", "future", "not_neighbour", "length")


@dataclass(frozen=True)
class RoundTiming:
    """Wall-clock limits of the round protocol (seconds)."""

    round_timeout: float = 3.0
    dropout_timeout: float = 6.0
    resend_period: float = 0.2

    def __post_init__(self) -> None:
        for name in ("round_timeout", "dropout_timeout", "resend_period"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive")


@dataclass(frozen=True)
class Outcome:
    """How one robot's run of one world ended."""

    iterations: int | None
    rounds: int
    converged: bool
    route: tuple[int, ...]
    owners: tuple[int, ...]
    reason: str | None = None


@dataclass
class SyncCounters:
    """What the synchroniser did besides the algorithm's work."""

    resends: int = 0
    timeouts: int = 0
    catch_ups: int = 0
    lost_peers: set[int] = field(default_factory=set)
    dropped: Counter[str] = field(default_factory=Counter)


class SimulatedLoss:
    """The simulator's message loss, drawn exactly as ``core.simulator.simulate`` draws it.

    The simulator uses one generator for the whole team: each round, agent by agent in id
    order, one uniform draw per neighbour (sorted). Every robot replays that stream and
    keeps its own slice, so a lossy ROS run drops the very messages the simulator drops
    (as long as no robot drops out or catches up: the simulator draws only for live robots).
    """

    def __init__(self, adj: Adjacency, agent_id: int, loss: float, seed: int) -> None:
        counts = [len(nbrs) for nbrs in adj]
        self.rng = np.random.default_rng(seed)
        self.loss = loss
        self.total = sum(counts)
        self.start = sum(counts[:agent_id])
        self.stop = self.start + counts[agent_id]

    def kept(self) -> np.ndarray:
        """This round's keep mask over the sorted neighbours; call once per round."""
        return self.rng.random(self.total)[self.start:self.stop] >= self.loss


class RoundSync:
    """Drives one allocator through the rounds of one world (see the module docstring).

    Every method takes the current time and returns the state messages to publish, in
    order; :attr:`outcome` is set once the robot has stopped.
    """

    def __init__(self, allocator: Allocator, *, world_id: str, adjacency: Adjacency,
                 max_rounds: int, now: float, timing: RoundTiming = RoundTiming(),
                 loss: SimulatedLoss | None = None, matched: Collection[int] = ()) -> None:
        self.allocator = allocator
        self.agent_id = allocator.agent_id
        self.world_id = world_id
        self.neighbours = tuple(sorted(adjacency[self.agent_id]))
        self.depth = diameter(adjacency)
        self.max_rounds = max_rounds
        self.timing = timing
        self.loss = loss
        self.counters = SyncCounters()
        self.outcome: Outcome | None = None
        self.round = 0  # the round whose state this robot published last
        self._inbox: dict[int, dict[int, StateMessage]] = {}
        self._finals: dict[int, StateMessage] = {}
        self._heard: dict[int, float] = {}
        self._lost: set[int] = set()
        self._sent: dict[int, StateMessage] = {}
        self._ball: dict[int, list[bool]] = {}
        self._snapshots: dict[int, tuple[tuple[int, ...], tuple[int, ...]]] = {}
        #: the fleet's decision from a neighbour's final state: (stop, converged, its round)
        self._stop_at: tuple[int, bool, int] | None = None
        self._latest = 0  # the latest round a running neighbour was heard in
        self._seen: dict[int, int] = {}  # the latest round heard from each neighbour
        self._matched = frozenset(matched)  # heard in an earlier world: DDS matched us
        self._final: StateMessage | None = None
        self._started = self._round_started = self._progress = self._final_sent = now
        self._excused = now  # silence before this is not counted (see ``tick``'s drowned)
        self._resent = now  # the latest resend, or the start of the round
        self._backoff = timing.resend_period  # the wait before the next resend

    # ----------------------------------------------------------------- public API

    @property
    def finished(self) -> bool:
        return self.outcome is not None

    @property
    def lost(self) -> frozenset[int]:
        """Neighbours lost now (silent, not heard again); ``counters.lost_peers`` also keeps
        those that came back."""
        return frozenset(self._lost)

    def start(self, now: float) -> list[StateMessage]:
        """Record the state before round 1 and, unless that already ends the run, begin it -
        or begin the neighbours' round straight away when they are already past round 1
        (a restarted or late robot, see the module docstring)."""
        self._record(0, set(self.neighbours))
        if self.finished:
            return []
        if self._latest > 1:
            self.counters.catch_ups += 1
        return self._begin(max(1, self._latest), now) + self._advance(now)

    def offer(self, msg: StateMessage, now: float) -> list[StateMessage]:
        """Take one decoded state of this world from the transport."""
        sender = msg.sender
        if sender == self.agent_id:
            return []  # our own publication, echoed by the shared topic
        if sender not in self.neighbours:
            self.counters.dropped["not_neighbour"] += 1
            return []
        if self.finished:
            if msg.final:  # it needs our final state no more (see ``tick``)
                self._finals[sender] = msg
            return self._answer_laggard(msg, now)
        if len(msg.conv) != self.depth:
            self.counters.dropped["length"] += 1
            return []
        self._heard[sender] = now
        self._lost.discard(sender)
        if msg.final or msg.round > self._seen.get(sender, 0):
            self._seen[sender] = max(msg.round, self._seen.get(sender, 0))
            self._progress = now  # something new: the exchange is not stuck
            self._backoff = self.timing.resend_period
        if msg.final:
            self._finals[sender] = msg
            if msg.stop is not None and self._stop_at is None:
                self._stop_at = (msg.stop, bool(msg.converged), msg.round)
            if msg.round >= self.round:
                self._inbox.setdefault(msg.round, {})[sender] = msg
            return self._advance(now)
        if msg.round < self.round:
            self.counters.dropped["stale"] += 1
            return []
        if msg.round > self.max_rounds + self.depth + 1:
            self.counters.dropped["future"] += 1
            return []
        slot = self._inbox.setdefault(msg.round, {})
        if sender in slot:
            self.counters.dropped["duplicate"] += 1
            return []
        slot[sender] = msg
        self._latest = max(self._latest, msg.round)
        return self._advance(now)

    def tick(self, now: float, *, drowned: bool = False) -> list[StateMessage]:
        """Timer work: declare silent neighbours lost, time a round out, resend when stuck.

        ``drowned``: honest states may be drowned now (a robot with a keystore flooded with
        states that fail the seal check: the flood pushes honest states out of the reader's
        history before they are read, and every state taken is authentic). A neighbour's
        silence is then no sign it is gone or slow: silence until now is not counted (no
        dropout, no round timeout, so the rounds stay the simulator's), and the round's
        states go out every ``resend_period`` until they get through; once stopped, the
        final state, until every neighbour has sent its own (a laggard's state, which it
        answers, drowns as well).
        """
        if self.finished:
            return self._final_on_the_clock(now) if drowned else []
        if drowned:
            self._excused = now
        for peer in self.neighbours:
            quiet = now - max(self._heard.get(peer, self._started), self._excused)
            if peer not in self._lost and peer not in self._finals and \
                    quiet > self.timing.dropout_timeout:
                self._lost.add(peer)
                self.counters.lost_peers.add(peer)
        out = self._advance(now)
        if out or self.finished:
            return out
        if now - max(self._round_started, self._excused) > self.timing.round_timeout:
            self.counters.timeouts += 1
            return self._complete(now, timed_out=True)
        heard = self._inbox.get(self.round, {})
        waiting = [n for n in self._live() if n not in heard]
        # a neighbour never heard (in this world or an earlier one) may not have matched
        # our writer yet (DDS gives a late reader nothing published before), and a drowned
        # state is lost whatever else arrives: resend on the clock; otherwise
        # only once nothing new has arrived for a period (a slow round is no loss)
        unheard = any(n not in self._seen and n not in self._matched for n in waiting)
        clock = unheard or drowned
        since = self._resent if clock else max(self._resent, self._progress)
        if now - since < self._backoff:
            return []
        self._resent = now
        # each resend that brought nothing new waits twice as long (up to RESEND_BACKOFF
        # periods): a fleet that is merely slow, e.g. still starting, is not flooded;
        # a drowned one resends every period
        self._backoff = self.timing.resend_period if drowned else \
            min(2 * self._backoff, RESEND_BACKOFF * self.timing.resend_period)
        out = self._may_be_lost(waiting)
        self.counters.resends += bool(out)
        return out

    def abort(self, reason: str) -> StateMessage | None:
        """Stop without a fleet-wide decision (e.g. a new world arrived); returns the final
        state that tells neighbours to stop waiting for this robot."""
        if not self.finished:
            self._finish(None, False, reason, decided=False)
        return self._final

    @property
    def final_message(self) -> StateMessage | None:
        return self._final

    # ------------------------------------------------------------------ internals

    def _begin(self, round_: int, now: float) -> list[StateMessage]:
        self.allocator.local_step()
        conv = tuple(self._ball_value(round_ - 1 - d, d) for d in range(self.depth))
        msg = StateMessage(self.world_id, round_, self.allocator.outgoing_state(), conv=conv)
        self.round = round_
        self._sent[round_] = msg
        self._sent.pop(round_ - 2, None)
        self._round_started = self._progress = self._resent = now
        self._backoff = self.timing.resend_period
        return [msg]

    def _may_be_lost(self, waiting: list[int]) -> list[StateMessage]:
        """Our states a neighbour this round is ``waiting`` for may lack: the current
        round's, and the previous round's when one of them was last heard in an earlier
        round (it may be stuck there for want of ours)."""
        behind = any(self._seen.get(n, 0) < self.round for n in waiting)
        rounds = (self.round - 1, self.round) if behind else (self.round,)
        return [self._sent[r] for r in rounds if r in self._sent]

    def _ball_value(self, m: int, d: int) -> bool:
        """Whether everyone within ``d`` hops had converged after round ``m``; False for a
        round this robot skipped (it joined late) and so cannot vouch for."""
        entry = self._ball.get(m)
        return entry is not None and len(entry) > d and entry[d]

    def _live(self) -> list[int]:
        """Neighbours whose state this round still needs: not lost, not stopped."""
        return [n for n in self.neighbours if n not in self._lost and n not in self._finals]

    def _advance(self, now: float) -> list[StateMessage]:
        out: list[StateMessage] = []
        while not self.finished:
            if self._stop_at is not None:
                iterations, converged, at = self._stop_at
                if iterations in self._snapshots:
                    reason = None if converged else f"no convergence within {iterations} rounds"
                    self._finish(iterations, converged, reason, decided=True)
                    break
                if iterations < self.round or at >= self.round + 2:  # left behind
                    self._finish(None, False, f"the fleet stopped at round {iterations} "
                                 "without this robot", decided=False)
                    break
            if self.round == 0:
                break
            if self._latest >= self.round + 2:  # left behind: catch up (module docstring)
                self.counters.catch_ups += 1
                out.extend(self._complete(now, timed_out=True, next_round=self._latest))
                continue
            inbox = self._inbox.get(self.round, {})
            if any(n not in inbox for n in self._live()):
                break
            out.extend(self._complete(now, timed_out=False))
        return out

    def _complete(self, now: float, *, timed_out: bool,
                  next_round: int | None = None) -> list[StateMessage]:
        """End the current round with what it has, then begin the next (``next_round``
        when catching up) unless stopped."""
        r = self.round
        heard = self._inbox.pop(r, {})
        missing = [n for n in self._live() if n not in heard]
        assert timed_out or not missing
        decided = self._widen(r, heard, bool(missing))
        if decided:
            return []
        stand_in = {n: m for n, m in self._finals.items() if n not in heard}
        states: dict[int, AgentState] = {n: m.state for n, m in {**stand_in, **heard}.items()}
        if self.loss is not None:
            keep = self.loss.kept()
            states = {n: s for n, kept in zip(self.neighbours, keep)
                      if kept and (s := states.get(n)) is not None}
        self.allocator.incoming_states([states[n] for n in sorted(states)])
        self._record(r, {*heard, *self._finals})
        if self.finished:
            return []
        for skipped in range(r + 1, next_round or r + 1):
            self._inbox.pop(skipped, None)
        return self._begin(next_round or r + 1, now)

    def _widen(self, r: int, heard: Mapping[int, StateMessage], incomplete: bool) -> bool:
        """Fold the neighbours' ``conv`` of round ``r`` into the ball; True once decided."""
        for d in range(self.depth):
            m = r - 1 - d
            entry = self._ball.get(m)
            if entry is None or len(entry) != d + 1:
                continue  # before round 0, or a round skipped while catching up
            entry.append(entry[d] and not incomplete and all(s.conv[d] for s in heard.values()))
            if d + 1 == self.depth and self._decide(m):
                return True
        return False

    def _record(self, r: int, present: set[int]) -> None:
        """After round ``r`` (0: before the first): snapshot the result, start its ball.
        Holding a task for a neighbour not ``present`` in the round is not convergence
        (module docstring)."""
        agent = self.allocator
        owners = tuple(int(o) for o in agent.believed_owners())
        self._snapshots[r] = (tuple(int(t) for t in agent.route()), owners)
        absent = set(self.neighbours) - present
        self._ball[r] = [bool(agent.converged()) and absent.isdisjoint(owners)]
        if self.depth == 0:
            self._decide(r)

    def _decide(self, m: int) -> bool:
        if self._ball[m][self.depth]:
            self._finish(m, True, None, decided=True)
        elif m >= self.max_rounds:
            self._finish(self.max_rounds, False,
                         f"no convergence within {self.max_rounds} rounds", decided=True)
        return self.finished

    def _finish(self, iterations: int | None, converged: bool, reason: str | None, *,
                decided: bool) -> None:
        """Stop. ``decided``: the fleet-wide decision (every robot stops at ``iterations``);
        otherwise this robot leaves on its own and reports its latest snapshot."""
        if decided and iterations in self._snapshots:
            route, owners = self._snapshots[iterations]
        else:  # nothing before start(): a world superseded while DDS was still matching
            route, owners = self._snapshots[max(self._snapshots)] if self._snapshots else ((), ())
        self.outcome = Outcome(iterations, self.round, converged, route, owners, reason)
        last = self._sent.get(self.round)
        if last is not None:
            self._final = StateMessage(self.world_id, last.round, last.state, conv=last.conv,
                                       final=True, stop=iterations if decided else None,
                                       converged=converged if decided else None)

    def _final_on_the_clock(self, now: float) -> list[StateMessage]:
        """Drowned after stopping: the final state every ``resend_period`` while a live
        neighbour has not sent its own."""
        waiting = [n for n in self.neighbours if n not in self._finals and n not in self._lost]
        if not waiting or self._final is None or \
                now - self._final_sent < self.timing.resend_period:
            return []
        self._final_sent = now
        return [self._final]

    def _answer_laggard(self, msg: StateMessage, now: float) -> list[StateMessage]:
        """A neighbour still running after we stopped: resend our final state, rate-limited."""
        if msg.final or self._final is None or \
                now - self._final_sent < self.timing.resend_period:
            return []
        self._final_sent = now
        return [self._final]


def start_world(msg: WorldMessage, agent_id: int, *, now: float,
                timing: RoundTiming = RoundTiming(), simulate_loss: bool = False,
                matched: Collection[int] = ()) -> RoundSync | Outcome:
    """Robot ``agent_id``'s synchroniser for a world message, or the outcome right away when
    the world cannot be run (a disconnected graph: the simulator's refusal, verbatim).

    A world's simulated loss (``loss``/``seed``) is an experiment's fault, drawn only when
    ``simulate_loss`` (the ``fault_robot`` executable); any other robot refuses such a
    world rather than silently running it without the loss. ``matched``: robots this one
    heard in an earlier world, so DDS has matched them (see :meth:`RoundSync.tick`).
    """
    if msg.loss > 0.0 and not simulate_loss:
        return Outcome(0, 0, False, (), (), "the world asks for simulated loss, which only "
                       "the fault_robot executable draws")
    world = msg.world
    adj = world_adjacency(world, msg.topology)
    parts = components(adj)
    if len(parts) > 1:
        return Outcome(0, 0, False, (), (),
                       f"communication graph is disconnected ({len(parts)} parts)")
    cap = default_max_rounds(world, adj) if msg.max_rounds is None else msg.max_rounds
    allocator = make_allocator(msg.algorithm, world, agent_id, adjacency=adj,
                               **dict(msg.options))
    loss = SimulatedLoss(adj, agent_id, msg.loss, msg.seed) if msg.loss > 0.0 else None
    return RoundSync(allocator, world_id=msg.world_id, adjacency=adj, max_rounds=cap,
                     now=now, timing=timing, loss=loss, matched=matched)
