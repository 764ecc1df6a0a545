"""Exact MILP oracle for MT-SR-IA min-sum allocation with open paths (the paper's reference).

Every task is entered exactly once, by an agent start or by another task; every agent and
every task is left at most once, so an idle robot and the last task of a route need no arc.
A solution of those degree constraints is a set of agent paths plus, possibly, task-only
cycles; the default DFJ formulation cuts the cycles it finds and re-solves until none are
left. MTZ ordering variables are the textbook alternative, kept only so the benchmark can
measure how much slower they are.

The pipeline, each step there because it was measured to pay off on the paper's worlds:

More (design notes, measurements): docs/modules.md, ``gaca_ros.oracle.milp``.
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from functools import cache
from typing import Sequence

import numpy as np
import pulp
from pulp.apis.coin_api import COIN_CMD, PULP_CBC_CMD

from gaca_ros.core.insertion import slot_costs
from gaca_ros.core.refine import two_opt
from gaca_ros.core.simulator import RunResult
from gaca_ros.core.world import World
from gaca_ros.oracle.solvers import SOLVERS

FORMULATIONS = ("dfj", "mtz")

#: Relative MIP gap passed to the solvers: zero, so "optimal" means optimal.
GAP_REL = 0.0
#: CBC switches: its integer preprocessing and primal heuristics cost more than they save
#: once the master is pruned and warm-started (measured: 1.25x faster at 20x80).
CBC_OPTIONS = ("preprocess off", "heuristicsOnOff off")
#: Local search accepts a move only if it saves more than this (guards float ping-pong).
_IMPROVE_EPS = 1e-9
#: Arcs are pruned only when their bound beats the incumbent by this relative margin, far
#: above the rounding error of the bound itself.
_PRUNE_RTOL = 1e-9
#: Arc variables made between two looks at the clock while a model is built.
_CHECK_EVERY = 4096
#: Largest model attempted (arc variables): PuLP holds every variable as a Python object,
#: 1.0 kB each with its rows (measured: scripts/bench_oracle_limits.py), so about 1 GB at
#: the peak. The paper's largest worlds (20 x 80) have 8,000 arcs, a 20 x 700 one 503,300,
#: a 3000-task one 9 M: refused at once.
MAX_ARCS = 1_000_000
#: Arc variables PuLP builds per second, three times the fastest measured on a shared
#: 2-core machine (12-32 k/s, scripts/bench_oracle_limits.py): a model that could not be
#: built in the time left even at this rate is not started; the first allocation is the
#: answer, unproven, with its gap.
ARCS_PER_SECOND = 100_000


class OutOfTime(RuntimeError):
    """The oracle cannot answer this world within its limits (the message says why): it
    is answered without an optimum, at once."""


@dataclass
class OracleResult:
    """The oracle's answer for one world.

    ``gap`` is ``(cost - lower_bound) / cost`` (0 when proved optimal or when cost is 0).
    ``cut_rounds`` counts master re-solves caused by DFJ cuts; ``arcs`` is the number of arc
    variables left in the master after pruning.
    """

    name: str
    cost: float
    routes: list[list[int]]
    optimal: bool
    gap: float
    seconds: float
    solver: str
    formulation: str
    cut_rounds: int
    lower_bound: float
    arcs: int

    def as_run(self) -> RunResult:
        """The ``gaca solve`` line; always converged: an oracle result is a valid allocation."""
        return RunResult(self.name, "milp", self.cost, self.routes, iterations=None,
                         converged=True, seconds=self.seconds,
                         extra={"optimal": self.optimal, "gap": self.gap})


@dataclass(frozen=True)
class _Arcs:
    """Candidate arcs ``tail -> head``. Tails index from-nodes: agent ``a`` is ``a``, task
    ``j`` is ``n_agents + j``; heads are task indices."""

    tail: np.ndarray
    head: np.ndarray
    cost: np.ndarray

    def subset(self, keep: np.ndarray) -> _Arcs:
        return _Arcs(self.tail[keep], self.head[keep], self.cost[keep])


@dataclass
class _Model:
    """A PuLP master (or its LP relaxation) over ``arcs``, with the handles needed to read
    row duals, add cuts and load a MIP start."""

    prob: pulp.LpProblem
    arcs: _Arcs
    use: list[pulp.LpVariable]
    order: list[pulp.LpVariable]
    enter: list[pulp.LpConstraint]
    leave: list[pulp.LpConstraint]
    pairs: np.ndarray
    pair_rows: list[pulp.LpConstraint]


@dataclass
class _Outcome:
    """A finished or stopped run, before the cost is recomputed from the routes."""

    routes: list[list[int]]
    optimal: bool
    lower: float
    rounds: int
    arcs: int


@dataclass(frozen=True)
class _Backend:
    """Makes PuLP solver objects for one solver name; files go to a private temp dir."""

    name: str
    threads: int
    tmp_dir: str

    def make(self, *, mip: bool, seconds: float, warm: bool) -> pulp.LpSolver:
        if self.name == "highs":
            # PuLP's HiGHS API cannot take a MIP start; it is in-process, so no files.
            return pulp.HiGHS(mip=mip, msg=False, gapRel=GAP_REL, threads=self.threads,
                              timeLimit=seconds)
        # PuLP's bundled CBC binary, through COIN_CMD: PULP_CBC_CMD warns it is deprecated.
        solver = COIN_CMD(path=PULP_CBC_CMD.pulp_cbc_path, mip=mip, msg=False,
                          gapRel=GAP_REL, threads=self.threads, timeLimit=seconds,
                          warmStart=warm, options=list(CBC_OPTIONS))
        solver.tmpDir = self.tmp_dir
        return solver


@cache
def _swallow_highs_banner() -> None:
    """Make the process's first HiGHS object with stdout (fd 1) pointed at /dev/null.

    HiGHS prints a banner from C++ when the first ``Highs`` object of a process is built,
    before PuLP can set ``output_flag=False``; later objects print nothing.
    """
    import highspy

    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
            highspy.Highs()
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def solve_optimal(
    world: World,
    *,
    solver: str = "cbc",
    time_limit: float = 60.0,
    formulation: str = "dfj",
    threads: int = 1,
) -> OracleResult:
    """Minimum total travel distance allocation of ``world`` (proved, or honestly bounded).

    ``time_limit`` (seconds) covers the whole run, cut loop included: it is checked before
    and passed to every solver call, so a run overshoots it by at most about one model
    write. When it runs out, the best feasible allocation found is returned with
    ``optimal=False`` and its gap. One thread by default: experiments run one worker per
    core. "Optimal" is up to the solvers' absolute tolerances (CBC's cutoff increment is
    1e-5, HiGHS's ``mip_abs_gap`` 1e-6), with relative gap 0.
    """
    _check_options(solver, time_limit, formulation, threads)
    started = time.perf_counter()
    if model_size(world) > MAX_ARCS:
        raise OutOfTime(f"model too large: {world.n_agents} agents x {world.n_tasks} tasks "
                        f"is {model_size(world)} arc variables > {MAX_ARCS}")
    with tempfile.TemporaryDirectory(prefix="gaca-oracle-") as tmp_dir:
        backend = _Backend(solver, threads, tmp_dir)
        _prepare(backend)
        if world.n_tasks == 0:
            outcome = _Outcome([[] for _ in range(world.n_agents)], True, 0.0, 0, 0)
        else:
            outcome = _solve_tasks(world, backend, formulation, started + time_limit)
    cost = world.allocation_cost(outcome.routes)
    if outcome.optimal or cost <= 0.0:
        gap, lower = 0.0, cost
    else:
        lower = min(outcome.lower, cost)
        gap = (cost - lower) / cost
    return OracleResult(world.name, cost, outcome.routes, outcome.optimal, gap,
                        time.perf_counter() - started, solver, formulation, outcome.rounds,
                        lower, outcome.arcs)


def model_size(world: World) -> int:
    """Arc variables of the full model: agent -> task and task -> other task."""
    return (world.n_agents + world.n_tasks) * world.n_tasks - world.n_tasks


def _check_options(solver: str, time_limit: float, formulation: str, threads: int) -> None:
    if solver not in SOLVERS:
        raise ValueError(f"unknown solver {solver!r}; choose one of {', '.join(SOLVERS)}")
    if formulation not in FORMULATIONS:
        raise ValueError(
            f"unknown formulation {formulation!r}; choose one of {', '.join(FORMULATIONS)}")
    if isinstance(time_limit, bool) or not isinstance(time_limit, (int, float)) \
            or not math.isfinite(time_limit) or time_limit <= 0:
        raise ValueError("time_limit must be a positive number of seconds")
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ValueError("threads must be a positive integer")


def _prepare(backend: _Backend) -> None:
    """Fail early and clearly if the solver is missing; keep HiGHS's banner off stdout."""
    if not backend.make(mip=True, seconds=1.0, warm=False).available():
        hint = "pip install highspy" if backend.name == "highs" else "reinstall PuLP"
        raise ValueError(f"solver {backend.name!r} is not available ({hint})")
    if backend.name == "highs":
        _swallow_highs_banner()


