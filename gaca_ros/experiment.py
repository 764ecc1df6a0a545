"""In-process experiments: many worlds x several algorithms + the MILP oracle, in parallel.

One unit of work is one world with all of its algorithms, so the oracle's optimum can be
attached to every record of that world without a second pass. Workers are spawned once
(``multiprocessing``, spawn context, top-level functions only), get the run settings once
through their initializer and then receive only small world dicts in chunks; records are
written by the parent as they arrive, so an interrupted run keeps every finished world and
a re-run skips it.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import re
import signal
import sys
import time
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator, Sequence, TextIO

from gaca_ros.cli.solve import add_run_arguments, solve_world
from gaca_ros.core.generate import paper_worlds, random_world, variety_worlds
from gaca_ros.core.simulator import RunResult
from gaca_ros.core.world import World, make_world, world_from_dict
from gaca_ros.records import (ORACLE, Record, RecordWriter, algorithm_label, parse_label,
                              record_from_run)

#: World sources of ``--protocol``.
PROTOCOLS = ("paper", "variety")
#: (optimum, proven) of a world, carried over from an earlier run when resuming.
Optimum = tuple[float | None, bool]
#: One unit of work: a world, the labels still missing for it and a known optimum.
WorldTask = tuple[World, tuple[str, ...], Optimum | None]

_PAPER_NAME = re.compile(r"paper-a(\d+)-(\d+)")
_VARIETY_NAME = re.compile(r"variety-a(\d+)-t(\d+)-(\d+)")


def run_settings(args: argparse.Namespace | None = None, **overrides: Any) -> argparse.Namespace:
    """The options of ``cli.solve.add_run_arguments`` alone, defaults filled in.

    Workers receive exactly this (small, picklable) namespace, not the whole command line,
    and library callers and tests get the CLI's defaults without parsing a command line.
    """
    parser = argparse.ArgumentParser(add_help=False)
    add_run_arguments(parser)
    values = vars(parser.parse_args([]))
    if args is not None:
        values = {k: getattr(args, k, v) for k, v in values.items()}
    unknown = set(overrides) - set(values)
    if unknown:
        raise TypeError(f"unknown run setting(s): {', '.join(sorted(unknown))}")
    return argparse.Namespace(**{**values, **overrides})


def parse_algorithms(text: str, settings: argparse.Namespace) -> tuple[str, ...]:
    """Canonical labels of a comma-separated list, deduplicated, the oracle last.

    A bare ``cbba`` takes ``--cbba-score`` and ``--refine`` refines every label, so the
    options mean the same as in ``gaca solve``. The oracle always runs: it supplies the
    optimum that percent optimality needs.
    """
    labels: list[str] = []
    for item in filter(None, (part.strip() for part in text.split(","))):
        algorithm, refine, score = parse_label(item)
        label = algorithm_label(algorithm, refine or settings.refine,
                                score or settings.cbba_score)
        if label not in labels and label != ORACLE:
            labels.append(label)
    return (*labels, ORACLE)


def protocol_worlds(protocol: str, *, per_size: int = 20, per_cell: int = 5,
                    seed: int = 0) -> list[World]:
    """The worlds of ``--protocol``: ``paper`` (5/10/15/20 agents) or ``variety`` (grid)."""
    if protocol == "paper":
        return list(paper_worlds(per_size, seed=seed))
    if protocol == "variety":
        return list(variety_worlds(per_cell, seed=seed))
    raise ValueError(f"unknown protocol '{protocol}'; choose from {', '.join(PROTOCOLS)}")


def regenerate_world(name: str, seed: int = 0) -> World | None:
    """Rebuild a protocol world from its name (see ``core.generate``), else ``None``.

    Results files hold routes, not coordinates; this lets the plots draw a world again.
    Callers should check the result against a recorded cost, since ``seed`` is not stored.
    """
    if match := _PAPER_NAME.fullmatch(name):
        agents, index = map(int, match.groups())
        return random_world(agents, seed=seed, index=index, name=name)
    if match := _VARIETY_NAME.fullmatch(name):
        agents, tasks, index = map(int, match.groups())
        return random_world(agents, tasks, seed=seed, index=index, name=name)
    return None


def solve_label(world: World, label: str, settings: argparse.Namespace) -> RunResult:
    """Run one labelled algorithm on ``world`` through ``cli.solve.solve_world``."""
    algorithm, refine, score = parse_label(label)
    options = argparse.Namespace(**{**vars(settings), "refine": refine,
                                    "cbba_score": score or settings.cbba_score})
    return solve_world(world, algorithm, options)


def oracle_optimum(run: RunResult) -> Optimum:
    """(cost, proven) of an oracle run; proven only when the solver closed the gap."""
    return run.cost, bool(run.extra.get("optimal")) and run.cost is not None


def run_world(world: World, labels: Sequence[str], settings: argparse.Namespace,
              known: Optimum | None = None) -> list[Record]:
    """Records for ``labels`` on ``world``, each carrying the world's oracle optimum.

    The optimum comes from the oracle when it is among ``labels``, otherwise from ``known``
    (a resumed world whose oracle record already exists). A label whose algorithm raises
    aborts the world with the world and label named: that is a bug, not a result.
    """
    runs: list[RunResult] = []
    for label in labels:
        try:
            runs.append(solve_label(world, label, settings))
        except Exception as exc:
            raise RuntimeError(f"{label} failed on world '{world.name}': {exc!r}") from exc
    oracle = next((run for label, run in zip(labels, runs) if label == ORACLE), None)
    optimum, proven = oracle_optimum(oracle) if oracle else (known or (None, False))
    records = [record_for(world, run, optimum, proven, settings) for run in runs]
    for label, record in zip(labels, records):
        if record.algorithm != label:
            raise RuntimeError(f"{label} run on world '{world.name}' came back as "
                               f"'{record.algorithm}'; resuming would not find it")
    return records


def record_for(world: World, run: RunResult, optimum: float | None, proven: bool,
               settings: argparse.Namespace) -> Record:
    """The in-process record of one run (transport, topology and loss from ``settings``)."""
    return record_from_run(world, run, optimum=optimum, proven=proven, transport="inproc",
                           topology=settings.topology, loss=settings.loss)


def pending_work(worlds: Iterable[World], labels: Sequence[str],
                 done: Iterable[Record]) -> list[WorldTask]:
    """What is left to run: per world, the missing labels and any known optimum.

    Largest worlds come first (longest-processing-time order), so the last chunks are the
    quick ones and no worker idles at the end of a long run.
    """
    finished: dict[str, set[str]] = {}
    optima: dict[str, Optimum] = {}
    for record in done:
        finished.setdefault(record.world, set()).add(record.algorithm)
        if record.algorithm == ORACLE:
            optima[record.world] = (record.optimum, record.proven)
    work = []
    for world in worlds:
        missing = tuple(x for x in labels if x not in finished.get(world.name, ()))
        if missing:
            work.append((world, missing, optima.get(world.name)))
    return sorted(work, key=lambda t: (t[0].n_tasks, t[0].n_agents), reverse=True)


def preflight(labels: Sequence[str], settings: argparse.Namespace) -> None:
    """Run every label on a tiny world first, so a missing module, solver or a bad option is
    a usage error before any output exists rather than a crash an hour into a run."""
    world = make_world([[0.0, 0.0], [4.0, 0.0]], [[1.0, 1.0], [3.0, 1.0], [2.0, 3.0]],
                       name="preflight")
    for label in labels:
        try:
            solve_label(world, label, settings)
        except (ImportError, ValueError, OSError) as exc:  # missing piece or bad option
            raise ValueError(f"{label} cannot run: {exc}") from None
        except Exception as exc:  # the algorithm itself is broken
            raise RuntimeError(f"{label} fails on a 2-robot world: {exc!r}") from exc


# Worker side. Module-level state is set once per worker process by the initializer.
_SETTINGS: argparse.Namespace | None = None


def _init_worker(settings: argparse.Namespace) -> None:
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


def run_pending(work: Sequence[WorldTask], settings: argparse.Namespace,
                jobs: int) -> Iterator[list[Record]]:
    """Each world's records as it finishes (any order), in ``jobs`` processes.

    Use inside ``contextlib.closing`` so an interruption terminates the workers at once.
    """
    if jobs <= 1 or len(work) <= 1:
        for world, labels, known in work:
            yield run_world(world, labels, settings, known)
        return
    payload = [(world.to_dict(), labels, known) for world, labels, known in work]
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
                   settings: argparse.Namespace | None = None, jobs: int | None = None,
                   progress: TextIO | None = None) -> ExperimentOutcome:
    """Run ``labels`` on every world not yet in ``out`` and append their records.

    ``labels`` should end with the oracle (see :func:`parse_algorithms`) unless the output
    already holds every world's oracle record. ``jobs`` defaults to :func:`default_jobs`.
    """
    settings = run_settings() if settings is None else settings
    jobs = default_jobs() if jobs is None else jobs
    with RecordWriter(out) as writer:
        work = pending_work(worlds, labels, writer.records)
        bar = Progress(len(work), skipped=len(worlds) - len(work), stream=progress)
        try:
            with closing(run_pending(work, settings, jobs)) as results:
                for records in results:
                    writer.write(records)
                    bar.advance()
        finally:
            bar.close()
        return ExperimentOutcome(list(writer.records), bar.done, bar.skipped)
