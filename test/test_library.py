"""The library facade: ``from gaca_ros import solve, RunSettings, ...`` does what the command
line does, with the settings as the only source of options (docs/library.md)."""

from __future__ import annotations

import contextlib
import io
import json
import re
from pathlib import Path

import pytest

import gaca_ros
from gaca_ros import InputError, RunResult, RunSettings, World, load_worlds, make_world, solve
from gaca_ros.cli import main as gaca
from gaca_ros.core.generate import paper_worlds
from gaca_ros.core.world import dump_worlds
from gaca_ros.service import label_settings, resolve_label, run_label, solve_world

ROOT = Path(__file__).resolve().parents[1]
#: One paper-protocol world per swarm size (5, 10, 15, 20 robots), seed 0.
PAPER = list(paper_worlds(1))


def test_the_facade_exports_the_library() -> None:
    assert {"solve", "World", "make_world", "load_worlds", "RunSettings",
            "RunResult"} <= set(gaca_ros.__all__)
    world = make_world([[0, 0]], [[1, 1]])
    assert isinstance(world, World) and isinstance(solve(world), RunResult)
    assert callable(load_worlds)


def test_the_documented_example_prints_what_the_page_says() -> None:
    page = (ROOT / "docs" / "library.md").read_text(encoding="utf-8")
    code, printed = re.search(r"```python\n(.*?)```\n\nprints\n\n```text\n(.*?)```", page,
                              re.S).groups()
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, "docs/library.md", "exec"), {})
    assert out.getvalue() == printed


def cli_lines(tmp_path: Path, worlds: list[World], *args: str) -> list[dict]:
    path = tmp_path / "w.json"
    path.write_text(dump_worlds(worlds), encoding="utf-8")
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert gaca(["solve", str(path), *args]) == 0
    return [json.loads(line) for line in out.getvalue().splitlines()]


def same_allocation(result: RunResult, line: dict) -> bool:
    return (round(result.cost, 9) == line["cost"] and result.routes == line["routes"]
            and result.iterations == line["iterations"]
            and result.converged == line["converged"])


def test_solve_with_settings_equals_the_command_line_on_the_paper_worlds(tmp_path) -> None:
    settings = RunSettings(exchange=True, refine=True)
    lines = cli_lines(tmp_path, PAPER, "--exchange", "--refine")
    results = [solve(world, "gaca", settings) for world in PAPER]
    assert [r.name for r in results] == [line["name"] for line in lines]
    assert all(same_allocation(r, line) for r, line in zip(results, lines, strict=True))
    # the options took effect: plain GACA is worse on at least one of these worlds
    plain = [solve(world, "gaca").cost for world in PAPER]
    assert any(r.cost < p - 1e-9 for r, p in zip(results, plain, strict=True))


def test_a_bare_label_keeps_the_settings_steps_on() -> None:
    """The trap of issue 18: ``label_settings`` used to switch ``exchange`` and ``refine``
    off for a bare label, so the settings silently ran plain GACA."""
    world = PAPER[1]
    settings = RunSettings(exchange=True, refine=True)
    assert label_settings("gaca", settings) == ("gaca", settings)
    via_label = solve_world(world, "gaca+exchange+refine", RunSettings())
    via_settings = solve_world(world, "gaca", settings)
    assert (via_label.cost, via_label.routes) == (via_settings.cost, via_settings.routes)
    assert run_label("gaca", settings) == resolve_label("gaca", settings) == \
        "gaca+exchange+refine"
    assert run_label("cbba", RunSettings(cbba_score="discounted")) == "cbba-discounted"
    assert label_settings("cbba-discounted", RunSettings())[1].cbba_score == "discounted"
    assert label_settings("milp", settings)[1].refine is False


@pytest.mark.parametrize("algorithm, settings, match", [
    ("gaca+refine", RunSettings(), "algorithm: unknown 'gaca\\+refine'"),
    ("cbba-minsum", RunSettings(), "RunSettings fields"),
    ("milp", RunSettings(refine=True), "algorithm: milp is a centralized solver"),
])
def test_solve_refuses_a_label_or_a_step_a_solver_has_not(algorithm, settings, match) -> None:
    with pytest.raises(InputError, match=match):
        solve(PAPER[0], algorithm, settings)
