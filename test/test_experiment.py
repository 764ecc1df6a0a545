"""In-process experiments on tiny worlds, resuming, the CLI's exit codes and the summary."""

from __future__ import annotations

import math

import pytest

import gaca_ros.lab.experiment as experiment
import gaca_ros.service as solve
from gaca_ros.cli import main
from gaca_ros.core.generate import random_world, regenerate_world
from gaca_ros.core.world import dump_worlds
from gaca_ros.lab.experiment import parse_algorithms, pending_work, run_experiment
from gaca_ros.lab.records import Record, RecordWriter, csv_path, read_records
from gaca_ros.lab.report import format_summary, paper_targets, summarize, variety_cells
from gaca_ros.service import InputError, RunSettings

LABELS = ("gaca", "cbba-minsum", "milp")


@pytest.fixture(scope="module")
def worlds():
    return [random_world(2 + k % 2, 4 + k, seed=3, index=k, name=f"tiny-{k}") for k in range(4)]


@pytest.fixture
def world_file(tmp_path, worlds):
    path = tmp_path / "worlds.json"
    path.write_text(dump_worlds(worlds))
    return path


def by_key(records):
    return {r.key: r for r in records}


def test_every_world_gets_every_label_with_the_optimum_attached(tmp_path, worlds):
    outcome = run_experiment(worlds, LABELS, tmp_path / "r.jsonl", jobs=1)
    assert (outcome.ran, outcome.skipped, len(outcome.records)) == (4, 0, 12)
    records = by_key(read_records(tmp_path / "r.jsonl"))
    for world in worlds:
        oracle = records[(world.name, "milp")]
        assert oracle.proven and oracle.percent_optimality == pytest.approx(100.0)
        for label in LABELS[:-1]:
            record = records[(world.name, label)]
            assert record.optimum == oracle.cost and record.converged
            assert (record.agents, record.tasks) == (world.n_agents, world.n_tasks)
            assert record.percent_optimality == pytest.approx(100 * oracle.cost / record.cost)
            assert record.percent_optimality <= 100.0 + 1e-6
    assert csv_path(tmp_path / "r.jsonl").exists()


def test_rerun_skips_done_worlds_and_reuses_a_recorded_optimum(tmp_path, worlds):
    out = tmp_path / "r.jsonl"
    run_experiment(worlds[:2], ("cbba-minsum", "milp"), out, jobs=1)
    again = run_experiment(worlds[:2], ("cbba-minsum", "milp"), out, jobs=1)
    assert (again.ran, again.skipped, len(again.records)) == (0, 2, 4)
    more = run_experiment(worlds[:3], ("cbba-minsum", "cbba-discounted", "milp"), out, jobs=1)
    assert (more.ran, more.skipped) == (3, 0)
    records = read_records(out)
    assert sorted(r.key for r in records) == sorted({r.key for r in records})
    assert sum(r.algorithm == "milp" for r in records) == 3
    recorded = by_key(records)
    for world in worlds[:3]:
        assert recorded[(world.name, "cbba-discounted")].optimum == \
            recorded[(world.name, "milp")].cost


def test_worker_processes_give_the_same_records(tmp_path, worlds):
    serial = run_experiment(worlds, ("cbba-discounted", "milp"), tmp_path / "a.jsonl", jobs=1)
    parallel = run_experiment(worlds, ("cbba-discounted", "milp"), tmp_path / "b.jsonl",
                              jobs=2)
    strip = {k: (r.cost, r.routes, r.iterations) for k, r in by_key(serial.records).items()}
    assert {k: (r.cost, r.routes, r.iterations)
            for k, r in by_key(parallel.records).items()} == strip


def test_pending_work_lists_missing_labels_largest_world_first(worlds):
    done = [Record(worlds[0].name, "milp", 2, 4, optimum=5.0, proven=True),
            Record(worlds[1].name, "milp", 3, 5), Record(worlds[1].name, "gaca", 3, 5)]
    work = pending_work(worlds, ("gaca", "milp"), done)
    assert [w.name for w, _, _ in work] == ["tiny-3", "tiny-2", "tiny-0"]
    assert work[-1][1:] == (("gaca",), (5.0, True))
    assert work[0][1:] == (("gaca", "milp"), None)


