"""Experiment records: one JSON line per (world, algorithm), the contract between runners.

The in-process experiment runner and the ROS coordinator both write :class:`Record` lines
through :class:`RecordWriter`, so the plots and the report never care which transport
produced a result. The file is append-only and flushed after every write: a crash or
Ctrl-C loses nothing already written, and the only damage a crash can do (a truncated
last line) is repaired when the file is reopened for resuming. A CSV copy with the same
stem is regenerated on close for spreadsheet users.

A record may be written twice: the ROS coordinator writes each run's record as soon as the
run ends and, when the oracle's optimum arrives later, appends the same record again with
the optimum attached. Every line is a whole record, so the file is valid JSONL however a
crash cuts it; readers keep the *last* line of each (world, algorithm) key, in the order
the keys first appear (:func:`latest`).
"""

from __future__ import annotations

import csv
import json
import math
import os
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Iterable

from gaca_ros.core.metrics import percent_optimality
from gaca_ros.core.simulator import RunResult
from gaca_ros.core.world import World
from gaca_ros.service import InputError, parse_label


class RecordError(InputError):
    """A results file or record is malformed; the message names the file and line."""


@dataclass
class Record:
    """The outcome of one algorithm on one world, with the oracle's optimum attached.

    ``percent_optimality`` is set only when the optimum is *proven* (``proven``) and the run
    produced a valid allocation; an unproven optimum would make the metric meaningless, so
    such records keep ``percent_optimality = None`` and summaries count them as excluded.
    """

    world: str
    algorithm: str
    agents: int
    tasks: int
    side: float | None = None
    cost: float | None = None
    routes: list[list[int]] = field(default_factory=list)
    optimum: float | None = None
    proven: bool = False
    percent_optimality: float | None = None
    iterations: int | None = None
    converged: bool = False
    seconds: float = 0.0
    refine: bool = False
    transport: str = "inproc"
    topology: str = "full"
    loss: float = 0.0
    cbba_score: str | None = None
    reason: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def key(self) -> tuple[str, str]:
        """What a resumed run checks to skip work: (world name, algorithm label)."""
        return (self.world, self.algorithm)

    def to_json(self) -> dict[str, Any]:
        """The JSON line's object; floats rounded so files diff cleanly across machines."""
        out = asdict(self)
        for name in ("cost", "optimum", "percent_optimality"):
            if out[name] is not None:
                out[name] = round(out[name], 9)
        out["seconds"] = round(out["seconds"], 6)
        return out

    @classmethod
    def from_json(cls, data: Any) -> Record:
        """Inverse of :meth:`to_json`; unknown keys are kept in ``extra``, never dropped."""
        if not isinstance(data, dict):
            raise RecordError("a record must be a JSON object")
        missing = [k for k in ("world", "algorithm", "agents", "tasks") if k not in data]
        if missing:
            raise RecordError(f"record lacks field(s) {', '.join(missing)}")
        known = {f.name for f in fields(cls)}
        values = {k: v for k, v in data.items() if k in known}
        extra = dict(values.pop("extra", None) or {})
        extra.update({k: v for k, v in data.items() if k not in known})
        return cls(**values, extra=extra)


def record_from_run(
    world: World,
    run: RunResult,
    label: str,
    *,
    optimum: float | None,
    proven: bool,
    transport: str = "inproc",
    topology: str = "full",
    loss: float = 0.0,
) -> Record:
    """Turn one run of ``label`` (canonical, see ``solve.algorithm_label``) and the world's
    oracle result into a record.

    ``topology`` is recorded as ``comm`` when the world carries its own edges, because
    those override any named topology (see ``core.topology.world_adjacency``).
    """
    extra = {k: v for k, v in run.extra.items() if k != "cbba_score"}
    record = Record(
        world=world.name, algorithm=label,
        agents=world.n_agents, tasks=world.n_tasks, side=world.side, cost=run.cost,
        routes=[list(map(int, r)) for r in run.routes], iterations=run.iterations,
        converged=run.converged, seconds=run.seconds, refine=run.refine, transport=transport,
        topology="comm" if world.comm is not None else topology, loss=loss,
        cbba_score=parse_label(label).score, reason=run.reason, extra=extra)
    return with_optimum(record, optimum, proven=proven)


