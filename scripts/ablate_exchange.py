#!/usr/bin/env python3
"""Quality modes beyond the paper on the paper's protocol, against the exact MILP optimum.

Each mode is an allocator (GACA or CBBA min-sum) with or without the decentralized exchange
phase (``core/exchange.py``) and route refinement (``core/refine.py``); a few rows vary one
exchange choice. Prints, per swarm size, percent optimality (median, IQR, 5th percentile),
iterations (median, max, and the median ratio to plain GACA's on the same world) and
seconds per world. Optima are cached in ``--cache``, keyed by world name: the names do not
carry the seed, so use one cache file per seed (``ablate_gaca.py`` shares the seed-0 one).

    .venv/bin/python scripts/ablate_exchange.py --worlds 200 --seed 0 --jobs 2
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from gaca_ros.core import exchange
from gaca_ros.core.generate import PAPER_SIZES
from gaca_ros.core.metrics import percent_optimality
from gaca_ros.core.simulator import simulate

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ablate_gaca import _world, optima  # noqa: E402  (same worlds, same optima)

#: label -> (algorithm, allocator options, refine, exchange module overrides)
MODES: dict[str, tuple[str, dict[str, Any], bool, dict[str, Any]]] = {
    "gaca": ("gaca", {}, False, {}),
    "gaca +refine": ("gaca", {}, True, {}),
    "gaca +exchange": ("gaca", {"exchange": True}, False, {}),
    "gaca +exchange +refine": ("gaca", {"exchange": True}, True, {}),
    "gaca +exchange (4 neighbours)": ("gaca", {"exchange": True}, True,
                                      {"DEFAULT_NEIGHBOURS": 4}),
    "gaca +exchange (16 neighbours)": ("gaca", {"exchange": True}, True,
                                       {"DEFAULT_NEIGHBOURS": 16}),
    "gaca +exchange (segments of 1)": ("gaca", {"exchange": True}, True, {"MAX_SEGMENT": 1}),
    "gaca +exchange (segments of 3)": ("gaca", {"exchange": True}, True, {"MAX_SEGMENT": 3}),
    "gaca +exchange (segments of 8)": ("gaca", {"exchange": True}, True, {"MAX_SEGMENT": 8}),
    "gaca +exchange (any segment)": ("gaca", {"exchange": True}, True, {"MAX_SEGMENT": 10**6}),
    "gaca +exchange (no exact pairs)": ("gaca", {"exchange": True}, True, {"EXACT_PAIR": 0}),
    "gaca +exchange (no triples)": ("gaca", {"exchange": True}, True, {"EXACT_TRIPLE": 0}),
    "gaca +exchange (3 proposals)": ("gaca", {"exchange": True}, True, {"PROPOSALS": 3}),
    "gaca +exchange (inner routes announced)": ("gaca", {"exchange": True}, True,
                                                {"REFINE_START": False}),
    "gaca (agent-aware grouping)": ("gaca", {"grouping": "agents"}, False, {}),
    "gaca (agent-aware grouping) +exchange +refine": ("gaca", {"grouping": "agents",
                                                              "exchange": True}, True, {}),
    "cbba-minsum": ("cbba", {"score": "minsum"}, False, {}),
    "cbba-minsum +exchange +refine": ("cbba", {"score": "minsum", "exchange": True}, True, {}),
}
DEFAULT_MODES = ["gaca", "gaca +refine", "gaca +exchange", "gaca +exchange +refine",
                 "cbba-minsum", "cbba-minsum +exchange +refine"]


def _run(args: tuple[int, int, int, list[str]]) -> list[tuple[str, str, int, float, int, float]]:
    size, index, seed, modes = args
    world = _world(size, index, seed)
    out = []
    for mode in modes:
        algorithm, options, refine, overrides = MODES[mode]
        saved = {name: getattr(exchange, name) for name in overrides}
        for name, value in overrides.items():
            setattr(exchange, name, value)
        try:
            result = simulate(world, algorithm, options=options, refine=refine)
        finally:
            for name, value in saved.items():
                setattr(exchange, name, value)
        cost = result.cost if result.converged else float("nan")
        out.append((world.name, mode, size, cost, result.iterations or 0, result.seconds))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--worlds", type=int, default=50, help="worlds per swarm size")
    parser.add_argument("--sizes", type=int, nargs="+", default=list(PAPER_SIZES))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=mp.cpu_count())
    parser.add_argument("--modes", nargs="+", default=DEFAULT_MODES, choices=MODES)
    parser.add_argument("--cache", type=Path, default=None,
                        help="optima cache (default: results/optima_paper.json for seed 0, "
                             "results/optima_seed<N>.json otherwise)")
    args = parser.parse_args()
    if args.cache is None:
        name = "optima_paper.json" if args.seed == 0 else f"optima_seed{args.seed}.json"
        args.cache = Path("results") / name

    keys = [(n, k, args.seed) for n in args.sizes for k in range(args.worlds)]
    started = time.perf_counter()
    with mp.get_context("spawn").Pool(args.jobs) as pool:
        cache = optima(pool, keys, args.cache)
        rows = [row for chunk in pool.imap_unordered(
            _run, [(*key, args.modes) for key in keys], chunksize=2) for row in chunk]
    print(f"{len(keys)} worlds (seed {args.seed}), {len(args.modes)} modes, "
          f"{time.perf_counter() - started:.0f} s", file=sys.stderr)
    report(rows, cache, args.sizes, args.modes)
    return 0


def report(rows: list[tuple[str, str, int, float, int, float]], cache: dict[str, float | None],
           sizes: list[int], modes: list[str]) -> None:
    base_iters = {r[0]: r[4] for r in rows if r[1] == "gaca"}
    print("| mode | agents | median | IQR | p5 | min | iters med / max | iters / gaca "
          "(med, max) | s/world | dropped |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for mode in modes:
        for n in sizes + ["all"]:
            mine = [r for r in rows if r[1] == mode and (n == "all" or r[2] == n)]
            ok = [r for r in mine if np.isfinite(r[3]) and cache.get(r[0]) is not None]
            pct = np.array([percent_optimality(r[3], cache[r[0]]) for r in ok])
            iters = [r[4] for r in ok]
            ratio = [r[4] / base_iters[r[0]] for r in ok if r[0] in base_iters]
            ratio_cell = f"{np.median(ratio):.2f}, {max(ratio):.2f}" if ratio else "-"
            q1, med, q3 = np.percentile(pct, [25, 50, 75])
            print(f"| {mode} | {n} | {med:.2f} | {q1:.2f}-{q3:.2f} | "
                  f"{np.percentile(pct, 5):.2f} | {pct.min():.2f} | {np.median(iters):.0f} / "
                  f"{max(iters)} | {ratio_cell} | {np.mean([r[5] for r in ok]):.3f} | "
                  f"{len(mine) - len(ok)} |")


if __name__ == "__main__":
    sys.exit(main())
