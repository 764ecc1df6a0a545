"""Experiments on Dask: a local multi-worker cluster and an existing scheduler give the same
records as the process pool, resume works, and nothing keeps running afterwards."""

from __future__ import annotations

import os
from contextlib import closing

import pytest

from gaca_ros.cli import main
from gaca_ros.core.generate import random_world
from gaca_ros.core.world import dump_worlds
from gaca_ros.lab.experiment import pending_work, run_experiment, run_pending
from gaca_ros.service import RunSettings

distributed = pytest.importorskip("distributed")
LABELS = ("gaca", "cbba-minsum", "milp")


@pytest.fixture(scope="module")
def worlds():
    return [random_world(3, 6 + k, seed=5, index=k, name=f"dask-{k}") for k in range(5)]


def comparable(records):
    """Everything a record says except how long it took."""
    return sorted((r.world, r.algorithm, r.cost, r.optimum, r.proven, tuple(map(tuple,
                   r.routes)), r.iterations, r.converged) for r in records)


def children() -> set[int]:
    """Live child processes, less multiprocessing's long-lived resource tracker."""
    with open(f"/proc/{os.getpid()}/task/{os.getpid()}/children") as f:
        pids = {int(pid) for pid in f.read().split()}
    return {pid for pid in pids if "resource_tracker" not in _cmdline(pid)}


def _cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().decode(errors="replace")
    except OSError:  # gone meanwhile
        return "resource_tracker"


def test_local_cluster_gives_the_process_pools_records_and_resumes(tmp_path, worlds):
    before = children()
    reference = run_experiment(worlds, LABELS, tmp_path / "pool.jsonl", jobs=2)
    on_dask = run_experiment(worlds, LABELS, tmp_path / "dask.jsonl", jobs=2,
                             executor="dask")
    assert comparable(on_dask.records) == comparable(reference.records)
    assert (on_dask.ran, on_dask.skipped) == (5, 0)
    again = run_experiment(worlds, LABELS, tmp_path / "dask.jsonl", jobs=2, executor="dask")
    assert (again.ran, again.skipped) == (0, 5)
    assert children() <= before  # the local cluster's workers are gone


def test_closing_early_cancels_and_stops_the_local_cluster(worlds):
    before = children()
    work = pending_work(worlds, LABELS, [])
    with closing(run_pending(work, RunSettings(), 2, executor="dask")) as results:
        next(results)
    assert children() <= before


def test_cli_uses_an_existing_scheduler_and_leaves_it_running(tmp_path, worlds, capsys):
    path = tmp_path / "worlds.json"
    path.write_text(dump_worlds(worlds))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None,
                                  silence_logs=40) as cluster:
        code = main(["experiment", "--worlds", str(path), "--algorithms", "gaca",
                     "--scheduler", cluster.scheduler_address, "--out",
                     str(tmp_path / "r.jsonl")])
        assert code == 0
        assert "gaca" in capsys.readouterr().out
        with distributed.Client(cluster) as client:  # still up and usable
            assert client.submit(sum, [1, 2]).result() == 3


def test_executor_options_are_refused_with_the_ros_transport(tmp_path, worlds, capsys):
    path = tmp_path / "worlds.json"
    path.write_text(dump_worlds(worlds))
    code = main(["experiment", "--worlds", str(path), "--transport", "ros", "--executor",
                 "dask", "--out", str(tmp_path / "r.jsonl")])
    assert code == 2 and "--executor" in capsys.readouterr().err
    assert not (tmp_path / "r.jsonl").exists()
