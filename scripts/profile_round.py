#!/usr/bin/env python3
"""Where one robot's CPU per round goes, component by component (issue 13).

Replays real runs on paper-protocol worlds in one process and times robot 0's share of
each round the way a lone robot process does it: its allocator step, encoding its own state,
then decoding (JSON parse + schema), semantically checking and absorbing every neighbour's
state. Robot 0 allocates on its own copy of the world, so it pays for GACA's per-world
tables and commits alone, as a robot process of its own does (the other robots share theirs
to keep the replay fast). DDS, rclpy and the round synchroniser are left out: the figures
are what the robot's own Python costs. Prints figures, asserts nothing:

    .venv/bin/python scripts/profile_round.py --worlds 5 --algorithms gaca,cbba-minsum
    .venv/bin/python scripts/profile_round.py --worlds 2 --profile 25   # + cProfile lines
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import time
from collections import Counter
from typing import Callable

from gaca_ros.wire import codec
from gaca_ros.wire.codec import StateMessage
from gaca_ros.core.algorithms import make_allocator
from gaca_ros.core.generate import paper_worlds
from gaca_ros.core.simulator import default_max_rounds
from gaca_ros.core.state_checks import check_state
from gaca_ros.core.topology import world_adjacency
from gaca_ros.core.world import World, world_from_dict
from gaca_ros.service import RunSettings, algorithm_options, label_settings

#: The components of a round, in the order the robot runs them.
COMPONENTS = ("local_step", "outgoing_state", "encode", "decode", "check_state",
              "incoming_states")


def replay(world: World, label: str, spent: Counter[str],
           profiler: cProfile.Profile | None = None,
           on_round: Callable[[list[str]], None] | None = None) -> int:
    """Run ``world`` with ``label`` to convergence, adding robot 0's CPU per component to
    ``spent`` (and its calls to ``profiler``); the number of rounds run. ``on_round`` gets
    every round's encoded states (robot 0's first), untimed, for work measured on top
    (``bench_trust.py`` seals and opens them)."""
    algorithm, settings = label_settings(label, RunSettings())
    options = algorithm_options(algorithm, settings)
    adj = world_adjacency(world, "full")
    own_world = world_from_dict(world.to_dict())  # robot 0's memo is its own
    agents = [make_allocator(algorithm, own_world if i == 0 else world, i, adjacency=adj,
                             **options) for i in range(world.n_agents)]
    n, m = world.n_agents, world.n_tasks
    clock = time.process_time

    def timed(component: str, work: Callable[[], object]) -> object:
        if profiler is not None:
            profiler.enable()
        t0 = clock()
        out = work()
        spent[component] += clock() - t0
        if profiler is not None:
            profiler.disable()
        return out

    rounds = 0
    for rounds in range(1, default_max_rounds(world, adj) + 1):
        timed("local_step", agents[0].local_step)
        for agent in agents[1:]:
            agent.local_step()
        states = [timed("outgoing_state", agents[0].outgoing_state),
                  *(agent.outgoing_state() for agent in agents[1:])]
        texts = [str(timed("encode", lambda: codec.encode_state(
            StateMessage("bench", rounds, states[0]), n_agents=n, n_tasks=m)))]
        texts += [codec.encode_state(StateMessage("bench", rounds, st), n_agents=n, n_tasks=m)
                  for st in states[1:]]
        received = [timed("decode", lambda t=t: codec.decode_state(
            t, world_id="bench", algorithm=algorithm, n_agents=n, n_tasks=m)).state
            for t in texts[1:]]
        for state in received:
            timed("check_state", lambda s=state: check_state(s, n, m))
        timed("incoming_states", lambda: agents[0].incoming_states(received))
        if on_round is not None:
            on_round(texts)
        for i, agent in enumerate(agents[1:], start=1):
            agent.incoming_states([st for j, st in enumerate(states) if j != i])
        if all(agent.converged() for agent in agents):
            break
    return rounds


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--worlds", type=int, default=5, help="worlds (default 5)")
    p.add_argument("--agents", type=int, default=20, help="agents per world (default 20)")
    p.add_argument("--algorithms", default="gaca,cbba-minsum",
                   help="comma-separated labels (default gaca,cbba-minsum)")
    p.add_argument("--seed", type=int, default=0, help="world seed (default 0)")
    p.add_argument("--profile", type=int, default=0, metavar="LINES",
                   help="also print the LINES costliest functions (cProfile, cumulative)")
    args = p.parse_args(argv)
    worlds = list(paper_worlds(args.worlds, sizes=(args.agents,), seed=args.seed))
    print(f"{len(worlds)} paper worlds x {args.agents} agents (tasks "
          f"{min(w.n_tasks for w in worlds)}-{max(w.n_tasks for w in worlds)}); robot 0's "
          f"CPU per round (ms), {args.agents - 1} neighbour states decoded per round")
    for label in (s.strip() for s in args.algorithms.split(",") if s.strip()):
        spent: Counter[str] = Counter()
        profiler = cProfile.Profile() if args.profile else None
        rounds = sum(replay(world, label, spent, profiler) for world in worlds)
        total = sum(spent.values())
        print(f"{label}: {rounds} rounds, {1e3 * total / rounds:.2f} ms per round: " +
              ", ".join(f"{name} {1e3 * spent[name] / rounds:.2f}" for name in COMPONENTS))
        if profiler is not None:
            pstats.Stats(profiler).sort_stats("tottime").print_stats(args.profile)
    return 0


if __name__ == "__main__":
    sys.exit(main())
