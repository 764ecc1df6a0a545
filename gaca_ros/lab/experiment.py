"""In-process experiments: many worlds x several algorithms + the MILP oracle, in parallel.

One unit of work is one world with all of its algorithms, so the oracle's optimum can be
attached to every record of that world without a second pass. Workers are spawned once
(``multiprocessing``, spawn context, top-level functions only), get the run settings once
through their initializer and then receive only small world dicts in chunks; records are
written by the parent as they arrive, so an interrupted run keeps every finished world and
a re-run skips it.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import time
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Generator, Iterable, Sequence, TextIO

from gaca_ros.core.simulator import RunResult
from gaca_ros.core.world import World, world_from_dict
from gaca_ros.lab.records import Record, RecordWriter, record_from_run
from gaca_ros.service import ORACLE_LABEL, RunSettings, resolve_label, solve_world

#: (optimum, proven) of a world, carried over from an earlier run when resuming.
Optimum = tuple[float | None, bool]
#: One unit of work: a world, the labels still missing for it and a known optimum.
WorldTask = tuple[World, tuple[str, ...], Optimum | None]



def parse_algorithms(text: str, settings: RunSettings) -> tuple[str, ...]:
    """Canonical labels of a comma-separated list, deduplicated, the oracle last.

    Each label is resolved under ``settings`` (``solve.resolve_label``), so the options mean
    the same as in ``gaca solve``. The oracle always runs: it supplies the optimum that
    percent optimality needs.
    """
    labels: list[str] = []
    for item in filter(None, (part.strip() for part in text.split(","))):
        label = resolve_label(item, settings)
        if label not in labels and label != ORACLE_LABEL:
            labels.append(label)
    return (*labels, ORACLE_LABEL)


def oracle_optimum(run: RunResult) -> Optimum:
    """(cost, proven) of an oracle run; proven only when the solver closed the gap."""
    return run.cost, bool(run.extra.get("optimal")) and run.cost is not None


def run_world(world: World, labels: Sequence[str], settings: RunSettings,
              known: Optimum | None = None) -> list[Record]:
    """Records for ``labels`` on ``world``, each carrying the world's oracle optimum.

    The optimum comes from the oracle when it is among ``labels``, otherwise from ``known``
    (a resumed world whose oracle record already exists). A label whose algorithm raises
    aborts the world with the world and label named: that is a bug, not a result.
    """
    runs: list[RunResult] = []
    for label in labels:
        try:
            runs.append(solve_world(world, label, settings))
        except Exception as exc:
            raise RuntimeError(f"{label} failed on world '{world.name}': {exc!r}") from exc
    oracle = next((run for label, run in zip(labels, runs) if label == ORACLE_LABEL), None)
    optimum, proven = oracle_optimum(oracle) if oracle else (known or (None, False))
    return [record_from_run(world, run, label, optimum=optimum, proven=proven,
                            transport="inproc", topology=settings.topology, loss=settings.loss)
            for label, run in zip(labels, runs)]


def pending_work(worlds: Iterable[World], labels: Sequence[str],
                 done: Iterable[Record]) -> list[WorldTask]:
    """What is left to run: per world, the missing labels and any known optimum.

    Largest worlds come first (longest-processing-time order), so the last chunks are the
    quick ones and no worker idles at the end of a long run.
    """
    done = list(done)
    finished = {record.key for record in done}
    optima = {r.world: (r.optimum, r.proven) for r in done if r.algorithm == ORACLE_LABEL}
    work = []
    for world in worlds:
        missing = tuple(x for x in labels if (world.name, x) not in finished)
        if missing:
            work.append((world, missing, optima.get(world.name)))
    return sorted(work, key=lambda t: (t[0].n_tasks, t[0].n_agents), reverse=True)


# Worker side. Module-level state is set once per worker process by the initializer.
_SETTINGS: RunSettings | None = None


def _init_worker(settings: RunSettings) -> None:
    """Workers ignore Ctrl-C: the parent alone decides to stop and terminates them, so a
    half-interrupted solver can never hand back a result that would then be recorded."""
    global _SETTINGS
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _SETTINGS = settings


def _work(task: tuple[dict[str, Any], tuple[str, ...], Optimum | None]) -> list[Record]:
    world, labels, known = task
    assert _SETTINGS is not None, "worker used without _init_worker"
    return run_world(world_from_dict(world), labels, _SETTINGS, known)


def default_jobs() -> int:
    """Worker count when none is given: every core this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _chunksize(n_tasks: int, jobs: int) -> int:
    """Small chunks: a world takes far longer than its messages, and a big chunk would lose
    more finished worlds on Ctrl-C and delay the progress bar."""
    return max(1, min(4, n_tasks // (jobs * 32)))


#: Where work units run: worker processes on this machine, or a Dask cluster.
EXECUTORS = ("process", "dask")


def run_pending(work: Sequence[WorldTask], settings: RunSettings, jobs: int, *,
                executor: str = "process", scheduler: str | None = None
                ) -> Generator[list[Record], None, None]:
    """Each world's records as it finishes (any order), in ``jobs`` processes or on Dask
    (``executor="dask"``: a local cluster of ``jobs`` workers, or the cluster at
    ``scheduler``; see ``gaca_ros.lab.dask_executor``).

    Use inside ``contextlib.closing`` so an interruption terminates the workers at once.
    """
    if executor not in EXECUTORS:
        raise ValueError(f"unknown executor '{executor}'; choose from {', '.join(EXECUTORS)}")
    payload = [(world.to_dict(), labels, known) for world, labels, known in work]
    if executor == "dask":
        from gaca_ros.lab.dask_executor import dask_results

        yield from dask_results(payload, settings, run_world, jobs=jobs, scheduler=scheduler)
        return
    if jobs <= 1 or len(work) <= 1:
        for world, labels, known in work:
            yield run_world(world, labels, settings, known)
        return
    context = multiprocessing.get_context("spawn")
    with context.Pool(min(jobs, len(work)), initializer=_init_worker,
                      initargs=(settings,)) as pool:  # leaving the block terminates workers
        yield from pool.imap_unordered(_work, payload, _chunksize(len(work), jobs))


def _clock(seconds: float) -> str:
    minutes, secs = divmod(int(seconds), 60)
    return f"{minutes // 60}:{minutes % 60:02d}:{secs:02d}"


class Progress:
    """A one-line progress bar on a terminal; on anything else a line per tenth of the work
    and a final one, so logs and CI output stay readable yet show a long run is alive."""

    width = 30

    def __init__(self, total: int, *, skipped: int = 0, stream: TextIO | None = None,
                 title: str = "experiment") -> None:
        self.stream = sys.stderr if stream is None else stream
        self.live = self.stream.isatty()
        self.total, self.skipped, self.title, self.done = total, skipped, title, 0
        self.started = self._drawn = time.monotonic()

    def advance(self, count: int = 1) -> None:
        self.done += count
        now = time.monotonic()
        if self.live and (now - self._drawn >= 0.2 or self.done == self.total):
            self._drawn = now
            self.stream.write("\r" + self.line(now - self.started))
            self.stream.flush()
        elif not self.live and self.done < self.total and \
                self.done * 10 // self.total > (self.done - count) * 10 // self.total:
            self.stream.write(self.line(now - self.started).rstrip() + "\n")
            self.stream.flush()

    def line(self, elapsed: float) -> str:
        """The bar: worlds done, share, rate and estimated time left."""
        share = self.done / self.total if self.total else 1.0
        filled = int(share * self.width)
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = _clock((self.total - self.done) / rate) if rate > 0 else "?"
        return (f"{self.title} [{'#' * filled}{'.' * (self.width - filled)}] "
                f"{self.done}/{self.total} worlds {share:4.0%} {rate:5.2f}/s ETA {eta}  ")

    def close(self) -> None:
        elapsed = time.monotonic() - self.started
        prefix = "\r\033[K" if self.live else ""
        self.stream.write(f"{prefix}{self.title}: {self.done}/{self.total} worlds run, "
                          f"{self.skipped} already in the output, in {_clock(elapsed)}\n")
        self.stream.flush()


@dataclass(frozen=True)
class ExperimentOutcome:
    """What a finished experiment leaves: every record in the output and the work counts."""

    records: list[Record]
    ran: int
    skipped: int


def run_experiment(worlds: Sequence[World], labels: Sequence[str], out: str | Path, *,
                   settings: RunSettings | None = None, jobs: int | None = None,
                   progress: TextIO | None = None, executor: str = "process",
                   scheduler: str | None = None) -> ExperimentOutcome:
    """Run ``labels`` on every world not yet in ``out`` and append their records.

    ``labels`` should end with the oracle (see :func:`parse_algorithms`) unless the output
    already holds every world's oracle record. ``jobs`` defaults to :func:`default_jobs`;
    ``executor`` and ``scheduler`` say where the work runs (:func:`run_pending`).
    """
    settings = RunSettings() if settings is None else settings
    jobs = default_jobs() if jobs is None else jobs
    with RecordWriter(out) as writer:
        work = pending_work(worlds, labels, writer.records)
        bar = Progress(len(work), skipped=len(worlds) - len(work), stream=progress)
        try:
            with closing(run_pending(work, settings, jobs, executor=executor,
                                     scheduler=scheduler)) as results:
                for records in results:
                    writer.write(records)
                    bar.advance()
        finally:
            bar.close()
        return ExperimentOutcome(list(writer.records), bar.done, bar.skipped)
