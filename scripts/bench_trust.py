#!/usr/bin/env python3
"""Sealing overhead per round of one robot in a 20-robot fleet (issue 12 target: <= 10%).

One robot's CPU per round is its allocator step plus its receive path: encode its own
state, then decode and check every neighbour's. With a keystore it also seals its own state
and opens every neighbour's. Two seals are measured: the MAC vector robots' states carry
(``gaca/mac1``: a body digest, one keyed-BLAKE2b tag per receiver, each receiver checking
its own) and, for comparison, an Ed25519 signature per state (``gaca/sig1``, what a
version-1 keystore does and what worlds and results carry). This script replays real GACA
and CBBA runs on paper-protocol worlds in one process with ``profile_round.py``'s replay
(robot 0 timed only, on its own copy of the world, so it pays for GACA's per-world tables
as a lone robot process does), and prints each seal's work as a share of that round's CPU,
and the bytes it adds. DDS and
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
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from gaca_ros.core.generate import paper_worlds
from gaca_ros.wire.trust import Keystore, Trust, create_keystore, robot_identity

sys.path.insert(0, str(Path(__file__).resolve().parent))
from profile_round import replay as replay_rounds  # noqa: E402  (the same round, timed)

LABELS = ("gaca", "cbba-minsum")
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


def replay(world, label: str, trusts: list[Trust]) -> Cost:
    """Robot 0's round CPU without sealing and its sealing CPU, summed over one run: it
    seals its own state and opens every neighbour's, under each seal."""
    cost = Cost()
    clock = time.process_time
    n = world.n_agents

    def seal_round(texts: list[str]) -> None:
        cost.plain_bytes += len(texts[0])
        for name, seal in SEALS.items():
            t0 = clock()
            own = seal(trusts[0], texts[0], n)
            cost.seal[name] += clock() - t0
            cost.sealed_bytes[name] += len(own)
            envelopes = [seal(trusts[i], text, n) for i, text in enumerate(texts) if i]
            t0 = clock()
            for envelope in envelopes:
                signer, _ = trusts[0].open(envelope)
                trusts[0].admit(signer, "state", {"sender": int(signer.split("/")[1])})
            cost.seal[name] += clock() - t0

    spent: Counter[str] = Counter()
    replay_rounds(world, label, spent, on_round=seal_round)
    cost.base = sum(spent.values())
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
    for algorithm in LABELS:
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