def with_optimum(record: Record, optimum: float | None, *, proven: bool) -> Record:
    """``record`` with the world's optimum attached (percent optimality when proven)."""
    percent = None
    if proven and optimum is not None and record.cost is not None:
        value = percent_optimality(record.cost, optimum)
        percent = value if math.isfinite(value) else None
    return replace(record, optimum=optimum, proven=proven, percent_optimality=percent)


def latest(records: Iterable[Record]) -> list[Record]:
    """One record per (world, algorithm) key: the last one, at the place of the first (a
    record written again with its optimum replaces the one written before the optimum)."""
    by_key: dict[tuple[str, str], Record] = {}
    for record in records:
        by_key[record.key] = record  # re-assigning keeps the key's first position
    return list(by_key.values())


def _parse(data: bytes, source: str) -> tuple[list[Record], int]:
    """Records of a JSONL file (:func:`latest`) and the byte offset where the intact part
    ends.

    Only the last line may be broken (a crash mid-write); a broken line elsewhere means the
    file is not ours or was edited, which is an error rather than something to skip.
    """
    records: list[Record] = []
    lines = data.split(b"\n")
    offset = 0
    for number, line in enumerate(lines, start=1):
        end = offset + len(line) + (number < len(lines))
        if line.strip():
            try:
                records.append(Record.from_json(json.loads(line)))
            except (ValueError, TypeError) as exc:
                if number >= len(lines) - (data.endswith(b"\n")):
                    return latest(records), offset
                raise RecordError(f"{source}:{number}: not a record ({exc})") from None
        offset = end
    return latest(records), offset


def read_records(path: str | Path) -> list[Record]:
    """All records of a results file (the last line of each key, see :func:`latest`),
    ignoring a truncated last line (the file is untouched)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise RecordError(f"{path}: cannot read ({exc.strerror})") from None
    return _parse(data, str(path))[0]


def csv_path(path: str | Path) -> Path:
    """Where the CSV copy of a results file lives: same stem, ``.csv``."""
    return Path(path).with_suffix(".csv")


def _csv_cell(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, (list, dict, bool)):
        return json.dumps(value)
    return value


def write_csv(records: Iterable[Record], path: str | Path) -> None:
    """Write records as CSV (routes and extra JSON-encoded), atomically via a temp file."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    names = [f.name for f in fields(Record)]
    with tmp.open("w", newline="", encoding="utf-8") as fh:
        out = csv.writer(fh)
        out.writerow(names)
        for record in records:
            row = record.to_json()
            out.writerow([_csv_cell(row[n]) for n in names])
    os.replace(tmp, path)


class RecordWriter:
    """Append records to a JSONL results file, resuming whatever it already holds.

    Opening repairs a truncated last line left by a crash, so the next append starts on a
    fresh line. Every :meth:`write` is flushed at once; a record whose key is already in
    the file replaces it in :attr:`records` (see :func:`latest`). :meth:`close` (or leaving
    the ``with`` block, also on Ctrl-C) regenerates the CSV copy from :attr:`records`.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        data = self.path.read_bytes() if self.path.exists() else b""
        self.records, intact = _parse(data, str(self.path))
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = self.path.open("ab")
        if intact < len(data):
            self._fh.truncate(intact)
        elif data and not data.endswith(b"\n"):
            self._fh.write(b"\n")
        self._fh.flush()

    def write(self, records: Iterable[Record]) -> None:
        """Append records in one flushed write, so a world's records land together."""
        batch = list(records)
        self._fh.write(b"".join(json.dumps(r.to_json()).encode() + b"\n" for r in batch))
        self._fh.flush()
        self.records = latest([*self.records, *batch])

    def close(self) -> None:
        if self._fh.closed:
            return
        self._fh.close()
        write_csv(self.records, csv_path(self.path))

    def __enter__(self) -> RecordWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