def test_parse_algorithms_applies_cli_defaults_and_appends_the_oracle():
    settings = RunSettings(cbba_score="discounted")
    assert parse_algorithms("gaca, cbba,milp,gaca", settings) == (
        "gaca", "cbba-discounted", "milp")
    assert parse_algorithms("gaca,cbba-minsum", RunSettings(refine=True)) == (
        "gaca+refine", "cbba-minsum+refine", "milp")
    assert parse_algorithms("gaca+refine,cbba", RunSettings(exchange=True)) == (
        "gaca+exchange+refine", "cbba-minsum+exchange", "milp")
    with pytest.raises(InputError):
        parse_algorithms("gaca,bogus", settings)


def test_run_settings_rejects_unknown_options():
    with pytest.raises(TypeError, match="colour"):
        RunSettings().with_(colour="red")


def test_regenerate_world_rebuilds_protocol_worlds():
    world = regenerate_world("variety-a6-t13-2", seed=4)
    assert world.agents.tolist() == random_world(6, 13, seed=4, index=2).agents.tolist()
    assert regenerate_world("paper-a5-0003").n_agents == 5
    assert regenerate_world("my-world") is None


# --- the command line ---------------------------------------------------------------------

def test_cli_runs_prints_the_summary_and_resumes(tmp_path, world_file, capsys):
    out = tmp_path / "r.jsonl"
    args = ["experiment", "--worlds", str(world_file), "--algorithms", "cbba-minsum",
            "--jobs", "1", "--out", str(out)]
    assert main(args) == 0
    printed = capsys.readouterr()
    assert "cbba-minsum" in printed.out and "milp" in printed.out
    assert "4/4 worlds run" in printed.err
    assert len(read_records(out)) == 8
    assert main(args) == 0
    assert "0/0 worlds run, 4 already in the output" in capsys.readouterr().err
    assert len(read_records(out)) == 8


@pytest.mark.parametrize("extra, message", [
    (["--algorithms", "gaca,bogus"], "unknown algorithm label"),
    (["--jobs", "-1"], "--jobs"),
    (["--loss", "1.5"], "loss"),
    (["--topology", "range:oops"], "range must be a number"),
    (["--solver", "highs", "--time-limit", "0"], "time_limit"),
])
def test_cli_bad_options_exit_2_without_output(tmp_path, world_file, capsys, extra, message):
    out = tmp_path / "r.jsonl"
    code = main(["experiment", "--worlds", str(world_file), "--out", str(out), *extra])
    assert code == 2
    assert message in capsys.readouterr().err
    assert not out.exists() and not csv_path(out).exists()


def test_cli_bad_world_file_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text('[{"name": "x", "agents": [[0, 0]], "tasks": "nope"}]')
    out = tmp_path / "r.jsonl"
    assert main(["experiment", "--worlds", str(bad), "--out", str(out)]) == 2
    assert "tasks" in capsys.readouterr().err and not out.exists()


def test_cli_refuses_to_append_to_a_file_that_is_not_records(tmp_path, world_file):
    out = tmp_path / "notes.jsonl"
    out.write_text("dear diary\nnot json either\n")
    assert main(["experiment", "--worlds", str(world_file), "--out", str(out)]) == 2
    assert out.read_text() == "dear diary\nnot json either\n"