def _solve_tasks(world: World, backend: _Backend, formulation: str,
                 deadline: float) -> _Outcome:
    """Heuristic incumbent, arc pruning, then the cut loop on the pruned master."""
    cost = _node_costs(world)
    best = _improve(world, cost, _insert(world, cost, [[] for _ in range(world.n_agents)],
                                         range(world.n_tasks)), deadline=deadline)
    lower = float(np.min(cost, axis=0).sum())  # every task is entered by its cheapest arc
    arcs = _all_arcs(cost)
    try:
        if len(arcs.cost) > ARCS_PER_SECOND * (deadline - time.perf_counter()):
            raise OutOfTime("the model cannot be built in the time left")
        arcs, lower = _prune(world, arcs, world.allocation_cost(best), lower, backend,
                             deadline)
        _in_time(deadline, "pruning")
        master = _build(world, arcs, formulation, mip=True, deadline=deadline)
    except OutOfTime:  # the incumbent, honestly bounded, is the answer
        return _Outcome(best, False, lower, 0, len(arcs.cost))
    return _cut_loop(world, cost, master, backend, deadline, best, lower)


def _cut_loop(world: World, cost: np.ndarray, master: _Model, backend: _Backend,
              deadline: float, best: list[list[int]], lower: float) -> _Outcome:
    """Solve, cut every task-only cycle, repeat; stop on a proved cycle-free master or time."""
    arcs, rounds = master.arcs, 0
    while (left := deadline - time.perf_counter()) > 0:
        _set_start(master, world, best)
        master.prob.solve(backend.make(mip=True, seconds=left, warm=True))
        if master.prob.sol_status not in (pulp.LpSolutionOptimal,
                                          pulp.LpSolutionIntegerFeasible):
            break  # the time limit hit before the solver found any allocation
        chosen = _chosen(master)
        paths, cycles = _split(arcs, chosen, world.n_agents, world.n_tasks)
        proved = master.prob.sol_status == pulp.LpSolutionOptimal
        if proved:
            lower = max(lower, float(arcs.cost[chosen].sum()))
            if not cycles:
                return _Outcome(paths, True, lower, rounds, len(arcs.cost))
        if cycles:  # repair: the cycles' tasks go where they cost least
            paths = _improve(world, cost, _insert(world, cost, paths,
                                                  [t for c in cycles for t in c]))
        if world.allocation_cost(paths) < world.allocation_cost(best):
            best = paths
        if not proved:
            break  # the solver stopped on the time limit: no time for another round
        _add_cuts(master, cycles, world.n_agents)
        rounds += 1
    return _Outcome(best, False, lower, rounds, len(arcs.cost))


