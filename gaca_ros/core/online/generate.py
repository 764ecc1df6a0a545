"""Scenario generator: the paper's robots and workspace, tasks that arrive over time.

Side uniform in 25-55 and robots uniform in the square as in ``core.generate``; tasks per
robot uniform in ``tasks_per_robot`` (default 3-4), a share of them released at 0 and the rest
as a Poisson stream over ``horizon`` (the arrival times of a Poisson process conditioned on
its count are sorted uniform draws, so the count is exact). Optional kills (a robot present
at that time) and joins (a new robot at a uniform pose) at uniform times in the middle of
the horizon. Each scenario draws from its own seed ``(seed, n_robots, index)``, so the 17th
scenario of a 50-scenario set is the same in a 20-scenario set. :func:`hetero_scenario`
adds a heterogeneous fleet's fields to one, from a stream of their own.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from gaca_ros.core.generate import SIDE_RANGE
from gaca_ros.core.online.scenario import NO_WINDOW, Join, Kill, Profile, Scenario, Task
from gaca_ros.core.world import OBJECTIVES

#: Default length of the release stream (simulated seconds at speed 1, about one side).
DEFAULT_HORIZON = 40.0


def random_scenario(
    n_robots: int,
    *,
    seed: int = 0,
    index: int = 0,
    tasks_per_robot: tuple[int, int] = (3, 4),
    first_share: float = 0.5,
    horizon: float = DEFAULT_HORIZON,
    kills: int = 0,
    joins: int = 0,
    speed: float = 1.0,
    name: str | None = None,
) -> Scenario:
    """One scenario; see the module docstring for the protocol."""
    if n_robots < 1:
        raise ValueError("n_robots must be at least 1")
    low, high = tasks_per_robot
    if not 0 <= low <= high:
        raise ValueError("tasks_per_robot must be a (low, high) pair with 0 <= low <= high")
    if not 0.0 <= first_share <= 1.0:
        raise ValueError("first_share must be in [0, 1]")
    if not horizon > 0.0 or not speed > 0.0:
        raise ValueError("horizon and speed must be positive")
    if joins < 0 or not 0 <= kills < n_robots:
        raise ValueError("joins must be non-negative and kills in 0..n_robots-1 (one of "
                         "the first robots stays)")
    if seed < 0 or index < 0:
        raise ValueError("seed and index must be non-negative")
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, n_robots, index])))
    side = float(rng.uniform(*SIDE_RANGE))
    n_tasks = int(rng.integers(low * n_robots, high * n_robots + 1))
    starts = rng.uniform(0.0, side, size=(n_robots, 2))
    positions = rng.uniform(0.0, side, size=(n_tasks, 2))
    n_first = int(round(first_share * n_tasks))
    releases = np.concatenate([np.zeros(n_first),
                               np.sort(rng.uniform(0.0, horizon, n_tasks - n_first))])
    tasks = tuple(Task(f"t{j}", (float(x), float(y)), round(float(r), 6))
                  for j, ((x, y), r) in enumerate(zip(positions.tolist(), releases)))
    robots = tuple((i, (float(x), float(y))) for i, (x, y) in enumerate(starts.tolist()))
    join_events = tuple(
        Join(round(float(rng.uniform(0.4, 0.8) * horizon), 6), n_robots + k,
             tuple(float(v) for v in rng.uniform(0.0, side, 2)))  # type: ignore[arg-type]
        for k in range(joins))
    victims = rng.permutation(n_robots)[:kills]
    kill_events = tuple(Kill(round(float(rng.uniform(0.2, 0.6) * horizon), 6), int(v))
                        for v in victims)
    if name is None:
        name = f"online-a{n_robots}-s{seed}-{index:04d}"
    return Scenario(name, speed, robots, tasks, kill_events, join_events, round(side, 6))


#: Stream key of the heterogeneous fields (the positions and releases are the paper's).
_HETERO_KEY = 19
#: Capabilities of generated fleets: (name, share of robots holding it, share of tasks
#: requiring it).
CAPABILITIES = (("lift", 0.5, 0.2), ("cold", 0.3, 0.1))


def hetero_scenario(n_robots: int, *, seed: int = 0, index: int = 0,
                    objective: str | None = None, **options: object) -> Scenario:
    """:func:`random_scenario` (``options`` as there) with a heterogeneous fleet's fields.

    Robots (joining ones too): speed uniform in 0.5-1.5; ``lift`` with probability 0.5 and
    ``cold`` 0.3, each held by at least one initial robot; capacity (tasks held at once)
    unlimited with probability 0.5, else uniform in 2-4. Tasks: ``lift`` required with
    probability 0.2, ``cold`` 0.1; duration uniform in 0-5 s; with probability 0.3 a window
    opening uniform in 0-30 s after the release and lasting uniform 60-120 s; priority
    uniform in 1-3. ``objective`` defaults to distance, time, makespan by ``index`` mod 3.
    Named ``hetero-<objective>-a<N>-s<seed>-<index>``.
    """
    if objective is None:
        objective = OBJECTIVES[index % len(OBJECTIVES)]
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {', '.join(OBJECTIVES)}")
    base = random_scenario(n_robots, seed=seed, index=index, **options)  # type: ignore[arg-type]
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(
        [seed, _HETERO_KEY, n_robots, index])))
    ids = [r for r, _ in base.robots] + [j.robot for j in base.joins]
    holds = {name: rng.random(len(ids)) < share for name, share, _ in CAPABILITIES}
    for flags in holds.values():
        if not flags[:n_robots].any():
            flags[rng.integers(n_robots)] = True
    speed = rng.uniform(0.5, 1.5, len(ids))
    capacity = [None if rng.random() < 0.5 else int(rng.integers(2, 5)) for _ in ids]
    profiles = {rid: Profile(round(float(speed[k]), 3),
                             frozenset(c for c, _, _ in CAPABILITIES if holds[c][k]),
                             capacity[k]) for k, rid in enumerate(ids)}
    n_t = len(base.tasks)
    needs = {name: rng.random(n_t) < share for name, _, share in CAPABILITIES}
    duration = rng.uniform(0.0, 5.0, n_t)
    windowed = rng.random(n_t) < 0.3
    opens = rng.uniform(0.0, 30.0, n_t)
    lasts = rng.uniform(60.0, 120.0, n_t)
    priority = rng.integers(1, 4, n_t)
    tasks = tuple(replace(
        task, requires=frozenset(c for c, _, _ in CAPABILITIES if needs[c][j]),
        duration=round(float(duration[j]), 3), priority=float(priority[j]),
        window=((round(task.release + float(opens[j]), 6),
                 round(task.release + float(opens[j] + lasts[j]), 6))
                if windowed[j] else NO_WINDOW))
        for j, task in enumerate(base.tasks))
    name = f"hetero-{objective}-a{n_robots}-s{seed}-{index:04d}"
    return replace(base, name=name, tasks=tasks, objective=objective,
                   profiles={r: p for r, p in profiles.items() if p != Profile(base.speed)})
