"""Records: JSON round trip, labels, resume keys, crash repair and the CSV copy."""

from __future__ import annotations

import csv
import json

import pytest

from gaca_ros.core.simulator import RunResult
from gaca_ros.core.world import make_world
from gaca_ros.lab.records import (Record, RecordError, RecordWriter, csv_path, read_records,
                                  record_from_run)
from gaca_ros.service import InputError, LabelParts, algorithm_label, parse_label


def sample(world: str = "w0", label: str = "gaca", **changes) -> Record:
    values = dict(world=world, algorithm=label, agents=2, tasks=3, side=10.0, cost=12.5,
                  routes=[[0, 2], [1]], optimum=12.0, proven=True, percent_optimality=96.0,
                  iterations=4, converged=True, seconds=0.01, extra={"messages": 7})
    values.update(changes)
    return Record(**values)


def test_json_round_trip_keeps_every_field():
    record = sample(cbba_score=None, reason="because", topology="ring", loss=0.1)
    assert Record.from_json(json.loads(json.dumps(record.to_json()))) == record


def test_unknown_keys_land_in_extra_instead_of_being_dropped():
    data = {**sample().to_json(), "bytes": 99}
    assert Record.from_json(data).extra == {"messages": 7, "bytes": 99}


def test_from_json_rejects_a_record_without_identity():
    with pytest.raises(RecordError, match="world"):
        Record.from_json({"algorithm": "gaca", "agents": 1, "tasks": 1})


@pytest.mark.parametrize("parts, label", [
    (("gaca", False, None), "gaca"),
    (("gaca", True, None), "gaca+refine"),
    (("cbba", False, "minsum"), "cbba-minsum"),
    (("cbba", True, "discounted"), "cbba-discounted+refine"),
    (("milp", True, None), "milp"),
    (("gaca", False, None, True), "gaca+exchange"),
    (("gaca", True, None, True), "gaca+exchange+refine"),
    (("cbba", True, "minsum", True), "cbba-minsum+exchange+refine"),
    (("milp", True, None, True), "milp"),
])
def test_labels(parts, label):
    assert algorithm_label(*parts) == label


@pytest.mark.parametrize("label, parts", [
    ("gaca+refine", ("gaca", True, None, False)),
    ("cbba-discounted", ("cbba", False, "discounted", False)),
    ("cbba", ("cbba", False, None, False)),
    ("milp", ("milp", False, None, False)),
    ("gaca+exchange", ("gaca", False, None, True)),
    ("gaca+exchange+refine", ("gaca", True, None, True)),
    ("cbba-discounted+exchange+refine", ("cbba", True, "discounted", True)),
])
def test_parse_label_inverts_algorithm_label(label, parts):
    assert parse_label(label) == LabelParts(*parts)


@pytest.mark.parametrize("label", ["cbba-greedy", "milp+refine", "gaca-minsum", "", "nope",
                                   "milp+exchange", "gaca+refine+exchange", "gaca+exchange+"])
def test_parse_label_rejects_unknown_labels(label):
    with pytest.raises(InputError, match="unknown algorithm label"):
        parse_label(label)


def test_writer_appends_and_resumes(tmp_path):
    path = tmp_path / "r.jsonl"
    with RecordWriter(path) as writer:
        writer.write([sample("w0"), sample("w0", "milp")])
    with RecordWriter(path) as writer:
        assert {r.key for r in writer.records} == {("w0", "gaca"), ("w0", "milp")}
        writer.write([sample("w1")])
    assert [r.key for r in read_records(path)] == [("w0", "gaca"), ("w0", "milp"),
                                                   ("w1", "gaca")]


def test_each_write_is_on_disk_before_close(tmp_path):
    path = tmp_path / "r.jsonl"
    writer = RecordWriter(path)
    writer.write([sample()])
    assert read_records(path) == [sample()]
    writer.close()


