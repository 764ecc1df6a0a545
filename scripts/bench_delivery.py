#!/usr/bin/env python3
"""What each delivery semantics costs and guarantees, in process (docs/delivery.md).

Per fault schedule (none; a single robot that talks but is not heard; a single robot cut
off both ways; a minority cut off both ways; 10 % loss with up to 0.5 s delay; all of these
at once), ``--scenarios`` generated scenarios of ``--robots`` robots run once at least once
and once at most once. Prints, per schedule and semantics: tasks done twice, tasks never
done (an at-most-once task in doubt waits for ever when its robot never comes back), the
median task wait, the makespan and the waiting events by reason. Figures only.

    .venv/bin/python scripts/bench_delivery.py --scenarios 10
"""

from __future__ import annotations

import argparse
import statistics
import sys
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gaca_ros.core.online import OnlineSettings, random_scenario, run_online  # noqa: E402
from gaca_ros.core.online import summarize  # noqa: E402
from gaca_ros.core.online.network import Cut, Network  # noqa: E402


def schedules(robots: int, seed: int) -> dict[str, Network | None]:
    minority = frozenset(range((robots - 1) // 2))
    cuts = {"one-way single": Cut(5.0, 25.0, frozenset({0}), "out"),
            "two-way single": Cut(5.0, 25.0, frozenset({1}), "both"),
            "two-way minority": Cut(10.0, 30.0, minority, "both")}
    out: dict[str, Network | None] = {"none": None}
    out.update({name: Network(cuts=(cut,), seed=seed) for name, cut in cuts.items()})
    out["loss 10% + delay"] = Network(loss=0.1, delay=0.5, calm=40.0, seed=seed)
    out["all at once"] = Network(cuts=tuple(cuts.values()), loss=0.1, delay=0.5, calm=40.0,
                                 seed=seed)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robots", type=int, default=7)
    parser.add_argument("--scenarios", type=int, default=10)
    args = parser.parse_args()
    print(f"{args.scenarios} scenarios of {args.robots} robots (3-4 tasks each, horizon 40 s)")
    print(f"{'faults':<18} {'delivery':<14} {'twice':>5} {'undone':>6} {'wait p50':>8} "
          f"{'makespan':>8}  waiting events")
    for name in schedules(args.robots, 0):
        for delivery in ("at_least_once", "at_most_once"):
            twice = undone = 0
            waits, spans = [], []
            reasons: Counter[str] = Counter()
            for seed in range(args.scenarios):
                scenario = random_scenario(args.robots, seed=seed)
                run = run_online(scenario, settings=OnlineSettings(delivery=delivery),
                                 network=schedules(args.robots, seed)[name])
                figures = summarize(run)
                twice += figures["duplicated"]
                undone += len(figures["lost"])
                waits.append(figures["wait"]["median"] or 0.0)
                spans.append(figures["makespan"] or 0.0)
                reasons.update(e["reason"] for e in run.events if e["event"] == "waiting")
            print(f"{name:<18} {delivery:<14} {twice:>5} {undone:>6} "
                  f"{statistics.median(waits):>8.2f} {statistics.median(spans):>8.2f}  "
                  f"{dict(sorted(reasons.items()))}")


if __name__ == "__main__":
    main()
