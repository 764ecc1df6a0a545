#!/usr/bin/env python3
"""Sealing overhead per round of one robot in a 20-robot fleet (issue 12 target: <= 10%).

One robot's CPU per round is its allocator step plus its receive path: encode its own
state, then decode and check every neighbour's. With a keystore it also seals its own state
and opens every neighbour's. Two seals are measured: the MAC vector robots' states carry
(``gaca/mac1``: a body digest, one keyed-BLAKE2b tag per receiver, each receiver checking
its own) and, for comparison, an Ed25519 signature per state (``gaca/sig1``, what a
version-1 keystore does and what worlds and results carry). This script replays real GACA
and CBBA runs on paper-protocol worlds in one process, timing robot 0 only (it runs first
in each phase, so it pays for GACA's shared tables as a lone robot process does), and
prints each seal's work as a share of that round's CPU, and the bytes it adds. DDS and
rclpy costs (serialising, the executor, callbacks) are left out of the baseline, so the
shares are overestimates. Prints figures, asserts nothing:

    .venv/bin/python scripts/bench_trust.py --worlds 5 --agents 20
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass, field

from gaca_ros import codec
from gaca_ros.codec import StateMessage
from gaca_ros.core.algorithms import make_allocator
from gaca_ros.core.generate import paper_worlds
from gaca_ros.core.simulator import default_max_rounds
from gaca_ros.core.state_checks import check_state
from gaca_ros.core.topology import world_adjacency
from gaca_ros.trust import Keystore, Trust, create_keystore, robot_identity

OPTIONS = {"gaca": {}, "cbba": {"score": "minsum"}}
#: The seals compared: name -> how robot ``i`` of ``n`` seals a state.
SEALS = {"mac": lambda trust, text, n: trust.seal_to_robots(text, range(n)),
         "ed25519": lambda trust, text, n: trust.seal(text)}


@dataclass
class Cost:
    """Robot 0's CPU seconds and bytes over one run, per seal."""

    base: float = 0.0
    plain_bytes: int = 0
    seal: dict[str, float] = field(default_factory=lambda: dict.fromkeys(SEALS, 0.0))
    sealed_bytes: dict[str, int] = field(default_factory=lambda: dict.fromkeys(SEALS, 0))


def replay(world, algorithm: str, trusts: list[Trust]) -> Cost:
    """Robot 0's round CPU without sealing and its sealing CPU, summed over one run."""
    adj = world_adjacency(world, "full")
    agents = [make_allocator(algorithm, world, i, adjacency=adj, **OPTIONS[algorithm])
              for i in range(world.n_agents)]
    n, m = world.n_agents, world.n_tasks
    cost = Cost()
    clock = time.process_time
    for round_ in range(1, default_max_rounds(world, adj) + 1):
        texts: list[str] = []
        sealed: dict[str, list[str]] = {name: [] for name in SEALS}
        for i, agent in enumerate(agents):
            t0 = clock()
            agent.local_step()
            text = codec.encode_state(StateMessage("bench", round_, agent.outgoing_state()),
                                      n_agents=n, n_tasks=m)
            if i == 0:
                cost.base += clock() - t0
                cost.plain_bytes += len(text)
            for name, seal in SEALS.items():
                t0 = clock()
                sealed[name].append(seal(trusts[i], text, n))
                if i == 0:
                    cost.seal[name] += clock() - t0
                    cost.sealed_bytes[name] += len(sealed[name][-1])
            texts.append(text)
        for name, envelopes in sealed.items():
            t0 = clock()
            for envelope in envelopes[1:]:
                signer, _ = trusts[0].open(envelope)
                trusts[0].admit(signer, "state", {"sender": int(signer.split("/")[1])})
            cost.seal[name] += clock() - t0
        t0 = clock()
        received = []
        for text in texts[1:]:
            msg = codec.decode_state(text, world_id="bench", algorithm=algorithm, n_agents=n,
                                     n_tasks=m)
            check_state(msg.state, n, m)
            received.append(msg.state)
        agents[0].incoming_states(received)
        cost.base += clock() - t0
        for i, agent in enumerate(agents[1:], start=1):
            agent.incoming_states([agents[0].outgoing_state()] +
                                  [s for j, s in enumerate(received, start=1) if j != i])
        if all(agent.converged() for agent in agents):
            break
    return cost


def per_text(trusts: list[Trust], agents: int) -> str:
    """Seal and open CPU of a 4 kB text under each seal (robot 1 seals, robot 0 opens)."""
    sample = "x" * 4000
    figures = []
    for name, seal in SEALS.items():
        envelope = seal(trusts[1], sample, agents)
        t0 = time.process_time()
        for _ in range(1000):
            seal(trusts[1], sample, agents)
        t1 = time.process_time()
        for _ in range(1000):
            trusts[0].open(envelope)
        t2 = time.process_time()
        figures.append(f"{name} seal {(t1 - t0) * 1e3:.0f} us, open {(t2 - t1) * 1e3:.0f} us")
    return "; ".join(figures)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--worlds", type=int, default=5, help="worlds (default 5)")
    p.add_argument("--agents", type=int, default=20, help="agents per world (default 20)")
    p.add_argument("--seed", type=int, default=0, help="world seed (default 0)")
    args = p.parse_args(argv)
    worlds = list(paper_worlds(args.worlds, sizes=(args.agents,), seed=args.seed))
    with tempfile.TemporaryDirectory(prefix="gaca-bench-trust-") as tmp:
        keystore = Keystore.load(create_keystore(f"{tmp}/ks", robots=args.agents))
        trusts = [Trust(keystore, robot_identity(i)) for i in range(args.agents)]
    print(f"{len(worlds)} paper worlds x {args.agents} agents (tasks "
          f"{min(w.n_tasks for w in worlds)}-{max(w.n_tasks for w in worlds)}); a 4 kB text "
          f"(CPU): {per_text(trusts, args.agents)}")
    for algorithm in OPTIONS:
        costs = [replay(world, algorithm, trusts) for world in worlds]
        for name in SEALS:
            shares = [100 * c.seal[name] / c.base for c in costs]
            growth = [100 * (c.sealed_bytes[name] - c.plain_bytes) / c.plain_bytes
                      for c in costs]
            print(f"{algorithm} {name:>7}: sealing adds {statistics.median(shares):.1f}% "
                  f"(median; max {max(shares):.1f}%) to robot 0's CPU per round; "
                  f"{statistics.median(growth):.1f}% bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
