#!/usr/bin/env python3
"""Reliability benchmark: GACA and CBBA under message loss, sparse graphs and robot faults.

Runs every algorithm on the paper's protocol (``paper_worlds``) once per fault setting and
prints a markdown table: how many runs ended conflict-free and converged, percent
optimality against the exact MILP optimum, rounds to convergence and the graph diameter.
Optima are cached in ``--cache`` (world name -> proven optimum, ``null`` when the oracle
could not prove one), so re-runs only pay for the simulations. Under dropout the survivors
solve a smaller problem: those rows are scored against the optimum of the world with the
dead robot removed from the start. See ``docs/reliability.md``.

    .venv/bin/python scripts/bench_faults.py --per-size 50 --jobs 2
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from gaca_ros.core.generate import PAPER_SIZES, random_world
from gaca_ros.core.metrics import allocation_problems, percent_optimality, quartiles
from gaca_ros.core.simulator import Faults, simulate
from gaca_ros.core.topology import components, diameter, world_adjacency
from gaca_ros.core.world import World, make_world

#: label -> (algorithm, options), as ``gaca experiment`` labels them.
ALGORITHMS: dict[str, tuple[str, dict[str, Any]]] = {
    "gaca": ("gaca", {}),
    "cbba-minsum": ("cbba", {"score": "minsum"}),
    "cbba-discounted": ("cbba", {"score": "discounted"}),
}

#: Radius of the ``range`` row: 97 % of paper worlds are connected at 30 units (side 25-55).
RANGE = 30


@dataclass(frozen=True)
class Scenario:
    """One row of the table: how the run is perturbed, drawn per world from ``rng``."""

    fault: str
    setting: str
    topology: str = "full"
    loss: float = 0.0
    faults: Callable[[np.random.Generator, int], tuple[Faults, int | None]] | None = None


def _dropout(rng: np.random.Generator, n_agents: int) -> tuple[Faults, int | None]:
    """One random robot dies in a random round of 1-10 and never comes back."""
    victim = int(rng.integers(n_agents))
    return Faults(kill={victim: int(rng.integers(1, 11))}), victim


def _restart(rng: np.random.Generator, n_agents: int) -> tuple[Faults, int | None]:
    """As :func:`_dropout`, then a fresh instance starts 5-30 rounds after the kill."""
    faults, victim = _dropout(rng, n_agents)
    kill = faults.kill[victim]
    return Faults(kill=faults.kill, restart={victim: kill + int(rng.integers(5, 31))}), None


def _ring_links(rng: np.random.Generator, n_agents: int, count: int) -> list[tuple[int, int]]:
    picks = rng.choice(n_agents, size=min(count, n_agents), replace=False)
    return [(int(a), int((a + 1) % n_agents)) for a in sorted(picks)]


def _link_cut(rng: np.random.Generator, n_agents: int) -> tuple[Faults, int | None]:
    """One random ring link is down in rounds 2-31: traffic takes the long way round."""
    return Faults(cut=[(a, b, 2, 31) for a, b in _ring_links(rng, n_agents, 1)]), None


def _partition(rng: np.random.Generator, n_agents: int) -> tuple[Faults, int | None]:
    """Two random ring links are down in rounds 2-31: two arcs, each alone, then healed."""
    return Faults(cut=[(a, b, 2, 31) for a, b in _ring_links(rng, n_agents, 2)]), None


SCENARIOS = (
    Scenario("none", "full graph, lossless"),
    Scenario("loss", "10 % per message", loss=0.1),
    Scenario("loss", "30 % per message", loss=0.3),
    Scenario("topology", "line", topology="line"),
    Scenario("topology", "ring", topology="ring"),
    Scenario("topology", "star (hub 0)", topology="star"),
    Scenario("topology", f"range:{RANGE}", topology=f"range:{RANGE}"),
    Scenario("dropout", "1 robot killed in round 1-10", faults=_dropout),
    Scenario("restart", "killed in 1-10, back 5-30 later", faults=_restart),
    Scenario("link cut", "ring, 1 link down rounds 2-31", topology="ring", faults=_link_cut),
    Scenario("partition", "ring, 2 links down rounds 2-31", topology="ring",
             faults=_partition),
)


def paper_world(size: int, index: int, seed: int) -> World:
    """World ``index`` of ``size`` agents, named as ``paper_worlds`` and ablate_gaca.py do."""
    return random_world(size, seed=seed, index=index, name=f"paper-a{size}-{index:04d}")


def without(world: World, victim: int) -> World:
    """The survivors' problem: ``world`` as if robot ``victim`` had never existed."""
    agents = np.delete(world.agents, victim, axis=0)
    return make_world(agents, world.tasks, name=f"{world.name}-without-{victim}",
                      side=world.side)


def draw(scenario_index: int, size: int, index: int, seed: int) -> tuple[Faults, int | None]:
    """The faults of one run (and the robot that stays dead, if any), from its own seed so
    every algorithm meets exactly the same schedule."""
    scenario = SCENARIOS[scenario_index]
    if scenario.faults is None:
        return Faults(), None
    rng = np.random.default_rng([seed, size, index, scenario_index])
    return scenario.faults(rng, size)


