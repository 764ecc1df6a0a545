"""Experiment work on a Dask cluster: the same units of work as the process pool, anywhere.

A sweep at 100x300 robots x tasks needs about 30 s of MILP per world; past one machine's
cores the in-process runner hands its units of work (one world, its missing labels, a known
optimum) to Dask ``distributed`` instead. Results come back as they finish, in any order,
exactly like the process pool's, so the record writer, resume and the progress bar do not
know which executor ran. Without a scheduler address a local cluster is started on loopback
(one single-threaded worker process per job, no dashboard) and shut down afterwards; with
one, the existing cluster is used and left running. Workers there need this package
installed at the same version.
"""

from __future__ import annotations

from typing import Any, Callable, Iterator, Sequence

#: Dask is imported only when it runs: the process pool stays the default and needs nothing.
_INSTALL_HINT = "the dask executor needs the 'dask' and 'distributed' packages"


#: One unit of work: a world dict, its labels, a known optimum.
Unit = tuple[dict[str, Any], tuple[str, ...], Any]


def _work(task: Unit, settings: Any, run: Callable[..., list[Any]]) -> list[Any]:
    """One unit of work on a Dask worker (top level, so it pickles by reference)."""
    from gaca_ros.core.world import world_from_dict

    world, labels, known = task
    return run(world_from_dict(world), labels, settings, known)


def dask_results(payload: Sequence[Unit], settings: Any, run: Callable[..., list[Any]], *,
                 jobs: int, scheduler: str | None = None) -> Iterator[list[Any]]:
    """Each unit's records as it finishes, computed on Dask by ``run`` (the experiment's
    ``run_world``, a top-level function, so it pickles by reference; passed in so this
    module does not import the experiment that imports it).

    Use inside ``contextlib.closing``: closing (or Ctrl-C) cancels what has not finished
    and, for a local cluster, stops its workers, so nothing keeps running behind the caller.
    """
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError as exc:
        raise ImportError(f"{_INSTALL_HINT} ({exc})") from None
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=max(1, jobs), threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None, silence_logs=40)
        client = Client(cluster)
    else:
        client = Client(scheduler)
    futures = []
    try:
        shared = client.scatter(settings, broadcast=True)
        futures = [client.submit(_work, task, shared, run, pure=False) for task in payload]
        for future in as_completed(futures):
            yield future.result()
    finally:
        client.cancel(futures)
        client.close()
        if cluster is not None:
            cluster.close()
