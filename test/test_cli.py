"""The command line's contract: input errors exit 2, bugs surface, ``demo`` keeps what is
not its own; and the solve/experiment options as they reach ``RunSettings``."""

from __future__ import annotations

import json

import pytest

import gaca_ros.cli.solve as cli_solve
from gaca_ros.cli import build_parser, main
from gaca_ros.cli.demo import demo_outputs, describe_routes
from gaca_ros.core.generate import random_world
from gaca_ros.core.world import dump_worlds
from gaca_ros.lab.records import Record, read_records
from gaca_ros.service import RunSettings


@pytest.fixture
def world_file(tmp_path):
    path = tmp_path / "worlds.json"
    path.write_text(dump_worlds([random_world(3, 6, seed=1, index=k) for k in range(2)]))
    return path


def test_a_bug_after_output_surfaces_instead_of_posing_as_bad_input(world_file, capsys,
                                                                   monkeypatch):
    real = cli_solve.solve_world
    calls = []

    def buggy(world, label, settings):
        calls.append(world.name)
        if len(calls) == 2:
            raise ValueError("an internal bug, not the user's input")
        return real(world, label, settings)

    monkeypatch.setattr(cli_solve, "solve_world", buggy)
    with pytest.raises(ValueError, match="internal bug"):
        main(["solve", str(world_file)])
    assert len(capsys.readouterr().out.splitlines()) == 1


@pytest.mark.parametrize("args, message", [
    (["--loss", "1"], "loss must be in [0, 1)"),
    (["--max-rounds", "0"], "max_rounds"),
    (["--algorithm", "milp", "--exchange"], "are for decentralized allocators"),
])
def test_refused_settings_exit_2_before_any_output(world_file, capsys, args, message):
    assert main(["solve", str(world_file), *args]) == 2
    out = capsys.readouterr()
    assert out.out == "" and message in out.err


def test_the_cli_converts_its_options_to_run_settings_and_labels(world_file, capsys):
    args = build_parser().parse_args(
        ["solve", str(world_file), "--algorithm", "cbba", "--cbba-score", "discounted",
         "--refine", "--topology", "ring", "--loss", "0.1", "--seed", "3"])
    settings = cli_solve.settings_from_args(args)
    assert settings == RunSettings(topology="ring", loss=0.1, seed=3, refine=True,
                                   cbba_score="discounted")
    assert cli_solve.settings_from_args(build_parser().parse_args(["solve", "x"])) == RunSettings()
    assert main(["solve", str(world_file), "--algorithm", "cbba", "--cbba-score",
                 "discounted", "--refine"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [(x["algorithm"], x["cbba_score"], x["refine"]) for x in lines] == [
        ("cbba", "discounted", True)] * 2


def test_demo_keeps_what_it_did_not_write_and_replaces_what_it_did(tmp_path, capsys):
    out_dir = tmp_path / "mine"
    (out_dir / "sub").mkdir(parents=True)
    (out_dir / "keep.txt").write_text("my notes")
    (out_dir / "sub" / "data.json").write_text("{}")
    args = ["demo", "--transport", "inproc", "--robots", "2", "--worlds", "1",
            "--out-dir", str(out_dir)]
    assert main(args) == 0
    assert main(args) == 0
    assert (out_dir / "keep.txt").read_text() == "my notes"
    assert (out_dir / "sub" / "data.json").read_text() == "{}"
    assert len(read_records(out_dir / "records.jsonl")) == 4  # replaced, not appended to
    written = {p for p in out_dir.iterdir() if p.is_file()} - {out_dir / "keep.txt"}
    assert written <= set(demo_outputs(out_dir))
    assert "records:" in capsys.readouterr().out


def test_demo_describes_a_world_that_did_not_converge():
    world = random_world(2, 4, seed=0, name="w")
    record = Record("w", "gaca", 2, 4, routes=[[0, 1], [2, 3]], iterations=40,
                    converged=False, reason="no convergence within 40 rounds")
    text = describe_routes(world, [record], "gaca")
    assert "did not converge (no convergence within 40 rounds)" in text
    assert "optimum none" in text