def reference_worlds(size: int, index: int, seed: int) -> Iterator[World]:
    """Every world whose optimum some row of this world is scored against."""
    world = paper_world(size, index, seed)
    yield world
    for s, scenario in enumerate(SCENARIOS):
        victim = draw(s, size, index, seed)[1]
        if victim is not None:
            yield without(world, victim)


def _optimum(world: World) -> tuple[str, float | None]:
    from gaca_ros.oracle import solve_optimal

    result = solve_optimal(world, time_limit=120.0)
    return world.name, result.cost if result.optimal else None


def _run(key: tuple[int, int, int]) -> list[dict[str, Any]]:
    """Every scenario and algorithm on one world."""
    size, index, seed = key
    world = paper_world(size, index, seed)
    records = []
    for s, scenario in enumerate(SCENARIOS):
        faults, victim = draw(s, size, index, seed)
        adj = world_adjacency(world, scenario.topology)
        connected = len(components(adj)) == 1
        reference = world.name if victim is None else without(world, victim).name
        for label, (algorithm, options) in ALGORITHMS.items():
            record = {"world": world.name, "agents": size, "scenario": s, "algorithm": label,
                      "connected": connected, "reference": reference,
                      "diameter": diameter(adj) if connected else None}
            if connected:
                result = simulate(world, algorithm, options=options,
                                  topology=scenario.topology, loss=scenario.loss,
                                  seed=index, faults=faults)
                doubled = any("twice" in p for p in allocation_problems(world, result.routes))
                record.update(converged=result.converged, conflict_free=not doubled,
                              cost=result.cost, iterations=result.iterations,
                              reason=result.reason, lost=result.extra.get("lost", []))
            records.append(record)
    return records


def _row(label: str, s: int, records: list[dict[str, Any]], optima: dict[str, float | None],
         ) -> str:
    scenario = SCENARIOS[s]
    mine = [r for r in records if r["algorithm"] == label and r["scenario"] == s]
    ran = [r for r in mine if r["connected"]]
    done = [r for r in ran if r["converged"]]
    pct = [percent_optimality(r["cost"], optima[r["reference"]]) for r in done
           if optima.get(r["reference"]) is not None]
    q1, med, q3 = quartiles(pct)
    iters = [r["iterations"] for r in done]
    iters_cell = f"{np.median(iters):.0f} ({max(iters)})" if iters else "-"
    diameters = [r["diameter"] for r in ran]
    diam_cell = f"{np.median(diameters):.0f}" if diameters else "-"
    return (f"| {label} | {scenario.fault} | {scenario.setting} | {len(ran)} "
            f"| {len(mine) - len(ran)} | {sum(r['conflict_free'] for r in ran)} | {len(done)} "
            f"| {med:.1f} ({q1:.1f}-{q3:.1f}) | {iters_cell} | {diam_cell} |")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--per-size", type=int, default=50, help="worlds per swarm size")
    parser.add_argument("--sizes", type=int, nargs="+", default=list(PAPER_SIZES))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--cache", type=Path, default=Path("results/optima_faults.json"))
    parser.add_argument("--out", type=Path, help="also write every run as a JSON line here")
    args = parser.parse_args()

    optima: dict[str, float | None] = {}
    if args.cache.exists():
        optima = json.loads(args.cache.read_text())
    keys = [(n, k, args.seed) for n in args.sizes for k in range(args.per_size)]
    todo = [w for key in keys for w in reference_worlds(*key) if w.name not in optima]
    started = time.perf_counter()
    with mp.get_context("spawn").Pool(args.jobs) as pool:
        for name, cost in pool.imap_unordered(_optimum, todo, chunksize=4):
            optima[name] = cost
        if todo:
            args.cache.parent.mkdir(parents=True, exist_ok=True)
            args.cache.write_text(json.dumps(optima, indent=0, sort_keys=True))
        oracle_seconds = time.perf_counter() - started
        records = [r for chunk in pool.imap_unordered(_run, keys, chunksize=2) for r in chunk]
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text("".join(json.dumps(r) + "\n" for r in records))
    unproven = sum(optima.get(r["reference"]) is None for r in records)
    print(f"{len(keys)} worlds, {len(SCENARIOS)} scenarios, {len(ALGORITHMS)} algorithms; "
          f"{len(todo)} optima computed in {oracle_seconds:.0f} s, "
          f"{time.perf_counter() - started:.0f} s in all; "
          f"{unproven} runs without a proven optimum", file=sys.stderr)

    print("| algorithm | fault | setting | worlds run | disconnected | conflict-free "
          "| converged | % optimality: median (IQR) | iterations: median (max) "
          "| diameter: median |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for label in ALGORITHMS:
        for s in range(len(SCENARIOS)):
            print(_row(label, s, records, optima))
    failures = [r for r in records if r["connected"] and not r["converged"]]
    for r in sorted(failures, key=lambda r: (r["algorithm"], r["scenario"], r["world"])):
        print(f"not converged: {r['algorithm']} / {SCENARIOS[r['scenario']].fault} "
              f"{SCENARIOS[r['scenario']].setting} / {r['world']}: {r['reason']}",
              file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
