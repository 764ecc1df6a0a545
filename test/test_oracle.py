"""The exact oracle: agreement with enumeration, edge cases, honest optimality, hygiene, CLI.

Every test asserts behaviour, never timings; the speed figures live in
``scripts/bench_oracle.py``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time

import numpy as np
import pulp
import pytest
from pulp.apis.coin_api import COIN_CMD

from gaca_ros import cli
from gaca_ros.core.generate import random_world
from gaca_ros.core.refine import two_opt
from gaca_ros.core.metrics import allocation_problems
from gaca_ros.core.world import World, dump_worlds, make_world
from gaca_ros.oracle import OracleResult, milp, solve_brute_force, solve_optimal

HAS_HIGHS = pulp.HiGHS().available()
needs_highs = pytest.mark.skipif(not HAS_HIGHS, reason="highspy is not installed")

#: 1-3 agents x 0-6 tasks x 3 draws: 63 tiny worlds.
TINY = [(a, t, k) for a in (1, 2, 3) for t in range(7) for k in range(3)]


def far_triangle() -> World:
    """Three tasks far from the only robot: the first master closes them into a cycle."""
    return make_world([[0, 0]], [[1, 0], [2, 0], [100, 100], [101, 100], [100, 101]],
                      name="far-triangle")


def coincident() -> World:
    """Robots on top of each other and of a task; three tasks at one point."""
    return make_world([[0, 0], [0, 0], [5, 5]],
                      [[0, 0], [1, 1], [1, 1], [1, 1], [5, 5], [3, 0]], name="coincident")


def assert_valid(world: World, result: OracleResult) -> None:
    assert allocation_problems(world, result.routes) == []
    assert result.cost == world.allocation_cost(result.routes)
    assert 0.0 <= result.gap <= 1.0
    assert result.lower_bound <= result.cost + 1e-9


@pytest.mark.parametrize(("n_agents", "n_tasks", "index"), TINY)
def test_matches_brute_force_on_tiny_worlds(n_agents: int, n_tasks: int, index: int) -> None:
    world = random_world(n_agents, n_tasks, seed=7, index=index)
    result = solve_optimal(world)
    exact = solve_brute_force(world)
    assert_valid(world, result)
    assert result.optimal and result.gap == 0.0
    assert result.cost == pytest.approx(exact.cost, rel=1e-9, abs=1e-6)


@pytest.mark.parametrize("index", range(5))
def test_bounds_never_exceed_the_true_optimum(index: int) -> None:
    world = random_world(3, 6, seed=11, index=index)
    exact = solve_brute_force(world).cost
    stopped = solve_optimal(world, time_limit=1e-6)  # heuristic and trivial bound only
    assert not stopped.optimal
    assert stopped.lower_bound <= exact + 1e-9 <= stopped.cost + 2e-9


@pytest.mark.parametrize("solver", ["cbc", pytest.param("highs", marks=needs_highs)])
@pytest.mark.parametrize("index", range(6))
def test_pruning_keeps_every_arc_of_the_optimum(solver: str, index: int) -> None:
    """The tightest case: the incumbent handed to the pruning is the optimum itself."""
    world = random_world(3, 6, seed=13, index=index)
    exact = solve_brute_force(world)
    arcs = milp._all_arcs(milp._node_costs(world))
    with tempfile.TemporaryDirectory() as tmp:
        kept, bound = milp._prune(world, arcs, exact.cost, 0.0, milp.Backend(solver, 1, tmp),
                                  time.perf_counter() + 30.0)
    assert 0.0 < bound <= exact.cost + 1e-9
    assert len(kept.cost) < len(arcs.cost)
    n_agents = world.n_agents
    used = {(agent if pos == 0 else n_agents + route[pos - 1], task)
            for agent, route in enumerate(exact.routes) for pos, task in enumerate(route)}
    assert used <= set(zip(kept.tail.tolist(), kept.head.tolist()))


def test_one_agent_takes_every_task_when_the_others_are_far() -> None:
    world = make_world([[0, 0], [100, 0]], [[3, 0], [1, 0], [4, 0], [2, 0]], name="line")
    result = solve_optimal(world)
    assert result.routes == [[1, 3, 0, 2], []]
    assert result.cost == pytest.approx(4.0)
    assert result.optimal


def test_single_agent_world() -> None:
    world = make_world([[0, 0]], [[0, 2], [0, 1], [0, 3]], name="solo")
    result = solve_optimal(world)
    assert result.routes == [[1, 0, 2]]
    assert result.cost == pytest.approx(3.0)


@pytest.mark.parametrize("formulation", ["dfj", "mtz"])
def test_zero_tasks(formulation: str) -> None:
    world = make_world([[0, 0], [1, 1]], [], name="empty")
    result = solve_optimal(world, formulation=formulation)
    assert result.routes == [[], []]
    assert result.cost == 0.0
    assert result.optimal and result.gap == 0.0 and result.cut_rounds == 0


def test_coincident_points_match_brute_force_and_are_deterministic() -> None:
    world = coincident()
    first = solve_optimal(world)
    assert_valid(world, first)
    assert first.optimal
    assert first.cost == pytest.approx(solve_brute_force(world).cost, abs=1e-9)
    assert all(solve_optimal(world).routes == first.routes for _ in range(3))


def test_equal_distances_give_the_same_routes_every_time() -> None:
    world = make_world([[0, 0], [0, 0]], [[1, 0], [0, 1], [-1, 0], [0, -1]], name="cross")
    routes = {json.dumps(solve_optimal(world).routes) for _ in range(4)}
    assert len(routes) == 1
    # Fresh but identical World objects too (nothing cached on the instance matters).
    twin = make_world(world.agents, world.tasks, name="cross")
    assert json.dumps(solve_optimal(twin).routes) in routes


def test_cycles_are_cut_until_the_master_is_cycle_free() -> None:
    world = far_triangle()
    result = solve_optimal(world)
    assert result.optimal and result.cut_rounds >= 1
    assert result.cost == pytest.approx(solve_brute_force(world).cost, abs=1e-9)


def test_tiny_time_limit_reports_a_valid_non_optimal_allocation() -> None:
    world = random_world(20, 80, seed=0, index=0)
    result = solve_optimal(world, time_limit=1e-6)
    assert_valid(world, result)
    assert result.optimal is False
    assert result.gap > 0.0
    assert result.as_run().extra == {"optimal": False, "gap": result.gap}


def test_solver_stopped_on_time_is_never_taken_as_proof(monkeypatch: pytest.MonkeyPatch) -> None:
    """CBC stopped by ``-sec`` gives PuLP status "Optimal" but sol_status "integer feasible"."""
    real_solve = pulp.LpProblem.solve

    def stopped_on_time(self: pulp.LpProblem, solver: pulp.LpSolver = None, **kw: object) -> int:
        status = real_solve(self, solver, **kw)
        if solver.mip:
            self.sol_status = pulp.LpSolutionIntegerFeasible
        return status

    monkeypatch.setattr(pulp.LpProblem, "solve", stopped_on_time)
    world = far_triangle()  # the first master has a cycle, so the repair path runs too
    result = solve_optimal(world)
    assert_valid(world, result)
    assert result.optimal is False and result.cut_rounds == 0
    assert result.gap >= 0.0
    assert result.cost >= solve_brute_force(world).cost - 1e-9


@pytest.mark.parametrize("index", range(8))
def test_mtz_and_dfj_agree(index: int) -> None:
    world = random_world(2 + index % 3, 5 + index, seed=5, index=index)
    dfj = solve_optimal(world, formulation="dfj")
    mtz = solve_optimal(world, formulation="mtz")
    assert dfj.optimal and mtz.optimal
    assert mtz.cut_rounds == 0
    assert mtz.cost == pytest.approx(dfj.cost, rel=1e-9, abs=1e-6)
    assert_valid(world, mtz)


@needs_highs
@pytest.mark.parametrize("index", range(6))
def test_highs_agrees_with_cbc(index: int) -> None:
    world = random_world(3 + index, 6 + 3 * index, seed=9, index=index)
    cbc = solve_optimal(world)
    highs = solve_optimal(world, solver="highs")
    assert cbc.optimal and highs.optimal and highs.solver == "highs"
    assert highs.cost == pytest.approx(cbc.cost, rel=1e-9, abs=1e-6)
    assert_valid(world, highs)


@needs_highs
def test_highs_stopped_on_time_is_honest() -> None:
    world = random_world(20, 80, seed=0, index=1)
    result = solve_optimal(world, solver="highs", time_limit=1e-6)
    assert_valid(world, result)
    assert result.optimal is False


def test_no_temp_files_left_behind(tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:
    temp, cwd = tmp_path / "temp", tmp_path / "cwd"
    temp.mkdir()
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    monkeypatch.setenv("TMPDIR", str(temp))
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    used: list[str] = []
    real = COIN_CMD.solve_CBC

    def spy(self: COIN_CMD, lp: pulp.LpProblem, **kw: object) -> int:
        used.append(self.tmpDir)
        return real(self, lp, **kw)

    monkeypatch.setattr(COIN_CMD, "solve_CBC", spy)
    for index in range(25):
        solve_optimal(random_world(3, 8, seed=3, index=index))
    solve_optimal(far_triangle(), formulation="mtz")
    solve_optimal(random_world(20, 80, seed=3, index=0), time_limit=0.2)
    assert used and all(d.startswith(str(temp)) for d in used)
    assert list(temp.iterdir()) == [] and list(cwd.iterdir()) == []


def test_solver_output_stays_off_stdout_and_stderr() -> None:
    """In a fresh process, because HiGHS prints its banner only once per process."""
    code = (
        "from gaca_ros.core.generate import random_world\n"
        "from gaca_ros.oracle import solve_optimal\n"
        f"solvers = {['cbc', 'highs'] if HAS_HIGHS else ['cbc']!r}\n"
        "for s in solvers:\n"
        "    w = random_world(4, 12, seed=1)\n"
        "    solve_optimal(w, solver=s)\n"
        "    solve_optimal(w, solver=s, formulation='mtz')\n"
        "    solve_optimal(random_world(20, 80, seed=1), solver=s, time_limit=0.1)\n"
    )
    done = subprocess.run([sys.executable, "-W", "default", "-c", code], capture_output=True,
                          text=True, timeout=120, check=True)
    assert (done.stdout, done.stderr) == ("", "")


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"solver": "gurobi"}, "unknown solver"),
    ({"formulation": "flow"}, "unknown formulation"),
    ({"time_limit": 0}, "time_limit"),
    ({"time_limit": float("nan")}, "time_limit"),
    ({"time_limit": True}, "time_limit"),
    ({"threads": 0}, "threads"),
    ({"threads": 1.5}, "threads"),
])
def test_bad_options_raise_value_error(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        solve_optimal(far_triangle(), **kwargs)


@pytest.mark.parametrize(("solver", "cls"), [("cbc", COIN_CMD), ("highs", pulp.HiGHS)])
def test_unavailable_solver_raises_value_error(solver: str, cls: type,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(cls, "available", lambda self: False)
    with pytest.raises(ValueError, match=f"solver '{solver}' is not available"):
        solve_optimal(far_triangle(), solver=solver)


def test_as_run_is_the_solve_contract() -> None:
    world = coincident()
    result = solve_optimal(world)
    run = result.as_run()
    assert (run.name, run.algorithm, run.cost, run.routes) == (
        world.name, "milp", result.cost, result.routes)
    assert run.iterations is None and run.converged is True
    assert run.extra == {"optimal": True, "gap": 0.0}


def test_brute_force_on_a_hand_solved_world_and_its_size_guard() -> None:
    world = make_world([[0, 0], [10, 0]], [[9, 0], [1, 0], [2, 0]], name="hand")
    exact = solve_brute_force(world)
    assert exact.routes == [[1, 2], [0]] and exact.cost == pytest.approx(3.0)
    with pytest.raises(ValueError, match="too big for brute force"):
        solve_brute_force(random_world(2, 9, seed=0))


def test_cli_solve_milp_prints_the_contract_line(tmp_path, capsys: pytest.CaptureFixture) -> None:
    worlds = [random_world(3, 7, seed=2, name="w0"), make_world([[0, 0]], [], name="w1")]
    path = tmp_path / "worlds.json"
    path.write_text(dump_worlds(worlds), encoding="utf-8")
    assert cli.main(["solve", str(path), "--algorithm", "milp", "--time-limit", "30"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [line["name"] for line in lines] == ["w0", "w1"]
    first = lines[0]
    assert first["algorithm"] == "milp" and first["iterations"] is None
    assert first["converged"] is True and first["optimal"] is True and first["gap"] == 0.0
    assert first["cost"] == pytest.approx(solve_brute_force(worlds[0]).cost, abs=1e-6)
    assert lines[1]["routes"] == [[]] and lines[1]["cost"] == 0.0


def test_the_heuristic_leaves_no_route_that_two_opt_would_shorten() -> None:
    for k in range(5):
        world = random_world(3, 15, seed=7, index=k)
        cost = milp._node_costs(world)
        routes = milp._improve(world, cost, milp._insert(
            world, cost, [[] for _ in range(world.n_agents)], range(world.n_tasks)))
        assert allocation_problems(world, routes) == []
        assert all(two_opt(world, a, r) == r for a, r in enumerate(routes))


def test_a_world_too_large_to_model_is_refused_before_anything_is_built(monkeypatch) -> None:
    """A 3000-task world used to spend minutes and GBs building its model past the limit."""
    def no_build(*args, **kwargs):
        raise AssertionError("the model was built")

    monkeypatch.setattr(milp, "_build", no_build)
    monkeypatch.setattr(milp, "_node_costs", no_build)
    world = random_world(5, 3000, seed=0)
    assert milp.model_size(world) > milp.MAX_ARCS
    with pytest.raises(milp.OutOfTime, match="model too large: 5 agents x 3000 tasks"):
        solve_optimal(world, time_limit=60.0)


def test_a_model_that_cannot_be_built_in_the_time_left_is_not_started(monkeypatch) -> None:
    monkeypatch.setattr(milp, "ARCS_PER_SECOND", 1)
    world = random_world(3, 8, seed=2)
    result = solve_optimal(world, time_limit=30.0)
    assert not result.optimal and result.cut_rounds == 0
    assert_valid(world, result)  # the first allocation, honestly bounded


def test_building_stops_at_the_deadline() -> None:
    world = random_world(3, 8, seed=2)
    arcs = milp._all_arcs(milp._node_costs(world))
    with pytest.raises(milp.OutOfTime, match="building the model"):
        milp._build(world, arcs, "dfj", mip=True, deadline=time.perf_counter() - 1.0)


@pytest.mark.parametrize("index", range(3))
def test_reverse_pairs_are_every_pair_of_opposite_task_arcs(index: int) -> None:
    world = random_world(3, 9, seed=17, index=index)
    arcs = milp._all_arcs(milp._node_costs(world))
    keep = np.random.default_rng(index).random(len(arcs.cost)) < 0.7  # as after pruning
    arcs = arcs.subset(keep)
    a = world.n_agents
    index_of = {(int(t), int(h)): k for k, (t, h) in enumerate(zip(arcs.tail, arcs.head))}
    expected = [(k, index_of[a + h, t - a]) for (t, h), k in index_of.items()
                if t >= a and t - a < h and (a + h, t - a) in index_of]
    assert milp._reverse_pairs(arcs, a).tolist() == [list(p) for p in expected]