def test_truncated_last_line_is_ignored_then_repaired(tmp_path):
    path = tmp_path / "r.jsonl"
    with RecordWriter(path) as writer:
        writer.write([sample("w0"), sample("w1")])
    line = json.dumps(sample("w2").to_json())
    with path.open("a") as fh:
        fh.write(line[: len(line) // 2])  # a crash mid-write
    assert [r.world for r in read_records(path)] == ["w0", "w1"]
    with RecordWriter(path) as writer:
        assert {r.world for r in writer.records} == {"w0", "w1"}
        writer.write([sample("w2")])
    assert [r.world for r in read_records(path)] == ["w0", "w1", "w2"]
    assert path.read_text().endswith("}\n")


def test_intact_last_line_without_newline_is_kept(tmp_path):
    path = tmp_path / "r.jsonl"
    path.write_text(json.dumps(sample("w0").to_json()))
    with RecordWriter(path) as writer:
        writer.write([sample("w1")])
    assert [r.world for r in read_records(path)] == ["w0", "w1"]


def test_broken_line_before_the_end_is_an_error(tmp_path):
    path = tmp_path / "r.jsonl"
    path.write_text("not json\n" + json.dumps(sample().to_json()) + "\n")
    with pytest.raises(RecordError, match=r"r.jsonl:1"):
        read_records(path)
    with pytest.raises(RecordError):
        RecordWriter(path)


def test_close_writes_the_csv_copy(tmp_path):
    path = tmp_path / "r.jsonl"
    with RecordWriter(path) as writer:
        writer.write([sample("w0"), sample("w1", cost=None, percent_optimality=None)])
    with csv_path(path).open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [row["world"] for row in rows] == ["w0", "w1"]
    assert json.loads(rows[0]["routes"]) == [[0, 2], [1]]
    assert rows[1]["cost"] == "" and rows[0]["proven"] == "true"


def test_record_from_run_attaches_the_optimum_only_when_proven():
    world = make_world([[0, 0], [5, 5]], [[1, 0], [2, 0], [5, 6]], name="w", side=10.0)
    run = RunResult("w", "cbba", 8.0, [[0, 1], [2]], 3, True, 0.1,
                    extra={"cbba_score": "discounted", "messages": 5})
    proven = record_from_run(world, run, "cbba-discounted", optimum=6.0, proven=True)
    assert proven.algorithm == "cbba-discounted" and proven.cbba_score == "discounted"
    assert proven.percent_optimality == pytest.approx(75.0)
    assert proven.extra == {"messages": 5}
    unproven = record_from_run(world, run, "cbba-discounted", optimum=6.0, proven=False)
    assert unproven.percent_optimality is None and unproven.optimum == 6.0


def test_record_from_run_names_world_edges_as_the_topology():
    world = make_world([[0, 0], [5, 5]], [[1, 0]], name="w", comm=[[0, 1]])
    run = RunResult("w", "gaca", None, [[], []], 9, False, 0.1, reason="stuck")
    record = record_from_run(world, run, "gaca", optimum=1.0, proven=True, topology="line")
    assert (record.topology, record.percent_optimality) == ("comm", None)
    assert record.reason == "stuck"


def test_a_record_written_again_replaces_the_first_in_place(tmp_path):
    """The coordinator writes a run's record at once and again with the optimum: readers,
    resume and the writer keep the last line of each key, at the first line's place."""
    path = tmp_path / "r.jsonl"
    with RecordWriter(path) as writer:
        writer.write([sample("w0", optimum=None), sample("w1", optimum=None)])
        writer.write([sample("w0", optimum=1.0, proven=True)])
        assert [(r.world, r.optimum) for r in writer.records] == [("w0", 1.0), ("w1", None)]
    assert len(path.read_text().splitlines()) == 3
    assert [(r.world, r.optimum) for r in read_records(path)] == [("w0", 1.0), ("w1", None)]
    with RecordWriter(path) as writer:
        assert [(r.world, r.optimum) for r in writer.records] == [("w0", 1.0), ("w1", None)]
    with csv_path(path).open(newline="") as fh:
        assert len(fh.read().splitlines()) == 3  # header and one row per key