# -- model -----------------------------------------------------------------------------------

def _node_costs(world: World) -> np.ndarray:
    """``(N_a + N_t, N_t)`` cost from each from-node to each task; task to itself is inf."""
    tasks = world.task_dist.copy()
    np.fill_diagonal(tasks, np.inf)
    return np.vstack([world.agent_dist, tasks])


def _all_arcs(cost: np.ndarray) -> _Arcs:
    tail, head = np.nonzero(np.isfinite(cost))
    return _Arcs(tail, head, cost[tail, head])


def _reverse_pairs(arcs: _Arcs, n_agents: int) -> np.ndarray:
    """``(P, 2)`` arc indices ``(i->j, j->i)`` with ``i < j`` where both arcs exist."""
    width = int(arcs.head.max(initial=-1)) + 1
    key = arcs.tail.astype(np.int64) * width + arcs.head
    by_key = np.argsort(key, kind="stable")
    inner = np.flatnonzero((arcs.tail >= n_agents) & (arcs.tail - n_agents < arcs.head))
    back = (n_agents + arcs.head[inner]).astype(np.int64) * width + (arcs.tail[inner] -
                                                                     n_agents)
    at = np.minimum(np.searchsorted(key[by_key], back), max(len(key) - 1, 0))
    found = key[by_key][at] == back if len(key) else np.zeros(0, dtype=bool)
    return np.column_stack([inner[found], by_key[at[found]]]).astype(np.intp).reshape(-1, 2)


