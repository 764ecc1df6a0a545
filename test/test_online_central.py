"""Central re-planning in the online simulator, and ``gaca online``'s --exchange / --central."""

from __future__ import annotations

import json
from collections import Counter

import pytest

from gaca_ros.cli import main
from gaca_ros.core.generate import random_world
from gaca_ros.core.online import OnlineSettings, random_scenario, run_online, summarize
from gaca_ros.oracle import solve_optimal
from gaca_ros.lab.online_central import CentralAllocator, central_factory
from gaca_ros.lab.online_eval import evaluate, run_method
from test_online import done_by, of, scenario


def test_every_robot_reads_one_solve_of_the_epoch_world():
    world = random_world(4, 9, seed=2, index=0)
    calls = []

    def solve(w):
        calls.append(w)
        return solve_optimal(w, solver="highs").routes

    robots = [CentralAllocator(world, i, "test-milp", solve) for i in range(4)]
    assert len(calls) == 1
    assert [r.route() for r in robots] == solve_optimal(world, solver="highs").routes
    owners = robots[0].believed_owners()
    for i, robot in enumerate(robots):
        robot.local_step()
        state = robot.outgoing_state()
        assert state.done and robot.converged() and state.sender == i
        assert (state.z == owners).all()
        assert all(owners[t] == i for t in robot.route())


def test_bad_central_settings_are_refused():
    with pytest.raises(ValueError, match="unknown central solver"):
        central_factory("greedy", 1.0)
    with pytest.raises(ValueError, match="time_limit"):
        central_factory("pyvrp", 0.0)
    with pytest.raises(ValueError, match="no allocator options"):
        central_factory("pyvrp", 1.0)(random_world(2, 3, seed=1), 0, exchange=True)


@pytest.mark.parametrize("solver", ["pyvrp", "milp"])
def test_central_replanning_keeps_the_committed_task_and_needs_no_negotiation(solver):
    # as for the decentralized fleet: c is in progress when n appears and stays robot 0's
    s = scenario([(0, 0, 0), (1, 10, 0)], [("c", 4.9, 0, 0.0), ("n", -5, 0, 0.5)])
    run = run_method(s, solver, OnlineSettings(), solver="highs")
    assert done_by(run) == {"c": 0, "n": 0}
    epochs = of(run, "epoch")
    assert epochs and max(e["iterations"] for e in epochs) <= 2  # the protocol's least
    assert [e for e in epochs if "n" in e["tasks"]][0]["allocated"] == 1


@pytest.mark.parametrize("index", range(3))
def test_central_replanning_does_every_task_once_and_repeats_itself(index):
    s = random_scenario(5, seed=31, index=index, kills=int(index == 0), joins=int(index == 0))
    first = run_method(s, "pyvrp", OnlineSettings())
    done = Counter(e["task"] for e in of(first, "done"))
    assert set(done) == {t.id for t in s.tasks} and set(done.values()) == {1}
    again = run_method(s, "pyvrp", OnlineSettings())
    assert [(e["event"], e.get("task"), e.get("robot")) for e in again.events] == \
        [(e["event"], e.get("task"), e.get("robot")) for e in first.events]
    assert summarize(first)["lost"] == [] and summarize(first)["duplicated"] == 0


def test_summary_puts_central_replanning_beside_greedy_and_hindsight():
    s = random_scenario(4, seed=8, index=1)
    _, summary = evaluate(s, "gaca", options={"exchange": True}, central=("pyvrp",),
                          time_limit=5.0, solver="highs")
    assert set(summary["baselines"]) == {"greedy", "no_reallocation", "central_pyvrp",
                                         "hindsight"}
    central = summary["baselines"]["central_pyvrp"]
    assert central["method"] == "pyvrp" and central["done"] == central["tasks"]
    assert central["ratio_to_hindsight"] is not None and summary["options"] == {
        "exchange": True}
    exchanged = run_online(s, "gaca", options={"exchange": True})
    assert summary["distance"]["total"] == summarize(exchanged)["distance"]["total"]


def test_cli_exchange_and_central_options(tmp_path, capsys):
    path = tmp_path / "s.json"
    path.write_text(json.dumps(random_scenario(3, seed=4, index=0).to_dict()))
    out = tmp_path / "run"
    assert main(["online", str(path), "--out", str(out), "--exchange", "--central", "pyvrp",
                 "--no-milp"]) == 0
    printed = capsys.readouterr().out
    assert "central_pyvrp" in printed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["options"] == {"exchange": True} and "central_pyvrp" in summary["baselines"]
    assert main(["online", str(path), "--out", str(tmp_path / "m"), "--algorithm", "milp",
                 "--solver", "highs", "--time-limit", "5"]) == 0
    summary = json.loads((tmp_path / "m" / "summary.json").read_text())
    assert summary["method"] == "milp" and summary["lost"] == []
    assert {"greedy", "hindsight"} <= set(summary["baselines"])
    capsys.readouterr()
    assert main(["online", str(path), "--out", str(tmp_path / "g"), "--algorithm", "greedy",
                 "--exchange"]) == 2
    assert "--exchange is for decentralized allocators" in capsys.readouterr().err
