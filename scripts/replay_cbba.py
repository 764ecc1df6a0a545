#!/usr/bin/env python3
"""Record CBBA runs and replay them: the proof that a faster CBBA allocates the same.

``record`` runs every case of a grid (team sizes, both scores, topologies, message loss and
delay, seeds) and writes per case the routes, cost, round count and a SHA-256 digest of
every state every agent broadcast in every round; ``check`` runs the cases of such a file
again and lists every case whose routes, cost, rounds or digest differ. A digest match
means the two implementations sent the same bytes round by round, not merely ended alike.
``test/data/cbba_replay.json`` is a small recording the test suite replays.

    .venv/bin/python scripts/replay_cbba.py record --sizes 5 20 50 100x300 --out old.json
    .venv/bin/python scripts/replay_cbba.py check old.json
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import sys
import time
from pathlib import Path
from typing import Any, Sequence

from gaca_ros.core.generate import random_world
from gaca_ros.core.interface import AgentState
from gaca_ros.core.simulator import Faults, simulate

#: (topology, loss, delay) of the recorded channels: lossless full, lossy sparse, late.
CHANNELS = (("full", 0.0, 0.0), ("ring", 0.1, 0.0), ("line", 0.1, 0.0), ("star", 0.1, 0.0),
            ("full", 0.2, 0.3), ("range:20", 0.05, 0.2))
#: Robot 1 killed in round 2 and restarted in round 9, on a ring: agents presumed gone,
#: their tasks released, a late joiner catching up with the round clock.
FAULTS = {"kill": {"1": 2}, "restart": {"1": 9}}


def replay(case: dict[str, Any]) -> dict[str, Any]:
    """Run one case; its routes, rounded cost, rounds and the digest of every state sent."""
    agents, _, tasks = str(case["size"]).partition("x")
    world = random_world(int(agents), int(tasks) if tasks else None, seed=case["seed"],
                         index=case["index"])
    digest = hashlib.sha256()

    def observe(round_: int, _agents: Any, states: Sequence[AgentState]) -> None:
        for state in states:
            digest.update(f"{round_} {state.sender} {state.step} {state.done};".encode())
            digest.update(state.z.tobytes() + state.y.tobytes() + state.s.tobytes())

    faults = Faults(**{kind: {int(a): r for a, r in rounds.items()}
                       for kind, rounds in case.get("faults", {}).items()})
    result = simulate(world, "cbba", options={"score": case["score"]},
                      topology=case["topo"], loss=case["loss"], delay=case["delay"],
                      seed=case["run_seed"], observer=observe, faults=faults)
    return {"routes": result.routes, "iters": result.iterations,
            "cost": None if result.cost is None else round(result.cost, 9),
            "converged": result.converged, "digest": digest.hexdigest()}


def grid(sizes: Sequence[str], seeds: Sequence[int], worlds: int) -> list[dict[str, Any]]:
    """Every (size, world, score, channel) case, and the lossy ring once more with
    :data:`FAULTS`; large teams only on the lossless channel (they are there for scale, the
    small ones for the channel and dropout rules)."""
    cases = []
    for size, seed, index, score, (topo, loss, delay) in itertools.product(
            sizes, seeds, range(worlds), ("minsum", "discounted"), CHANNELS):
        if int(str(size).partition("x")[0]) > 50 and (topo, loss, delay) != CHANNELS[0]:
            continue
        cases.append({"size": size, "seed": seed, "index": index, "score": score,
                      "topo": topo, "loss": loss, "delay": delay, "run_seed": seed + index})
        if (topo, loss, delay) == CHANNELS[1]:
            cases.append({**cases[-1], "faults": FAULTS})
    return cases


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("record", help="run a grid of cases and write what they did")
    rec.add_argument("--sizes", nargs="+", default=["5", "10", "20"],
                     help="robots, or robots x tasks (paper task count when omitted)")
    rec.add_argument("--seeds", nargs="+", type=int, default=[0])
    rec.add_argument("--worlds", type=int, default=2, help="worlds per size and seed")
    rec.add_argument("--out", type=Path, required=True)
    chk = sub.add_parser("check", help="replay a recording and list what differs")
    chk.add_argument("recording", type=Path)
    args = parser.parse_args()

    if args.command == "record":
        cases = grid(args.sizes, args.seeds, args.worlds)
        started = time.perf_counter()
        recorded = [{**case, **replay(case)} for case in cases]
        args.out.write_text(json.dumps({"cases": recorded}) + "\n")
        print(f"{len(recorded)} cases recorded in {time.perf_counter() - started:.1f} s")
        return 0
    cases = json.loads(args.recording.read_text())["cases"]
    started = time.perf_counter()
    differ = 0
    for case in cases:
        got = replay(case)
        wrong = [key for key, value in got.items() if case[key] != value]
        if wrong:
            differ += 1
            print(f"DIFFERS {case['size']} seed {case['seed']} world {case['index']} "
                  f"{case['score']} {case['topo']} loss {case['loss']} delay {case['delay']}"
                  f"{' faults' if 'faults' in case else ''}: "
                  f"{', '.join(wrong)}")
    print(f"{len(cases) - differ}/{len(cases)} cases identical "
          f"({time.perf_counter() - started:.1f} s)")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
