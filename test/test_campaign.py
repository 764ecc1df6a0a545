"""The coordinator's campaign without ROS: jobs, verdicts, oracle optima, records, limits."""

from __future__ import annotations

import dataclasses

import pytest

from gaca_ros.wire import codec
from gaca_ros.lab.campaign import Campaign, Traffic, job_run
from gaca_ros.wire.codec import CodecError, OracleMessage, ResultMessage
from gaca_ros.core.generate import random_world
from gaca_ros.core.simulator import simulate
from gaca_ros.lab.records import Record
from gaca_ros.service import InputError, RunSettings

WORLDS = [random_world(3, 7, seed=5, index=k, name=f"w{k}") for k in range(2)]


def campaign(labels=("gaca", "milp"), done=(), **kwargs) -> Campaign:
    return Campaign(WORLDS, labels, list(done), settings=RunSettings(), run_id="t",
                    use_oracle=True, **kwargs)


def robot_results(job, *, seed_run=None) -> list[ResultMessage]:
    """What the robots of ``job`` would report: the in-process run of the same world."""
    run = seed_run or simulate(job.world, job.message.algorithm, options=job.message.options)
    owners = [-1] * job.world.n_tasks
    for robot, route in enumerate(run.routes):
        for task in route:
            owners[task] = robot
    return [ResultMessage(job.message.world_id, robot, tuple(route), run.iterations,
                          run.iterations, run.converged, 0.0, tuple(owners))
            for robot, route in enumerate(run.routes)]


def run_job(c: Campaign, job) -> None:
    """Publish ``job`` at 0 s, file every robot's result at 1 s and close it."""
    job.published = 0.0
    for result in robot_results(job):
        c.add_result(result, 1.0)
    c.finish(job, 1.0)


def test_a_campaign_gives_the_in_process_verdict_and_records_with_the_optimum():
    c = campaign()
    assert [job.label for job in c.jobs] == ["gaca", "gaca"]
    job = c.next_job()
    job.published = 0.0
    for result in robot_results(job):
        assert c.add_result(result, 1.0) is job
    assert job.complete
    run = c.finish(job, 1.0)
    inproc = simulate(job.world, "gaca")
    assert (run.converged, run.routes, run.iterations) == (True, inproc.routes,
                                                           inproc.iterations)
    assert run.cost == pytest.approx(inproc.cost)
    (early,) = c.ready_records()  # written at once, before the oracle's optimum
    assert [(r.algorithm, r.optimum, r.proven) for r in early] == [("gaca", None, False)]
    assert c.ready_records() == []
    c.add_oracle(OracleMessage("t:0:gaca", "w0", 10.0, True, 0.0,
                               tuple(map(tuple, inproc.routes)), 0.5, "cbc"))
    (records,) = c.ready_records()  # the same record again, with the optimum, and milp's
    assert [r.algorithm for r in records] == ["gaca", "milp"]
    assert all(r.transport == "ros" and r.optimum == 10.0 and r.proven for r in records)
    assert records[0].percent_optimality is not None and c.ready_records() == []
    assert not c.done
    assert c.progress(job).startswith(f"[1/2] w0 gaca: cost {run.cost:.3f}")
    summary = c.summary(seconds=2.0)
    assert (summary["jobs"], summary["records"], summary["failed"]) == (2, 2, 0)


def test_a_recorded_world_is_not_run_again_and_its_optimum_is_reused():
    done = [Record("w0", "gaca", 3, 7), Record("w0", "milp", 3, 7, optimum=9.0, proven=True)]
    c = campaign(("gaca", "cbba-minsum", "milp"), done)
    assert [(j.world.name, j.label) for j in c.jobs] == [
        ("w0", "cbba-minsum"), ("w1", "gaca"), ("w1", "cbba-minsum")]
    assert c.jobs[0].message.options == {"score": "minsum"} and not c.jobs[0].message.oracle
    assert c.jobs[1].message.oracle


def test_labels_set_refine_and_exchange_on_the_published_world():
    c = campaign(("gaca+refine", "milp"))
    assert c.jobs[0].message.refine and c.jobs[0].message.label == "gaca+refine"
    c = campaign(("cbba-minsum+exchange", "milp"))
    assert c.jobs[0].message.options == {"score": "minsum", "exchange": True}
    with pytest.raises(InputError, match="unknown algorithm label 'milp\\+exchange'"):
        campaign(("gaca", "milp+exchange"))


def test_only_the_oracle_among_centralized_solvers_runs_over_ros(monkeypatch):
    from gaca_ros import service as solve

    monkeypatch.setitem(solve.CENTRALIZED, "other", solve.CENTRALIZED["milp"])
    with pytest.raises(InputError, match="in-process only"):
        campaign(("gaca", "other", "milp"))


def test_results_over_max_message_bytes_are_refused():
    c = campaign(max_bytes=200)
    job = c.next_job()
    text = codec.encode_result(robot_results(job)[0], n_tasks=job.world.n_tasks)
    assert len(text) > 200
    with pytest.raises(CodecError) as exc:
        c.decode_result(text)
    assert exc.value.reason == "size"
    assert campaign().decode_result(text).robot == 0