def _groups(values: np.ndarray, count: int) -> list[np.ndarray]:
    """Indices of ``values`` equal to each of ``0..count-1``, in one sort (not one scan per
    value: a world of N tasks has about N^2 arcs and 2N rows)."""
    order = np.argsort(values, kind="stable")
    return np.split(order, np.searchsorted(values[order], np.arange(1, count)))


def _build(world: World, arcs: _Arcs, formulation: str, *, mip: bool,
           deadline: float = math.inf) -> _Model:
    """Degree rows plus 2-cycle rows (DFJ) or MTZ ordering rows; :class:`OutOfTime` when
    ``deadline`` passes while building (a large world's model takes a while)."""
    n_agents, n_tasks = world.n_agents, world.n_tasks
    prob = pulp.LpProblem("mtsr_ia", pulp.LpMinimize)
    cat = pulp.LpBinary if mip else pulp.LpContinuous
    use = []
    for k in range(len(arcs.cost)):
        if k % _CHECK_EVERY == 0:
            _in_time(deadline, "building the model")
        use.append(prob.add_variable(f"x{k}", 0, 1, cat=cat))
    prob += pulp.LpAffineExpression(zip(use, arcs.cost.tolist()))
    rows = [(idx, "==") for idx in _groups(arcs.head, n_tasks)] + \
        [(idx, "<=") for idx in _groups(arcs.tail, n_agents + n_tasks)]
    pairs = np.zeros((0, 2), dtype=np.intp)
    order: list[pulp.LpVariable] = []
    if formulation == "dfj":
        pairs = _reverse_pairs(arcs, n_agents)
        rows += [(pair, "<=") for pair in pairs]
    made = []
    for number, (idx, sense) in enumerate(rows):
        if number % 64 == 0:
            _in_time(deadline, "building the model")
        made.append(_row(prob, use, idx, sense, 1))
    enter, leave, pair_rows = (made[:n_tasks], made[n_tasks:n_agents + 2 * n_tasks],
                               made[n_agents + 2 * n_tasks:])
    if formulation == "mtz":
        order = [prob.add_variable(f"u{j}", 1, n_tasks) for j in range(n_tasks)]
        for k in np.flatnonzero(arcs.tail >= n_agents).tolist():
            i, j = int(arcs.tail[k]) - n_agents, int(arcs.head[k])
            prob += order[i] - order[j] + n_tasks * use[k] <= n_tasks - 1
    return _Model(prob, arcs, use, order, enter, leave, pairs, pair_rows)


def _in_time(deadline: float, doing: str) -> None:
    if time.perf_counter() >= deadline:
        raise OutOfTime(f"time limit reached while {doing}")


def _row(prob: pulp.LpProblem, use: Sequence[pulp.LpVariable], idx: np.ndarray, sense: str,
         rhs: int) -> pulp.LpConstraint:
    """Add ``sum(use[idx]) <sense> rhs`` and return the constraint (its dual is read later)."""
    expr = pulp.LpAffineExpression((use[k], 1) for k in idx)
    row = expr == rhs if sense == "==" else expr <= rhs
    prob += row
    return row


