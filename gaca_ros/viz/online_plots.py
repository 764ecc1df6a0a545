"""Figures of one online run (matplotlib, Agg backend; imported only when a figure is drawn).

``trajectories.png``: the workspace (the scenario's occupancy map under everything, when it
has one), each robot's driven path, tasks coloured by release time, kills and joins marked.
``timeline.png``: a Gantt chart, one row per robot, one bar per task from the moment the
robot set off for it to the moment it was done (same colours), kills, joins and epochs
marked.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
from matplotlib.colors import Normalize  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from gaca_ros.core.online.sim import OnlineRun  # noqa: E402
from gaca_ros.viz.plotting import DPI  # noqa: E402

RELEASE_CMAP = "viridis"


def _release_norm(run: OnlineRun) -> Normalize:
    releases = [t.release for t in run.scenario.tasks] or [0.0]
    return Normalize(vmin=min(releases), vmax=max(max(releases), min(releases) + 1e-9))


def _robot_colour(index: int) -> Any:
    return plt.get_cmap("tab20")(index % 20)


def _events(run: OnlineRun, kind: str) -> list[dict[str, Any]]:
    return [e for e in run.events if e["event"] == kind]


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_trajectories(run: OnlineRun, path: str | Path) -> Path:
    """Robot paths over the map; tasks coloured by release time; kills and joins marked."""
    fig, ax = plt.subplots(figsize=(8.5, 7))
    if run.scenario.map is not None:
        _draw_map(ax, run.scenario.cost_model())
    norm = _release_norm(run)
    order = sorted(run.bodies)
    for k, robot in enumerate(order):
        body = run.bodies[robot]
        xs = [p[1] for p in body.path]
        ys = [p[2] for p in body.path]
        ax.plot(xs, ys, "-", color=_robot_colour(k), lw=1.6, alpha=0.85,
                label=f"robot {robot} ({body.distance:.0f})")
        ax.plot(xs[0], ys[0], "s", color=_robot_colour(k), ms=7, mec="black", mew=0.6)
    tasks = run.scenario.tasks
    points = ax.scatter([t.position[0] for t in tasks], [t.position[1] for t in tasks],
                        c=[t.release for t in tasks], cmap=RELEASE_CMAP, norm=norm, s=38,
                        edgecolors="black", linewidths=0.5, zorder=3)
    fig.colorbar(points, ax=ax, label="task release time (s)", shrink=0.8)
    for event in _events(run, "killed"):
        x, y = _position_at(run, event["robot"], event["time"])
        ax.plot(x, y, "X", color="red", ms=13, mec="black", zorder=4)
        ax.annotate(f"killed {event['time']:.0f}s", (x, y), textcoords="offset points",
                    xytext=(6, 6), fontsize=8, color="red")
    for event in _events(run, "robot_joined"):
        x, y = event["position"]
        ax.plot(x, y, "*", color="gold", ms=17, mec="black", zorder=4)
        ax.annotate(f"joined {event['time']:.0f}s", (x, y), textcoords="offset points",
                    xytext=(6, -12), fontsize=8)
    handles, labels = ax.get_legend_handles_labels()
    handles += [Line2D([], [], marker="s", ls="", color="grey", mec="black", label="start"),
                Line2D([], [], marker="o", ls="", color="grey", mec="black", label="task"),
                Line2D([], [], marker="X", ls="", color="red", mec="black", ms=10,
                       label="kill"),
                Line2D([], [], marker="*", ls="", color="gold", mec="black", ms=12,
                       label="join")]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.25, 1.0), fontsize=8,
              ncol=1 if len(order) <= 12 else 2, title="robot (distance)")
    total = sum(b.distance for b in run.bodies.values())
    ax.set_title(f"{run.scenario.name}: {run.label}, total distance {total:.1f}")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    if run.scenario.map is None:
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    return _save(fig, Path(path))


def _draw_map(ax: Any, model: Any) -> None:
    """The grid as the robots see it (inflation shaded), at its place in world metres."""
    from gaca_ros.core.maps import map_extent, map_rgb

    extent = map_extent(model.grid)
    ax.imshow(map_rgb(model), extent=extent, origin="upper", interpolation="nearest",
              zorder=0)
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal")


def _position_at(run: OnlineRun, robot: int, when: float) -> tuple[float, float]:
    path = run.bodies[robot].path
    before = [p for p in path if p[0] <= when + 1e-9]
    point = before[-1] if before else path[0]
    return point[1], point[2]


def plot_timeline(run: OnlineRun, path: str | Path) -> Path:
    """Gantt chart: which task each robot worked on when; kills, joins and epochs marked."""
    order = sorted(run.bodies)
    row = {robot: k for k, robot in enumerate(order)}
    norm = _release_norm(run)
    cmap = plt.get_cmap(RELEASE_CMAP)
    release = {t.id: t.release for t in run.scenario.tasks}
    fig, ax = plt.subplots(figsize=(11, 1.2 + 0.38 * len(order)))
    since: dict[int, tuple[str, float]] = {}
    end = run.end_time
    killed = {e["robot"]: e["time"] for e in _events(run, "killed")}
    for event in run.events:
        kind = event["event"]
        if kind == "started":
            since[event["robot"]] = (event["task"], event["time"])
        elif kind == "done" and event["robot"] in since:
            task, start = since.pop(event["robot"])
            ax.barh(row[event["robot"]], event["time"] - start, left=start, height=0.7,
                    color=cmap(norm(release[task])), edgecolor="black", linewidth=0.4)
            if event["time"] - start > 0.04 * end:
                ax.text((start + event["time"]) / 2, row[event["robot"]], task,
                        ha="center", va="center", fontsize=6, color="white")
    for robot, (_task, start) in since.items():  # abandoned: the robot died on the way
        stop = killed.get(robot, end)
        ax.barh(row[robot], stop - start, left=start, height=0.7, color="lightgrey",
                hatch="//", edgecolor="grey", linewidth=0.4)
    for robot, when in killed.items():
        ax.plot(when, row[robot], "X", color="red", ms=12, mec="black", zorder=4)
    for event in _events(run, "robot_joined"):
        ax.plot(event["time"], row[event["robot"]], "*", color="gold", ms=15, mec="black",
                zorder=4)
    for event in _events(run, "robot_lost"):
        ax.axvline(event["time"], color="red", ls=":", lw=1)
    epochs = [e["time"] for e in _events(run, "epoch")]
    ax.plot(epochs, [-0.85] * len(epochs), "|", color="black", ms=8)
    ax.set_yticks(range(len(order)), [f"robot {r}" for r in order], fontsize=8)
    ax.set_ylim(-1.2, len(order) - 0.4)
    ax.invert_yaxis()
    ax.set_xlabel("time (s)")
    ax.set_xlim(0, end * 1.01 + 1e-9)
    ax.grid(axis="x", alpha=0.3)
    sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
    fig.colorbar(sm, ax=ax, label="task release time (s)", pad=0.01)
    ax.legend(handles=[
        Line2D([], [], marker="X", ls="", color="red", mec="black", ms=9, label="killed"),
        Line2D([], [], color="red", ls=":", label="loss detected"),
        Line2D([], [], marker="*", ls="", color="gold", mec="black", ms=11, label="joined"),
        Line2D([], [], marker="|", ls="", color="black", ms=9, label="epoch took effect"),
        Line2D([], [], lw=6, color="lightgrey", label="abandoned (robot lost)")],
        loc="upper left", bbox_to_anchor=(0.0, -0.6 / (0.38 * len(order) + 0.3)), ncol=5,
        fontsize=8, frameon=False)
    ax.set_title(f"{run.scenario.name}: {run.label}, bar = driving to a task until done")
    return _save(fig, Path(path))
