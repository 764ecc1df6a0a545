"""One online scenario, the product beside its baselines: what ``gaca online`` writes.

Outside ``gaca_ros.core`` because the hindsight baseline calls the MILP oracle (PuLP). The
product is the chosen algorithm in the online simulator; the baselines, run on the same
scenario in the same call, are the greedy dispatcher, the same algorithm with re-allocation
off, and hindsight (every task known at t = 0 to the robots present at t = 0, solved by the
same allocator and by the MILP oracle).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any, Mapping

from gaca_ros.core.online.robot import OnlineSettings
from gaca_ros.core.online.scenario import Scenario
from gaca_ros.core.online.sim import OnlineRun, hindsight_world, run_online, summarize
from gaca_ros.core.simulator import simulate

#: Files ``gaca online`` writes into its output directory (and may overwrite there).
OUTPUT_FILES = ("events.jsonl", "summary.json", "trajectories.png", "timeline.png")


def hindsight(scenario: Scenario, algorithm: str, *, milp: bool = True,
              time_limit: float = 10.0, solver: str = "cbc",
              options: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The offline reference. ``distance`` is the MILP optimum when proved, else the best
    allocation found (allocator or MILP incumbent), with the MILP's lower bound beside it.
    Joining robots are not in it, so with joins an online run can in principle beat it."""
    world = hindsight_world(scenario)
    run = simulate(world, algorithm, options=dict(options or {}))
    out: dict[str, Any] = {"algorithm": algorithm, "allocator": {
        "distance": None if run.cost is None else round(run.cost, 6),
        "iterations": run.iterations, "converged": run.converged}}
    candidates = [run.cost] if run.cost is not None else []
    proved = None
    if milp:
        from gaca_ros.oracle import solve_optimal

        started = time.perf_counter()
        result = solve_optimal(world, solver=solver, time_limit=time_limit)
        out["milp"] = {"distance": round(result.cost, 6), "optimal": result.optimal,
                       "lower_bound": round(result.lower_bound, 6),
                       "gap": round(result.gap, 9),
                       "seconds": round(time.perf_counter() - started, 3)}
        candidates.append(result.cost)
        proved = result.cost if result.optimal else None
    best = proved if proved is not None else min(candidates, default=None)
    out["distance"] = None if best is None else round(best, 6)
    out["proved"] = proved is not None
    return out


def _ratio(summary: dict[str, Any], reference: float | None) -> float | None:
    if not reference:
        return None
    return round(summary["distance"]["total"] / reference, 6)


def evaluate(scenario: Scenario, algorithm: str, *, settings: OnlineSettings | None = None,
             options: Mapping[str, Any] | None = None, milp: bool = True,
             time_limit: float = 10.0, solver: str = "cbc"
             ) -> tuple[OnlineRun, dict[str, Any]]:
    """Run the product and every baseline; the product's run and the ``summary.json``."""
    settings = settings or OnlineSettings()
    product = run_online(scenario, algorithm, settings=settings, options=options)
    runs = {"greedy": product if algorithm == "greedy"
            else run_online(scenario, "greedy", settings=settings)}
    if algorithm != "greedy":
        off = OnlineSettings(**{**asdict(settings), "reallocate": False})
        runs["no_reallocation"] = run_online(scenario, algorithm, settings=off,
                                             options=options)
    allocator = algorithm if algorithm != "greedy" else "gaca"
    reference = hindsight(scenario, allocator, milp=milp, time_limit=time_limit,
                          solver=solver, options=options)
    summary: dict[str, Any] = {"scenario": scenario.name, "algorithm": algorithm,
                               "settings": asdict(settings), **summarize(product)}
    summary["ratio_to_hindsight"] = _ratio(summary, reference["distance"])
    baselines: dict[str, Any] = {}
    for name, run in runs.items():
        figures = summarize(run)
        figures["ratio_to_hindsight"] = _ratio(figures, reference["distance"])
        baselines[name] = figures
    baselines["hindsight"] = reference
    summary["baselines"] = baselines
    return product, summary


def _rounded(event: dict[str, Any]) -> dict[str, Any]:
    out = dict(event)
    out["time"] = round(event["time"], 6)
    if "cpu" in out:
        out["cpu"] = round(out["cpu"], 6)
    return out


def write_outputs(out_dir: Path, run: OnlineRun, summary: dict[str, Any]) -> list[Path]:
    """events.jsonl, summary.json and both figures; returns the paths written."""
    out_dir.mkdir(parents=True, exist_ok=True)
    events = out_dir / "events.jsonl"
    events.write_text("".join(json.dumps(_rounded(e)) + "\n" for e in run.events),
                      encoding="utf-8")
    summary_path = out_dir / "summary.json"
    summary_path.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    from gaca_ros.viz.online_plots import plot_timeline, plot_trajectories

    return [events, summary_path, plot_trajectories(run, out_dir / "trajectories.png"),
            plot_timeline(run, out_dir / "timeline.png")]