def _add_cuts(master: _Model, cycles: list[list[int]], n_agents: int) -> None:
    """One DFJ cut per cycle: fewer than ``|S|`` arcs may join the tasks of ``S``."""
    arcs = master.arcs
    for cycle in cycles:
        inside = np.flatnonzero(np.isin(arcs.tail, np.asarray(cycle) + n_agents)
                                & np.isin(arcs.head, cycle))
        _row(master.prob, master.use, inside, "<=", len(cycle) - 1)


def _set_start(master: _Model, world: World, routes: list[list[int]]) -> None:
    """Load ``routes`` as the MIP start (CBC reads variable values as its incumbent)."""
    on: set[tuple[int, int]] = set()
    for agent, route in enumerate(routes):
        nodes = [agent] + [world.n_agents + t for t in route]
        on.update(zip(nodes[:-1], route))
    arcs = master.arcs
    for k, var in enumerate(master.use):
        var.setInitialValue(int((int(arcs.tail[k]), int(arcs.head[k])) in on))
    for route in routes if master.order else ():
        for position, task in enumerate(route, start=1):
            master.order[task].setInitialValue(position)


def _chosen(master: _Model) -> np.ndarray:
    return np.array([(v.varValue or 0.0) > 0.5 for v in master.use], dtype=bool)


def _split(arcs: _Arcs, chosen: np.ndarray, n_agents: int,
           n_tasks: int) -> tuple[list[list[int]], list[list[int]]]:
    """The agent paths and task-only cycles formed by the chosen arcs of a master solution."""
    if chosen.sum() != n_tasks:
        raise RuntimeError("solver returned a solution that violates the degree rows")
    succ = np.full(n_agents + n_tasks, -1, dtype=np.intp)
    succ[arcs.tail[chosen]] = arcs.head[chosen]
    seen = np.zeros(n_tasks, dtype=bool)
    paths = [_walk(succ, n_agents, int(succ[agent]), seen)[0] for agent in range(n_agents)]
    cycles = []
    for start in range(n_tasks):
        if not seen[start]:
            cycle, stop = _walk(succ, n_agents, start, seen)
            if stop != start:
                raise RuntimeError("solver returned a solution that violates the degree rows")
            cycles.append(cycle)
    return paths, cycles


def _walk(succ: np.ndarray, n_agents: int, task: int,
          seen: np.ndarray) -> tuple[list[int], int]:
    """Tasks from ``task`` along successors up to the end or a seen task (marked as seen);
    also returns where the walk stopped (-1 at the end of a path)."""
    tasks = []
    while task >= 0 and not seen[task]:
        seen[task] = True
        tasks.append(task)
        task = int(succ[n_agents + task])
    return tasks, task


# -- pruning ---------------------------------------------------------------------------------

def _prune(world: World, arcs: _Arcs, upper: float, lower: float, backend: _Backend,
           deadline: float) -> tuple[_Arcs, float]:
    """Drop the arcs that no allocation costing at most ``upper`` can use.

    For duals ``pi`` of the LP relaxation with the right signs, every 0/1 point of the
    degree and 2-cycle rows (so every allocation) satisfies
    ``cost >= bound + sum(max(r, 0) * x)`` with ``r`` the reduced costs recomputed here from
    ``pi`` and ``bound = pi.b + sum(min(r, 0))`` (weak duality; the solver's own accuracy
    does not matter). An arc with ``bound + r > upper`` therefore appears in no allocation
    as good as the incumbent, so removing it keeps every optimum.
    """
    if time.perf_counter() >= deadline:
        return arcs, lower
    relaxed = _build(world, arcs, "dfj", mip=False, deadline=deadline)
    left = deadline - time.perf_counter()  # building a big model takes a while
    if left <= 0:
        return arcs, lower
    relaxed.prob.solve(backend.make(mip=False, seconds=left, warm=False))
    if relaxed.prob.sol_status != pulp.LpSolutionOptimal:
        return arcs, lower
    bound, reduced = _dual_bound(relaxed)
    keep = bound + np.maximum(reduced, 0.0) <= upper + _PRUNE_RTOL * max(1.0, upper)
    return arcs.subset(keep), max(lower, bound)