def test_cli_needs_a_world_source(tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(["experiment", "--out", str(tmp_path / "r.jsonl")])
    assert exc.value.code == 2


def test_ctrl_c_keeps_finished_worlds_and_exits_130(tmp_path, world_file, monkeypatch):
    real = experiment.run_world
    calls = []

    def interrupted(world, labels, settings, known=None):
        calls.append(world.name)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(world, labels, settings, known)

    monkeypatch.setattr(experiment, "run_world", interrupted)
    out = tmp_path / "r.jsonl"
    code = main(["experiment", "--worlds", str(world_file), "--algorithms", "cbba-minsum",
                 "--jobs", "1", "--out", str(out)])
    assert code == 130
    assert {r.world for r in read_records(out)} == {calls[0]}
    assert len(csv_path(out).read_text().splitlines()) == 3


def test_a_raising_algorithm_exits_1_and_keeps_earlier_worlds(tmp_path, world_file,
                                                              monkeypatch, capsys):
    real = experiment.solve_world

    def flaky(world, label, settings):
        if world.name == "tiny-1" and label == "cbba-minsum":
            raise ZeroDivisionError("boom")
        return real(world, label, settings)

    monkeypatch.setattr(experiment, "solve_world", flaky)
    out = tmp_path / "r.jsonl"
    code = main(["experiment", "--worlds", str(world_file), "--algorithms", "cbba-minsum",
                 "--jobs", "1", "--out", str(out)])
    assert code == 1
    assert "cbba-minsum failed on world 'tiny-1'" in capsys.readouterr().err
    assert {r.world for r in read_records(out)} == {"tiny-3", "tiny-2"}


# --- summaries on synthetic records -------------------------------------------------------

def synthetic(world, label, agents, percent, iterations, *, tasks=20, proven=True,
              converged=True):
    return Record(world, label, agents, tasks, cost=1.0, optimum=1.0, proven=proven,
                  percent_optimality=percent if proven and converged else None,
                  iterations=iterations, converged=converged)


def test_summary_rows_count_medians_quartiles_and_exclusions():
    records = [synthetic(f"paper-a5-{k:04d}", "gaca", 5, p, i)
               for k, (p, i) in enumerate([(90, 3), (95, 5), (97, 4), (99, 8), (100, 6)])]
    records += [synthetic("paper-a5-0005", "gaca", 5, 50, 2, proven=False),
                synthetic("paper-a5-0006", "gaca", 5, 50, 40, converged=False),
                synthetic("paper-a10-0000", "cbba-minsum", 10, 80, 7)]
    rows = {(r.algorithm, r.agents): r for r in summarize(records)}
    gaca = rows[("gaca", 5)]
    assert (gaca.dataset, gaca.n, gaca.excluded, gaca.non_converged) == ("paper", 7, 1, 1)
    assert (gaca.q1, gaca.median, gaca.q3) == (95, 97, 99)
    assert (gaca.iterations_median, gaca.iterations_max) == (4.5, 8)
    assert rows[("cbba-minsum", 10)].median == 80
    text = format_summary(list(rows.values()))
    assert "1 record(s) excluded" in text and "95.0-99.0" in text
    assert format_summary(list(rows.values()), markdown=True).startswith("| set |")


def test_summary_of_records_without_any_optimality_is_nan():
    (row,) = summarize([synthetic("w", "gaca", 3, 99, 4, proven=False)])
    assert math.isnan(row.median) and row.excluded == 1 and row.iterations_max == 4


def test_paper_targets_judge_the_claims():
    records = [synthetic(f"paper-a{n}-{k:04d}", "gaca", n, 97 + k % 3, 5)
               for n in (5, 10) for k in range(6)]
    records += [synthetic(f"paper-a{n}-{k:04d}", "cbba-discounted", n, 82, 6)
                for n in (5, 10) for k in range(6)]
    records += [synthetic(f"variety-a5-t{t}-0", "gaca", 5, 88 if t == 12 else 95, 15,
                          tasks=t) for t in (10, 11, 12)]
    verdicts = {t.claim: t.met for t in paper_targets(records)}
    assert verdicts["gaca: median optimality ~97% at every size"] is True
    assert verdicts["cbba-discounted: median optimality 81-84% (baseline)"] is True
    assert verdicts["gaca: every swarm-size run (Fig. 3) converges within 14 iterations"]
    assert verdicts["gaca: every run of every set converges within 14 iterations"] is False
    assert verdicts["gaca: every variety cell's mean iterations <= 14"] is False
    assert verdicts["gaca: every variety cell >= 90% mean optimality"] is False
    assert verdicts["gaca vs cbba-discounted: median optimality ahead by 13-16 points"] is True
    assert variety_cells(records, "gaca")[(5, 12)] == (88.0, 15.0)


def test_cli_ros_transport_hands_over_to_the_fleet(tmp_path, world_file, monkeypatch, capsys):
    fleet = pytest.importorskip("gaca_ros.ros.runner.experiment")
    seen = {}

    def fake_fleet(worlds, labels, out, config, *, progress):
        seen.update(worlds=[w.name for w in worlds], labels=labels, loss=config.settings.loss)
        assert config.timing == fleet.RoundTiming() and not config.faults.robots
        with RecordWriter(out) as writer:
            writer.write([Record(w.name, label, w.n_agents, w.n_tasks, transport="ros")
                          for w in worlds for label in labels])

    monkeypatch.setattr(fleet, "run_ros_experiment", fake_fleet)
    out = tmp_path / "r.jsonl"
    assert main(["experiment", "--transport", "ros", "--worlds", str(world_file),
                 "--algorithms", "gaca", "--loss", "0.1", "--out", str(out)]) == 0
    assert seen == {"worlds": ["tiny-0", "tiny-1", "tiny-2", "tiny-3"],
                    "labels": ("gaca", "milp"), "loss": 0.1}
    assert "gaca" in capsys.readouterr().out


def test_cli_ros_fleet_failure_exits_1(tmp_path, world_file, monkeypatch, capsys):
    fleet = pytest.importorskip("gaca_ros.ros.runner.experiment")

    def broken(*args, **kwargs):
        raise fleet.FleetError("robot-0 exited with code 1")

    monkeypatch.setattr(fleet, "run_ros_experiment", broken)
    assert main(["experiment", "--transport", "ros", "--worlds", str(world_file),
                 "--out", str(tmp_path / "r.jsonl")]) == 1
    assert "robot-0 exited" in capsys.readouterr().err


def test_cli_empty_world_file_exits_2(tmp_path, capsys):
    empty = tmp_path / "empty.json"
    empty.write_text("[]")
    assert main(["experiment", "--worlds", str(empty), "--out", str(tmp_path / "r")]) == 2
    assert "holds no worlds" in capsys.readouterr().err


def test_a_broken_algorithm_fails_before_any_output(tmp_path, world_file, monkeypatch,
                                                    capsys):
    def broken(world, label, settings):
        raise TypeError("half-written code")

    monkeypatch.setattr(solve, "solve_world", broken)
    out = tmp_path / "r.jsonl"
    assert main(["experiment", "--worlds", str(world_file), "--out", str(out)]) == 1
    assert "fails on a 2-robot world" in capsys.readouterr().err and not out.exists()


def test_a_centralized_solver_is_one_registry_entry(tmp_path, worlds, monkeypatch, capsys):
    from gaca_ros.core.simulator import RunResult

    def nearest_start(world, settings):
        """Every task to the robot whose start is nearest: valid, rarely optimal."""
        routes = [[] for _ in range(world.n_agents)]
        for task in range(world.n_tasks):
            routes[int(world.agent_dist[:, task].argmin())].append(task)
        return RunResult(world.name, "nearest", world.allocation_cost(routes), routes, None,
                         True, 0.0)

    monkeypatch.setitem(solve.CENTRALIZED, "nearest", nearest_start)
    labels = parse_algorithms("nearest,gaca", RunSettings(refine=True))
    assert labels == ("nearest", "gaca+refine", "milp")
    records = by_key(run_experiment(worlds, labels, tmp_path / "r.jsonl", jobs=1).records)
    for world in worlds:
        mine, oracle = records[(world.name, "nearest")], records[(world.name, "milp")]
        assert mine.converged and not mine.refine and mine.optimum == oracle.cost
        assert mine.percent_optimality <= 100.0 + 1e-6
    path = tmp_path / "w.json"
    path.write_text(dump_worlds(worlds[:1]))
    assert main(["solve", str(path), "--algorithm", "nearest"]) == 0
    assert '"algorithm": "nearest"' in capsys.readouterr().out
