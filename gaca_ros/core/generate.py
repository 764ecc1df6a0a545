"""World generators following the paper's evaluation protocol (Section 5.1).

Every world is drawn from its own seed derived from ``(seed, n_agents, n_tasks, k)``, so a
world's content does not depend on which other worlds were drawn with it: the 17th world of
a 1000-world run is the same world in a 20-world run.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Iterator

import numpy as np

from gaca_ros.core.world import OBJECTIVES, World, make_world, world_from_dict

#: The paper's square workspace side is uniform in this range (units).
SIDE_RANGE = (25.0, 55.0)
#: The paper's swarm sizes (Figs. 2-3).
PAPER_SIZES = (5, 10, 15, 20)
#: The variety grid of Figs. 4-5: every agent count x every task count.
VARIETY_AGENTS = range(5, 21)
VARIETY_TASKS = range(10, 51)
#: Fleet sizes of the heterogeneous protocol (issue 19's targets).
HETERO_SIZES = (3, 5, 8)
#: Generated world sources by name (``gaca experiment --protocol``, the coordinator).
PROTOCOLS = ("paper", "variety", "hetero")

_PAPER_NAME = re.compile(r"paper-a(\d+)-(\d+)")
_VARIETY_NAME = re.compile(r"variety-a(\d+)-t(\d+)-(\d+)")
_HETERO_NAME = re.compile(r"hetero-(distance|time|makespan)-a(\d+)-(\d+)")
#: Stream key of the heterogeneous fields, apart from the positions' (which are the paper's).
_HETERO_KEY = 19
#: Stream key of worlds placed on a map.
_MAP_KEY = 20


def _rng(seed: int, *key: int) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, *key])))


def random_world(
    n_agents: int,
    n_tasks: int | None = None,
    *,
    seed: int = 0,
    index: int = 0,
    name: str | None = None,
) -> World:
    """One world with the paper's protocol.

    The side is uniform in 25-55; agents and tasks are uniform in the square; when
    ``n_tasks`` is None it is drawn uniformly from ``[2 * n_agents, 4 * n_agents]``.
    """
    if n_agents < 1:
        raise ValueError("n_agents must be at least 1")
    if n_tasks is not None and n_tasks < 0:
        raise ValueError("n_tasks must be non-negative")
    if seed < 0 or index < 0:
        raise ValueError("seed and index must be non-negative")
    drawn = n_tasks is None
    rng = _rng(seed, n_agents, int(drawn), n_tasks or 0, index)
    side = float(rng.uniform(*SIDE_RANGE))
    if n_tasks is None:
        n_tasks = int(rng.integers(2 * n_agents, 4 * n_agents + 1))
    agents = rng.uniform(0.0, side, size=(n_agents, 2))
    tasks = rng.uniform(0.0, side, size=(n_tasks, 2))
    if name is None:
        name = f"a{n_agents}-t{n_tasks}-s{seed}-{index}"
    return make_world(agents, tasks, name=name, side=round(side, 6))


def paper_worlds(
    per_size: int, *, sizes: tuple[int, ...] = PAPER_SIZES, seed: int = 0
) -> Iterator[World]:
    """``per_size`` worlds for each swarm size (the paper used 1000 per size)."""
    for n_agents in sizes:
        for k in range(per_size):
            world = random_world(n_agents, seed=seed, index=k)
            yield _renamed(world, f"paper-a{n_agents}-{k:04d}")


def variety_worlds(per_cell: int = 5, *, seed: int = 0) -> Iterator[World]:
    """The variety grid: agents 5-20 x tasks 10-50 x ``per_cell`` worlds (3,280 at 5)."""
    for n_agents in VARIETY_AGENTS:
        for n_tasks in VARIETY_TASKS:
            for k in range(per_cell):
                world = random_world(n_agents, n_tasks, seed=seed, index=k)
                yield _renamed(world, f"variety-a{n_agents}-t{n_tasks}-{k}")


def hetero_world(n_agents: int, objective: str, *, seed: int = 0, index: int = 0,
                 name: str | None = None) -> World:
    """One heterogeneous world (docs/heterogeneous.md, "Generated worlds").

    Positions, side and task count are the paper protocol's world of the same
    ``(n_agents, seed, index)``; the fleet and task fields come from a stream of their own,
    so the three objectives' worlds of one index are the same fleet and tasks. Robots: speed
    uniform in 0.5-1.5, ``lift`` with probability 0.5 and ``cold`` 0.3 (each held by at
    least one robot), capacity unlimited or, with probability 0.5, uniform in
    ``ceil(T / N) .. ceil(T / N) + 2``. Tasks: ``lift`` required with probability 0.2,
    ``cold`` 0.1; duration uniform in 0-5; with probability 0.3 a window opening uniform in
    0-60 and lasting uniform 20-80; priority uniform in 1-3.
    """
    base = random_world(n_agents, seed=seed, index=index)
    rng = _rng(seed, _HETERO_KEY, n_agents, index)
    n_t = base.n_tasks
    has = {"lift": rng.random(n_agents) < 0.5, "cold": rng.random(n_agents) < 0.3}
    for flags in has.values():
        if not flags.any():
            flags[rng.integers(n_agents)] = True
    speed = rng.uniform(0.5, 1.5, n_agents)
    share = -(-n_t // n_agents)
    capacity = [None if rng.random() < 0.5 else int(rng.integers(share, share + 3))
                for _ in range(n_agents)]
    agents = [{"position": p, "speed": round(float(v), 3),
               "capabilities": [c for c in ("lift", "cold") if has[c][i]],
               "capacity": capacity[i]}
              for i, (p, v) in enumerate(zip(base.agents.tolist(), speed))]
    needs = {"lift": rng.random(n_t) < 0.2, "cold": rng.random(n_t) < 0.1}
    duration = rng.uniform(0.0, 5.0, n_t)
    windowed = rng.random(n_t) < 0.3
    opens = rng.uniform(0.0, 60.0, n_t)
    lasts = rng.uniform(20.0, 80.0, n_t)
    priority = rng.integers(1, 4, n_t)
    tasks = [{"position": p, "requires": [c for c in ("lift", "cold") if needs[c][j]],
              "duration": round(float(duration[j]), 3),
              "window": ([round(float(opens[j]), 3), round(float(opens[j] + lasts[j]), 3)]
                         if windowed[j] else [0, None]),
              "priority": int(priority[j])}
             for j, p in enumerate(base.tasks.tolist())]
    return world_from_dict({"name": name or f"hetero-{objective}-a{n_agents}-{index}",
                            "objective": objective, "agents": agents, "tasks": tasks,
                            "side": base.side})


def hetero_worlds(per_size: int, *, sizes: tuple[int, ...] = HETERO_SIZES,
                  objectives: tuple[str, ...] = OBJECTIVES, seed: int = 0) -> Iterator[World]:
    """``per_size`` heterogeneous worlds per fleet size and objective."""
    for n_agents in sizes:
        for objective in objectives:
            for k in range(per_size):
                yield hetero_world(n_agents, objective, seed=seed, index=k,
                                   name=f"hetero-{objective}-a{n_agents}-{k:04d}")


def map_world(map_file: str | Path, n_agents: int, n_tasks: int | None = None, *,
              inflation_radius: float = 0.0, seed: int = 0, index: int = 0,
              name: str | None = None) -> World:
    """One world placed on a map: robots and tasks in distinct free cells of its largest
    connected free region (``GridCosts.free_points``), so every task is reachable; tasks
    uniform in ``[2 * n_agents, 4 * n_agents]`` when ``n_tasks`` is None, as the paper's.
    The world carries the map (its costs are map distances)."""
    from gaca_ros.core.maps import map_cost_model

    if n_agents < 1 or (n_tasks is not None and n_tasks < 0) or seed < 0 or index < 0:
        raise ValueError("n_agents must be at least 1; n_tasks, seed and index at least 0")
    rng = _rng(seed, n_agents, int(n_tasks is None), n_tasks or 0, index, _MAP_KEY)
    if n_tasks is None:
        n_tasks = int(rng.integers(2 * n_agents, 4 * n_agents + 1))
    path = Path(map_file).resolve()
    model = map_cost_model(path, inflation_radius)
    points = model.free_points(n_agents + n_tasks, int(rng.integers(2**31)))
    label = name or f"map-{path.stem}-a{n_agents}-t{n_tasks}-s{seed}-{index}"
    data = {"name": label, "agents": points[:n_agents].tolist(),
            "tasks": points[n_agents:].tolist(), "map": str(path)}
    if inflation_radius:
        data["inflation_radius"] = inflation_radius
    return world_from_dict(data)


def protocol_worlds(protocol: str, *, per_size: int = 20, per_cell: int = 5,
                    sizes: tuple[int, ...] | None = None, seed: int = 0) -> list[World]:
    """The worlds of a protocol: ``paper`` (``per_size`` worlds per swarm size in ``sizes``),
    ``variety`` (the grid, ``per_cell`` worlds per cell) or ``hetero`` (``per_size`` per
    fleet size and objective)."""
    if protocol == "paper":
        return list(paper_worlds(per_size, sizes=sizes or PAPER_SIZES, seed=seed))
    if protocol == "variety":
        return list(variety_worlds(per_cell, seed=seed))
    if protocol == "hetero":
        return list(hetero_worlds(per_size, sizes=sizes or HETERO_SIZES, seed=seed))
    raise ValueError(f"unknown protocol '{protocol}'; choose from {', '.join(PROTOCOLS)}")


def regenerate_world(name: str, seed: int = 0) -> World | None:
    """Rebuild a protocol world from its name, else ``None``.

    Results files hold routes, not coordinates; this lets the plots draw a world again.
    Callers should check the result against a recorded cost, since ``seed`` is not stored.
    """
    if match := _PAPER_NAME.fullmatch(name):
        agents, index = map(int, match.groups())
        return random_world(agents, seed=seed, index=index, name=name)
    if match := _VARIETY_NAME.fullmatch(name):
        agents, tasks, index = map(int, match.groups())
        return random_world(agents, tasks, seed=seed, index=index, name=name)
    if match := _HETERO_NAME.fullmatch(name):
        return hetero_world(int(match[2]), match[1], seed=seed, index=int(match[3]),
                            name=name)
    return None


def _renamed(world: World, name: str) -> World:
    return make_world(world.agents, world.tasks, name=name, side=world.side)