def test_a_robot_that_lies_about_its_route_fails_the_verdict():
    c = campaign()
    job = c.next_job()
    job.published = 0.0
    results = robot_results(job)
    results[0] = dataclasses.replace(results[0], route=(*range(job.world.n_tasks), 0))
    for result in results:
        c.add_result(result, 1.0)
    run = job_run(job, seconds=1.0)
    assert not run.converged and run.cost is None and "assigned twice" in run.reason


def test_records_of_finished_jobs_come_out_before_the_optimum_and_once_with_it():
    """Two labels on one world: each job's record as its run ends, then both again with the
    optimum; a world whose oracle is given up keeps the records written without it."""
    c = campaign(("gaca", "cbba-minsum", "milp"))
    first, second = c.next_job(), c.next_job()
    assert (first.world.name, second.world.name) == ("w0", "w0")
    out = []
    for job in (first, second):
        run_job(c, job)
        out.extend(c.ready_records())
    assert [[r.algorithm for r in batch] for batch in out] == [["gaca"], ["cbba-minsum"]]
    c.add_oracle(OracleMessage("t:0:gaca", "w0", 10.0, True, 0.0,
                               tuple(map(tuple, first.run.routes)), 0.5, "cbc"))
    (batch,) = c.ready_records()
    assert [(r.algorithm, r.optimum) for r in batch] == [("gaca", 10.0), ("cbba-minsum", 10.0),
                                                         ("milp", 10.0)]
    assert c.summary(seconds=1.0)["records"] == 3  # each key once
    third = c.next_job()
    run_job(c, third)
    assert [r.world for batch in c.ready_records() for r in batch] == ["w1"]
    c.give_up_oracle()
    fourth = c.next_job()
    run_job(c, fourth)
    (last,) = c.ready_records()
    assert [(r.algorithm, r.optimum) for r in last] == [("cbba-minsum", None)]
    assert c.done and c.ready_records() == []


def test_a_resumed_world_gets_its_earlier_records_back_with_the_optimum():
    """A coordinator killed before the optimum arrived left records without it; the
    restarted one runs only the missing labels and writes the earlier records again with
    the optimum once the oracle answers."""
    done = [Record("w0", "gaca", 3, 7, cost=12.0), Record("w1", "gaca", 3, 7, cost=11.0)]
    c = campaign(("gaca", "cbba-minsum", "milp"), done)
    assert [(j.world.name, j.label) for j in c.jobs] == [("w0", "cbba-minsum"),
                                                         ("w1", "cbba-minsum")]
    job = c.next_job()
    run_job(c, job)
    assert [r.algorithm for batch in c.ready_records() for r in batch] == ["cbba-minsum"]
    c.add_oracle(OracleMessage(job.message.world_id, "w0", 10.0, True, 0.0,
                               tuple(map(tuple, job.run.routes)), 0.5, "cbc"))
    (batch,) = c.ready_records()
    assert [(r.algorithm, r.optimum, r.percent_optimality) for r in batch] == [
        ("cbba-minsum", 10.0, pytest.approx(100 * 10.0 / job.run.cost)),
        ("gaca", 10.0, pytest.approx(100 * 10 / 12)), ("milp", 10.0, 100.0)]


def test_a_job_superseded_by_another_coordinator_runs_again_under_a_new_id():
    c = campaign()
    job = c.next_job()
    job.published = 0.0
    c.add_result(robot_results(job)[0], 1.0)
    first_id = job.message.world_id
    c.requeue(job)
    assert not job.results and job.published is None and c.pending
    assert c.next_job() is job and job.attempts == 2
    assert job.message.world_id == f"{first_id}~2" and c.owns(job.message.world_id)
    job.published = 2.0
    c.requeue(job)
    assert c.next_job().message.world_id == f"{first_id}~3"
    result = dataclasses.replace(robot_results(job)[0], world_id=job.message.world_id)
    assert c.decode_result(codec.encode_result(result, n_tasks=7)).world_id == f"{first_id}~3"


def test_traffic_takes_turns_with_another_coordinators_worlds():
    traffic = Traffic(timeout=10.0, backoff=1.0)
    assert not traffic.busy(0.0)
    world = WORLDS[0]
    assert traffic.world("other:0", world, 0.0) and not traffic.world("other:0", world, 0.5)
    assert traffic.busy(1.0)
    assert not traffic.result("other:0", 0, 1.5) and not traffic.result("mine", 1, 1.5)
    assert not traffic.result("other:0", 0, 1.6)  # a resend is not another robot
    assert not traffic.result("other:0", 1, 1.7) and traffic.result("other:0", 2, 2.0)
    assert traffic.busy(2.5) and not traffic.busy(3.1)  # after the backoff, our turn
    traffic.world("other:1", world, 4.0)
    assert traffic.busy(13.9) and not traffic.busy(15.5)  # a foreign world times out

