"""The paper's figures from experiment records (matplotlib, Agg backend: no display needed).

Fig. 1: one world's allocation (GACA's groups and routes beside the MILP optimum);
Figs. 2-3: percent optimality and iterations per swarm size, one box per algorithm;
Figs. 4-5: heatmaps of mean optimality and mean iterations over the variety grid. Each
function takes records (or a world and routes) and a path, and draws nothing it has no
data for, returning ``None`` instead, so partial results still give the figures they can.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Callable, Mapping, Sequence

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from gaca_ros.core.generate import regenerate_world  # noqa: E402
from gaca_ros.core.gaca.grouping import group_tasks  # noqa: E402
from gaca_ros.core.world import World  # noqa: E402
from gaca_ros.lab.records import Record  # noqa: E402
from gaca_ros.lab.report import (dataset_of, group_by, is_gaca, iteration_values,  # noqa: E402
                                 label_rank, labels_of, optimality_values,
                                 swarm_size_records, variety_cells)
from gaca_ros.service import ORACLE_LABEL  # noqa: E402

#: Fixed colours so an algorithm looks the same in every figure.
LABEL_COLOURS = {"gaca": "#2ca02c", "gaca+refine": "#17becf", "cbba-minsum": "#ff7f0e",
                 "cbba-discounted": "#d62728", "cbba-minsum+refine": "#bcbd22",
                 "cbba-discounted+refine": "#8c564b", ORACLE_LABEL: "#7f7f7f"}
DPI = 150
#: The world size of the paper's Fig. 1 ("10 robots and 25 tasks").
EXAMPLE_SIZE = (10, 25)


def colour(label: str) -> str:
    """The label's fixed colour, or a stable one from the default cycle for new labels."""
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    return LABEL_COLOURS.get(label, cycle[sum(map(ord, label)) % len(cycle)])