def _dual_bound(model: _Model) -> tuple[float, np.ndarray]:
    """Lagrangian bound and reduced costs from the row duals (sign-clipped, so valid)."""
    arcs = model.arcs
    enter = np.array([row.pi or 0.0 for row in model.enter])
    leave = np.minimum(np.array([row.pi or 0.0 for row in model.leave]), 0.0)
    pair = np.minimum(np.array([row.pi or 0.0 for row in model.pair_rows]), 0.0)
    reduced = arcs.cost - enter[arcs.head] - leave[arcs.tail]
    if len(pair):
        reduced[model.pairs[:, 0]] -= pair
        reduced[model.pairs[:, 1]] -= pair
    bound = enter.sum() + leave.sum() + pair.sum() + np.minimum(reduced, 0.0).sum()
    return float(bound), reduced


# -- heuristic -------------------------------------------------------------------------------

def _slots(routes: Sequence[Sequence[int]],
           n_agents: int) -> tuple[list[tuple[int, int]], np.ndarray, np.ndarray]:
    """Every insertion place: (route, position), its from-node before, task after (-1: end)."""
    where, before, after = [], [], []
    for r, route in enumerate(routes):
        nodes = [r] + [n_agents + t for t in route]
        for pos in range(len(route) + 1):
            where.append((r, pos))
            before.append(nodes[pos])
            after.append(route[pos] if pos < len(route) else -1)
    return where, np.array(before, dtype=np.intp), np.array(after, dtype=np.intp)


def _insert(world: World, cost: np.ndarray, routes: Sequence[Sequence[int]],
            tasks: Sequence[int]) -> list[list[int]]:
    """Global cheapest insertion of ``tasks`` into copies of ``routes``."""
    grown = [list(r) for r in routes]
    todo = list(tasks)
    while todo:
        where, before, after = _slots(grown, world.n_agents)
        pending = np.asarray(todo)
        extra = slot_costs(cost, before, after, world.n_agents, pending, pending)
        slot, k = np.unravel_index(np.argmin(extra), extra.shape)
        r, pos = where[slot]
        grown[r].insert(pos, todo.pop(k))
    return grown


def _improve(world: World, cost: np.ndarray, routes: list[list[int]], *,
             deadline: float = math.inf) -> list[list[int]]:
    """Relocate and 2-opt moves until neither saves anything or ``deadline`` passes;
    edits ``routes`` in place (they are a whole allocation after every move)."""
    while True:
        if time.perf_counter() >= deadline:
            return routes
        moved = _relocate_pass(world, cost, routes, deadline)
        for agent, route in enumerate(routes):
            routes[agent] = two_opt(world, agent, route)
            moved |= routes[agent] != route
        if not moved:
            return routes


def _relocate_pass(world: World, cost: np.ndarray, routes: list[list[int]],
                   deadline: float = math.inf) -> bool:
    """Move each task, in turn, to its cheapest place if that shortens the allocation
    (until ``deadline``)."""
    n_agents = world.n_agents
    moved = False
    for task in range(world.n_tasks):
        if task % 64 == 0 and time.perf_counter() >= deadline:
            break
        r = next(i for i, route in enumerate(routes) if task in route)
        pos = routes[r].index(task)
        prev = r if pos == 0 else n_agents + routes[r][pos - 1]
        saving = cost[prev, task]
        if pos + 1 < len(routes[r]):
            nxt = routes[r][pos + 1]
            saving += cost[n_agents + task, nxt] - cost[prev, nxt]
        routes[r].pop(pos)
        where, before, after = _slots(routes, n_agents)
        one = np.array([task])
        extra = slot_costs(cost, before, after, n_agents, one, one)[:, 0]
        best = int(np.argmin(extra))
        if extra[best] < saving - _IMPROVE_EPS:
            r, pos = where[best]
            moved = True
        routes[r].insert(pos, task)
    return moved
