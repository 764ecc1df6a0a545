"""Figures and report: every PNG is written and non-empty, ``gaca plot`` exit codes."""

from __future__ import annotations

import pytest

from gaca_ros.cli import main
from gaca_ros.core.generate import random_world
from gaca_ros.core.world import dump_worlds, load_worlds
from gaca_ros.lab.experiment import run_experiment
from gaca_ros.viz.plotting import example_world, plot_all, plot_example, plot_heatmap
from gaca_ros.lab.records import Record, RecordWriter, read_records
from gaca_ros.lab.report import report_markdown


def synthetic_records() -> list[Record]:
    """Paper-style and variety-style records with made-up numbers (no solver needed)."""
    records = []
    for label, base, iters in (("gaca", 97.0, 5), ("cbba-discounted", 82.0, 6)):
        for n in (5, 10):
            records += [Record(f"paper-a{n}-{k:04d}", label, n, 3 * n, cost=1.0,
                               optimum=1.0, proven=True, percent_optimality=base - k,
                               iterations=iters + k % 2, converged=True) for k in range(5)]
        records += [Record(f"variety-a{a}-t{t}-0", label, a, t, cost=1.0, optimum=1.0,
                           proven=True, percent_optimality=base - t / 10,
                           iterations=iters + a % 3, converged=True)
                    for a in (5, 6, 7) for t in (10, 11, 12, 13)]
    return records


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    """A real experiment on two worlds, with the world file to draw them from."""
    folder = tmp_path_factory.mktemp("solved")
    worlds = [random_world(3, 6, seed=1, index=k, name=f"small-{k}") for k in range(2)]
    (folder / "worlds.json").write_text(dump_worlds(worlds))
    run_experiment(worlds, ("cbba-minsum", "milp"), folder / "r.jsonl", jobs=1)
    return folder


def test_synthetic_records_give_every_figure(tmp_path):
    figures = plot_all(synthetic_records(), tmp_path)
    names = sorted(f.name for f in figures)
    assert names == sorted([
        "fig2_optimality.png", "fig3_iterations.png",
        "fig4_heatmap_optimality_gaca.png", "fig5_heatmap_iterations_gaca.png",
        "fig4_heatmap_optimality_cbba-discounted.png",
        "fig5_heatmap_iterations_cbba-discounted.png"])
    for figure in figures:
        assert figure.read_bytes().startswith(b"\x89PNG") and figure.stat().st_size > 5000


def test_no_heatmap_without_variety_records(tmp_path):
    paper_only = [r for r in synthetic_records() if r.world.startswith("paper")]
    assert plot_heatmap(paper_only, "gaca", "optimality", tmp_path / "h.png") is None
    assert not (tmp_path / "h.png").exists()


def test_allocation_figure_from_a_world_file(solved, tmp_path):
    records = read_records(solved / "r.jsonl")
    worlds = {w.name: w for w in load_worlds(solved / "worlds.json")}
    path = plot_example(records, tmp_path / "fig1.png", worlds=worlds)
    assert path is not None and path.stat().st_size > 5000


def test_allocation_figure_refuses_a_world_that_does_not_match(solved, tmp_path):
    records = read_records(solved / "r.jsonl")
    impostor = random_world(3, 6, seed=99, index=0, name="small-0")
    assert plot_example(records, tmp_path / "f.png", worlds={"small-0": impostor},
                        name="small-0") is None


def test_example_world_prefers_the_papers_size():
    records = [Record(name, label, a, t) for name, a, t in
               (("big", 20, 60), ("fig1", 10, 25), ("near", 9, 25))
               for label in ("gaca", "milp")]
    assert example_world(records) == "fig1"
    assert example_world(records, "near") == "near"
    assert example_world(records, "absent") is None


def test_report_lists_figures_and_paper_numbers():
    text = report_markdown(synthetic_records(), ["out/fig2_optimality.png"], "r.jsonl")
    assert "`fig2_optimality.png`" in text and "~97 [95-99]" in text
    assert "| gaca: median optimality ~97% at every size |" in text


def test_cli_plot_writes_figures_and_report(solved, tmp_path, capsys):
    out = tmp_path / "figs"
    assert main(["plot", str(solved / "r.jsonl"), "--out-dir", str(out),
                 "--worlds", str(solved / "worlds.json")]) == 0
    printed = capsys.readouterr().out.split()
    assert str(out / "report.md") in printed and str(out / "fig1_allocation.png") in printed
    report = (out / "report.md").read_text()
    assert "fig2_optimality.png" in report and "cbba-minsum" in report


def test_cli_plot_bad_inputs_exit_2(tmp_path, capsys):
    empty = tmp_path / "empty.jsonl"
    empty.write_text("")
    assert main(["plot", str(empty)]) == 2
    assert main(["plot", str(tmp_path / "missing.jsonl")]) == 2
    with RecordWriter(tmp_path / "r.jsonl") as writer:
        writer.write(synthetic_records()[:2])
    assert main(["plot", str(tmp_path / "r.jsonl"), "--example", "nowhere"]) == 2
    err = capsys.readouterr().err
    assert "no records" in err and "cannot read" in err and "nowhere" in err