def _save(fig: plt.Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return path


def _grouped_boxes(ax: Axes, data: Mapping[str, Mapping[int, Sequence[float]]]) -> None:
    """Box plots side by side: one cluster per swarm size, one coloured box per label."""
    labels = list(data)
    sizes = sorted({n for per in data.values() for n in per})
    width = 0.8 / len(labels)
    for k, label in enumerate(labels):
        present = [n for n in sizes if len(data[label].get(n, ())) > 0]
        positions = [sizes.index(n) + (k - (len(labels) - 1) / 2) * width for n in present]
        ax.boxplot([data[label][n] for n in present], positions=positions,
                   widths=width * 0.85, patch_artist=True,
                   boxprops={"facecolor": colour(label), "alpha": 0.75},
                   medianprops={"color": "black"},
                   flierprops={"marker": ".", "markersize": 3, "alpha": 0.5})
    ax.set_xticks(range(len(sizes)), [str(n) for n in sizes])
    ax.set_xlim(-0.6, len(sizes) - 0.4)
    ax.set_xlabel("robots (swarm size)")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(handles=[Patch(facecolor=colour(x), alpha=0.75, label=x) for x in labels],
              loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9, frameon=False)


def _per_size(records: Sequence[Record],
              values: Callable[[Sequence[Record]], Sequence[float]]
              ) -> dict[str, dict[int, list]]:
    """label -> swarm size -> values, for every non-oracle label with at least one value."""
    groups = group_by(records, lambda r: (r.algorithm, r.agents))
    data: dict[str, dict[int, list]] = {}
    for label in labels_of(records, oracle=False):
        per = {n: list(values(rs)) for (lab, n), rs in sorted(groups.items()) if lab == label}
        if any(per.values()):
            data[label] = per
    return data


def _worlds_note(records: Sequence[Record], key: Callable[[Record], tuple], unit: str) -> str:
    """How many worlds each box or cell summarises, e.g. ``20 worlds per size``."""
    counts = [len({r.world for r in rs}) for rs in group_by(records, key).values()]
    low, high = min(counts), max(counts)
    return f"{low if low == high else f'{low}-{high}'} world{'s' * (high > 1)} per {unit}"


def _size_note(records: Sequence[Record]) -> str:
    return _worlds_note(records, lambda r: (r.agents,), "size")


def plot_optimality(records: Sequence[Record], path: str | Path) -> Path | None:
    """Fig. 2: percent optimality per swarm size (proven optima only), GACA vs CBBA."""
    chosen = swarm_size_records(records)
    data = _per_size(chosen, optimality_values)
    if not data:
        return None
    fig, ax = plt.subplots(figsize=(9, 5))
    ax.axhline(100.0, color="grey", linewidth=0.8, linestyle="--")
    _grouped_boxes(ax, data)
    ax.set_ylabel("percent optimality (100 x MILP optimum / cost)")
    ax.set_title(f"Solution quality against the MILP optimum ({_size_note(chosen)})")
    return _save(fig, path)


def plot_iterations(records: Sequence[Record], path: str | Path) -> Path | None:
    """Fig. 3: communication rounds until convergence per swarm size (converged runs)."""
    chosen = swarm_size_records(records)
    data = _per_size(chosen, iteration_values)
    if not data:
        return None
    fig, ax = plt.subplots(figsize=(9, 5))
    _grouped_boxes(ax, data)
    ax.set_ylabel("iterations (communication rounds until convergence)")
    ax.yaxis.set_major_locator(MaxNLocator(nbins="auto", steps=[1, 2, 2.5, 5, 10], integer=True))
    ax.set_title(f"Convergence speed ({_size_note(chosen)})")
    return _save(fig, path)


#: metric -> (index in variety_cells' value pair, colour map, colour-bar label, title).
HEATMAPS = {
    "optimality": (0, "RdYlGn", "mean percent optimality", "Mean percent optimality"),
    "iterations": (1, "YlOrRd", "mean iterations", "Mean convergence iterations"),
}


def plot_heatmap(records: Sequence[Record], label: str, metric: str,
                 path: str | Path) -> Path | None:
    """Figs. 4-5: a variety-grid heatmap of one label; rows are agents (5 at the top, as in
    the paper, so few-agent/many-task cells sit top right), columns are tasks."""
    index, cmap, bar_label, title = HEATMAPS[metric]
    cells = variety_cells(records, label)
    values = {key: v[index] for key, v in cells.items() if math.isfinite(v[index])}
    if not values:
        return None
    agents = list(range(min(a for a, _ in cells), max(a for a, _ in cells) + 1))
    tasks = list(range(min(t for _, t in cells), max(t for _, t in cells) + 1))
    grid = np.full((len(agents), len(tasks)), np.nan)
    for (a, t), value in values.items():
        grid[agents.index(a), tasks.index(t)] = value
    fig, ax = plt.subplots(figsize=(max(6.0, 0.28 * len(tasks) + 2), 0.32 * len(agents) + 2))
    image = ax.imshow(grid, cmap=cmap, aspect="auto", interpolation="nearest",
                      extent=(tasks[0] - 0.5, tasks[-1] + 0.5, agents[-1] + 0.5,
                              agents[0] - 0.5))
    fig.colorbar(image, ax=ax, label=bar_label, pad=0.01)
    ax.set_xlabel("tasks")
    ax.set_ylabel("robots")
    ax.set_xticks(tasks[::5] if len(tasks) > 10 else tasks)
    ax.set_yticks(agents)
    ours = [r for r in records if r.algorithm == label and dataset_of(r.world) == "variety"]
    note = _worlds_note(ours, lambda r: (r.agents, r.tasks), "cell")
    worst = min(values.values()) if metric == "optimality" else max(values.values())
    ax.set_title(f"{title}, {label}, variety grid ({len(values)} cells, {note}; "
                 f"{'min' if metric == 'optimality' else 'max'} {worst:.1f})")
    return _save(fig, path)


def _draw_world(ax: Axes, world: World, routes: Sequence[Sequence[int]],
                groups: Sequence[Sequence[int]] | None, title: str) -> None:
    """Agents (squares), tasks (dots), groups (thick grey paths), routes (one colour each)."""
    cmap = plt.get_cmap("tab20")
    if groups:
        for k, group in enumerate(groups):
            pts = world.tasks[list(group)]
            ax.plot(pts[:, 0], pts[:, 1], color="0.8", linewidth=7, solid_capstyle="round",
                    zorder=1, label="GACA task group" if k == 0 else None)
    for agent, route in enumerate(routes):
        tint = cmap(agent % 20)
        path = np.vstack([world.agents[agent], world.tasks[list(route)]]) if route else None
        if path is not None:
            ax.plot(path[:, 0], path[:, 1], color=tint, linewidth=1.6, zorder=2)
        ax.scatter(world.agents[agent, 0], world.agents[agent, 1], marker="s", s=70, color=tint,
                   edgecolor="black", zorder=4, label="robot start" if agent == 0 else None)
    ax.scatter(world.tasks[:, 0], world.tasks[:, 1], s=22, color="black", zorder=3,
               label="task")
    if world.side is not None:
        ax.set_xlim(-1, world.side + 1)
        ax.set_ylim(-1, world.side + 1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (units)")
    ax.set_ylabel("y (units)")
    ax.set_title(title, fontsize=10)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=3, fontsize=9,
              frameon=False)


def plot_allocation(world: World, panels: Sequence[tuple[str, Sequence[Sequence[int]]]],
                    path: str | Path, groups: Sequence[Sequence[int]] | None = None) -> Path:
    """Fig. 1: one world, one panel per (title, routes); groups are drawn on the first."""
    fig, axes = plt.subplots(1, len(panels), figsize=(6.2 * len(panels), 6.4), squeeze=False)
    for k, (ax, (title, routes)) in enumerate(zip(axes[0], panels)):
        _draw_world(ax, world, routes, groups if k == 0 else None, title)
    fig.suptitle(f"World {world.name}: {world.n_agents} robots, {world.n_tasks} tasks")
    return _save(fig, path)


def task_groups(world: World) -> list[list[int]]:
    """GACA's preprocessing groups of ``world`` (Steps 1-4), drawn under its routes."""
    return group_tasks(world.task_dist)


def example_world(records: Sequence[Record], name: str | None = None) -> str | None:
    """The world Fig. 1 shows: ``name``, else one with an oracle record and at least one
    other, a proven optimum first, nearest in size to the paper's 10 robots and 25 tasks."""
    by_world = group_by(records, lambda r: (r.world,))
    if name is not None:
        return name if (name,) in by_world else None
    candidates = [(w, rs) for (w,), rs in by_world.items()
                  if any(r.algorithm == ORACLE_LABEL for r in rs) and len(rs) > 1]
    if not candidates:
        return None

    def distance(item: tuple[str, list[Record]]) -> tuple:
        world, rs = item
        a, t = rs[0].agents, rs[0].tasks
        proven = any(r.algorithm == ORACLE_LABEL and r.proven for r in rs)
        return (not proven, abs(a - EXAMPLE_SIZE[0]) + abs(t - EXAMPLE_SIZE[1]) / 2.5, world)

    return min(candidates, key=distance)[0]


def _cost_matches(world: World, record: Record) -> bool:
    """True when ``record``'s routes cost what it says on ``world``: the check that a world
    rebuilt from its name (with a guessed seed) is the world that was run."""
    if record.cost is None or world.n_agents != record.agents or \
            world.n_tasks != record.tasks:
        return False
    try:
        cost = world.allocation_cost(record.routes)
    except (ValueError, IndexError):
        return False
    return math.isclose(cost, record.cost, rel_tol=1e-6, abs_tol=1e-6)


def _panel_title(record: Record) -> str:
    cost = "no allocation" if record.cost is None else f"cost {record.cost:.1f}"
    if record.algorithm == ORACLE_LABEL:
        return f"MILP optimum: {cost}" + ("" if record.proven else " (not proven)")
    share = ("" if record.percent_optimality is None
             else f", {record.percent_optimality:.1f}% optimal")
    iters = "" if record.iterations is None else f", {record.iterations} iterations"
    return f"{record.algorithm}: {cost}{share}{iters}"


def plot_example(records: Sequence[Record], path: str | Path, *,
                 worlds: Mapping[str, World] | None = None, world_seed: int = 0,
                 name: str | None = None) -> Path | None:
    """Fig. 1 for :func:`example_world`, the world taken from ``worlds`` or rebuilt from
    its name; ``None`` when the world cannot be found or does not match its records."""
    chosen = example_world(records, name)
    if chosen is None:
        return None
    mine = sorted((r for r in records if r.world == chosen), key=lambda r: label_rank(r.algorithm))
    world = (worlds or {}).get(chosen) or regenerate_world(chosen, world_seed)
    oracle = next((r for r in mine if r.algorithm == ORACLE_LABEL), None)
    if world is None or not all(_cost_matches(world, r) for r in mine if r.cost is not None):
        return None
    shown = next((r for r in mine if is_gaca(r.algorithm)), mine[0])
    panels = [(_panel_title(r), r.routes) for r in (shown, oracle) if r is not None]
    groups = task_groups(world) if is_gaca(shown.algorithm) else None
    return plot_allocation(world, panels, path, groups)


def plot_all(records: Sequence[Record], out_dir: str | Path, *,
             worlds: Mapping[str, World] | None = None, world_seed: int = 0,
             example: str | None = None) -> list[Path]:
    """Every figure the records support, written to ``out_dir``; the paths written."""
    out = Path(out_dir)
    figures = [
        plot_example(records, out / "fig1_allocation.png", worlds=worlds,
                     world_seed=world_seed, name=example),
        plot_optimality(records, out / "fig2_optimality.png"),
        plot_iterations(records, out / "fig3_iterations.png"),
    ]
    for label in labels_of(records, oracle=False):
        for number, metric in ((4, "optimality"), (5, "iterations")):
            figures.append(plot_heatmap(records, label, metric,
                                        out / f"fig{number}_heatmap_{metric}_{label}.png"))
    return [f for f in figures if f is not None]
