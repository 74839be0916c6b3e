"""Chunk and fan-in jobs, drained in-process by rq's SimpleWorker on a real Redis."""

from __future__ import annotations

import importlib
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from redis import Redis
from rq import SimpleWorker
from rq.job import Job, JobStatus
from rq.serializers import JSONSerializer

import worker.jobs
from solver.errors import Cancelled
from solver.synthesis import starts
from solver.synthesis.multistart import solve
from solver.synthesis.schema import parse_synthesis
from worker import constants as c
from worker import fanout, scheduler
from worker.jobs import CancelProbe
from worker.storage import SynthesisStore

# Few and short starts: these tests are about the plumbing, not the optimum.
FAST = {"starts": 4, "options": {"max_iterations": 15}}


def _submit(redis_conn: Redis, body: dict[str, Any], **options: Any) -> str:
    request = parse_synthesis(body)
    meta = fanout.submit(
        redis_conn, request.model_dump(mode="json"), request, fanout.FarmOptions(**options)
    )
    return meta.id


class _Drainer(SimpleWorker):
    """rq's SimpleWorker without its command channel: a burst drain needs none, and closing
    the channel's thread can wait out redis-py's 60 s poll (see SynthesisWorker.subscribe)."""

    def subscribe(self) -> None:
        pass

    def unsubscribe(self) -> None:
        pass


def _drain(redis_conn: Redis) -> None:
    # As a worker listens: the fan-in queue first.
    queues = [
        fanout.make_queue(redis_conn, name)
        for name in (scheduler.fanin_queue_name(c.DEFAULT_QUEUE_NAME), c.DEFAULT_QUEUE_NAME)
    ]
    _Drainer(queues, connection=redis_conn, serializer=JSONSerializer).work(
        burst=True, logging_level="WARNING"
    )


def _wrap_run_start(
    monkeypatch: pytest.MonkeyPatch, before: Callable[[Any, int, Any], None]
) -> None:
    real = worker.jobs.run_start

    def run_start(task: Any, index: int, should_stop: Any = None) -> dict[str, Any]:
        before(task, index, should_stop)
        return real(task, index, should_stop=should_stop)

    monkeypatch.setattr(worker.jobs, "run_start", run_start)


def _without_timing(result: dict[str, Any]) -> dict[str, Any]:
    out = {k: v for k, v in result.items() if k not in ("elapsed_s", "wall_s")}
    out["starts"] = dict(result["starts"], median_time_s=None)
    return out


def test_the_allowed_job_names_are_the_job_functions() -> None:
    # The scheduler enqueues by these names and the worker admits only them: a renamed job
    # function must fail here, not leave every chunk refused.
    assert {c.RUN_CHUNK, c.FINALIZE} == c.JOB_FUNCTIONS
    for name in c.JOB_FUNCTIONS:
        module, _, function = name.rpartition(".")
        job_function = getattr(importlib.import_module(module), function)
        assert f"{job_function.__module__}.{job_function.__qualname__}" == name


def test_plan_chunks_covers_every_start_once() -> None:
    assert fanout.plan_chunks(10, 4) == [[0, 3, 6, 9], [1, 4, 7], [2, 5, 8]]
    assert fanout.plan_chunks(4, 4) == [[0, 1, 2, 3]]
    assert fanout.plan_chunks(0, 4) == []
    with pytest.raises(ValueError):
        fanout.plan_chunks(3, 0)


def test_chunked_run_equals_the_cli(redis_conn: Redis, paper_body: dict[str, Any]) -> None:
    body = dict(paper_body, **FAST)
    sid = _submit(redis_conn, body, chunk_size=1)
    _drain(redis_conn)
    snap = SynthesisStore(redis_conn).snapshot(sid)
    assert snap.meta.status == c.STATUS_FINISHED, snap.meta.error
    assert snap.done == snap.meta.total == 4
    assert snap.meta.started_at and snap.meta.finished_at
    assert [r.state for r in snap.chunks] == [c.CHUNK_FINISHED] * 4
    assert snap.result is not None
    assert _without_timing(snap.result) == _without_timing(solve(parse_synthesis(body)))


def _forget_shared_state(monkeypatch: pytest.MonkeyPatch) -> None:
    """Empty this process' caches of seeds and dyad pools, as a fresh fork finds them."""
    monkeypatch.setattr(starts, "_SEEDS", type(starts._SEEDS)())
    monkeypatch.setattr(starts, "_POOLS", type(starts._POOLS)())


def test_the_fan_in_reads_the_chunks_seeds_back_instead_of_recomputing_them(
    redis_conn: Redis, paper_body: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    body = dict(paper_body, **FAST)
    sid = _submit(redis_conn, body, chunk_size=2)
    # Each horse is a fresh fork: no earlier test's seeds of this task in its caches.
    _forget_shared_state(monkeypatch)
    chunks = fanout.make_queue(redis_conn, c.DEFAULT_QUEUE_NAME)
    _Drainer([chunks], connection=redis_conn, serializer=JSONSerializer).work(
        burst=True, logging_level="WARNING"
    )
    assert SynthesisStore(redis_conn).shared_state(sid) is not None
    _forget_shared_state(monkeypatch)  # nor the chunks' in the fan-in's
    solved: list[str] = []
    real = starts._dyad_groups
    monkeypatch.setattr(
        starts, "_dyad_groups", lambda task, source: solved.append(source) or real(task, source)
    )
    _drain(redis_conn)
    snap = SynthesisStore(redis_conn).snapshot(sid)
    assert snap.meta.status == c.STATUS_FINISHED, snap.meta.error
    assert solved == []
    assert snap.result is not None and snap.result["seeds"]["subsets"]
    assert _without_timing(snap.result) == _without_timing(solve(parse_synthesis(body)))


def _drain_chunks(redis_conn: Redis) -> None:
    """Run the queued chunks only: a fan-in job they enqueue stays queued."""
    chunks = fanout.make_queue(redis_conn, c.DEFAULT_QUEUE_NAME)
    _Drainer([chunks], connection=redis_conn, serializer=JSONSerializer).work(
        burst=True, logging_level="WARNING"
    )


def _fan_in_job(redis_conn: Redis, sid: str) -> Job | None:
    (job,) = Job.fetch_many([fanout.finalize_job_id(sid)], connection=redis_conn, serializer=JSONSerializer)
    return job


def test_a_one_chunk_synthesis_is_merged_by_its_chunk_without_a_fan_in_job(
    redis_conn: Redis, paper_body: dict[str, Any]
) -> None:
    body = dict(paper_body, **FAST)
    sid = _submit(redis_conn, body, chunk_size=4)
    _drain_chunks(redis_conn)
    snap = SynthesisStore(redis_conn).snapshot(sid)
    assert snap.meta.status == c.STATUS_FINISHED, snap.meta.error
    assert _fan_in_job(redis_conn, sid) is None
    assert snap.result is not None
    assert _without_timing(snap.result) == _without_timing(solve(parse_synthesis(body)))
    # Recovery finds it final: nothing to repair, and it leaves the active set.
    assert scheduler.recover(redis_conn, c.DEFAULT_QUEUE_NAME, unclaimed_grace=0) == []
    assert not redis_conn.sismember(scheduler.ACTIVE_KEY, sid)


def test_a_chunk_records_where_its_time_went(
    redis_conn: Redis, paper_body: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    # Each start sleeps 0.2 s before it runs: its compute phase holds that, and the set-up
    # (before the first start) and the writes after each start do not.
    _wrap_run_start(monkeypatch, lambda task, index, stop: time.sleep(0.2))
    sid = _submit(redis_conn, dict(paper_body, **FAST), chunk_size=4)
    monkeypatch.setattr(worker.jobs, "DEQUEUED_AT", time.time() + 5.0)  # a clock ahead
    _drain_chunks(redis_conn)
    store = SynthesisStore(redis_conn)
    assert store.status(sid) == c.STATUS_FINISHED
    (record,) = store.chunks(sid)
    phases = record.phases
    assert set(phases) == {"pickup", "fork", "claim", "setup", "starts", "records"}
    # From the worker's dequeue (which a forked horse inherits), here 5 s after the POST.
    assert phases["pickup"] >= 5.0 and -5.0 <= phases["fork"] < 0.0
    computed = sum(r["elapsed_s"] for r in store.start_results(sid))
    assert phases["starts"] >= computed + 4 * 0.2
    assert 0 < phases["setup"] < 0.2 and 0 < phases["records"] < 0.2 and 0 < phases["claim"] < 0.2


def test_a_merge_that_fails_in_the_chunk_is_left_to_the_fan_in_job(
    redis_conn: Redis, paper_body: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    real = worker.jobs.summarize
    calls: list[int] = []

    def summarize(*args: Any) -> dict[str, Any]:
        calls.append(1)
        if len(calls) == 1:
            raise ValueError("a merge that fails once")
        return real(*args)

    monkeypatch.setattr(worker.jobs, "summarize", summarize)
    body = dict(paper_body, **FAST)
    sid = _submit(redis_conn, body, chunk_size=4)
    _drain_chunks(redis_conn)
    store = SynthesisStore(redis_conn)
    assert store.status(sid) == c.STATUS_RUNNING
    job = _fan_in_job(redis_conn, sid)
    assert job is not None and job.get_status() == JobStatus.QUEUED
    _drain(redis_conn)
    assert store.status(sid) == c.STATUS_FINISHED and len(calls) == 2


def test_a_chunk_splits_for_an_idle_worker_and_every_start_runs_once(
    redis_conn: Redis, paper_body: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: Counter[int] = Counter()
    _wrap_run_start(monkeypatch, lambda task, index, stop: calls.update([index]))
    monkeypatch.setattr(c, "SPLIT_MIN_SECONDS", 0.0)  # a planar_rr start's 2 ms pays for a split
    body = dict(paper_body, **FAST)
    sid = _submit(redis_conn, body, chunk_size=4)
    assert scheduler.note_idle(redis_conn, "idle", c.DEFAULT_QUEUE_NAME) is False  # chunk 0 queued
    redis_conn.zadd(scheduler.HUNGRY_KEY, {"idle": time.time()})  # it waits for the next job
    _drain(redis_conn)
    snap = SynthesisStore(redis_conn).snapshot(sid)
    assert snap.meta.status == c.STATUS_FINISHED, snap.meta.error
    # Chunk 0 gave its second half to a new chunk before its first start, for "idle".
    assert [r.starts for r in snap.chunks] == [[0, 1], [2, 3]]
    assert [r.state for r in snap.chunks] == [c.CHUNK_FINISHED] * 2
    assert calls == Counter({0: 1, 1: 1, 2: 1, 3: 1})
    assert snap.result is not None
    assert _without_timing(snap.result) == _without_timing(solve(parse_synthesis(body)))


def test_a_chunk_gives_an_idle_worker_no_less_than_a_split_costs(
    redis_conn: Redis, paper_body: dict[str, Any]
) -> None:
    """Two planar_rr starts of 2 ms are less than an idle worker's fork of a new chunk: the
    chunk keeps them, and the idle worker's note is left for a chunk worth splitting."""
    body = dict(paper_body, **FAST)
    sid = _submit(redis_conn, body, chunk_size=4)
    redis_conn.zadd(scheduler.HUNGRY_KEY, {"idle": time.time()})
    _drain(redis_conn)
    snap = SynthesisStore(redis_conn).snapshot(sid)
    assert snap.meta.status == c.STATUS_FINISHED, snap.meta.error
    assert [r.starts for r in snap.chunks] == [[0, 1, 2, 3]]
    assert redis_conn.zscore(scheduler.HUNGRY_KEY, "idle") is not None


def test_a_worker_noted_hungry_is_served_at_the_next_look_not_the_next_ask(redis_conn: Redis) -> None:
    # The probe asks at most every interval (here an hour); the note's message on the
    # hungry channel asks at once, and serves the idle worker.
    probe = worker.jobs.SplitProbe(redis_conn, "busy", c.DEFAULT_QUEUE_NAME, 3600.0)
    assert probe() is False  # the first look asks: no one is hungry
    redis_conn.zadd(scheduler.HUNGRY_KEY, {"quiet": time.time()})  # noted without a word
    assert probe() is False  # within the interval: not asked
    assert scheduler.note_idle(redis_conn, "idle", c.DEFAULT_QUEUE_NAME) is True
    deadline = time.monotonic() + 2.0
    while not probe():
        assert time.monotonic() < deadline, "the note's message never made the probe ask"
        time.sleep(0.005)
    # The longest-idle hungry worker was served (quiet); idle still waits, and no new
    # message asks again before the interval.
    assert redis_conn.zscore(scheduler.HUNGRY_KEY, "quiet") is None
    assert redis_conn.zscore(scheduler.HUNGRY_KEY, "idle") is not None
    assert probe() is False


def test_a_failing_chunk_is_retried(
    redis_conn: Redis, paper_body: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: Counter[int] = Counter()

    def flaky(task: Any, index: int, should_stop: Any) -> None:
        calls[index] += 1
        if index == 2 and calls[index] == 1:  # chunk 0 holds starts 0 and 2
            raise RuntimeError("transient")

    _wrap_run_start(monkeypatch, flaky)
    sid = _submit(redis_conn, dict(paper_body, **FAST), chunk_size=2, chunk_retries=2)
    _drain(redis_conn)
    store = SynthesisStore(redis_conn)
    assert store.meta(sid).status == c.STATUS_FINISHED
    first = store.chunks(sid)[0]
    assert (first.attempts, first.state, first.error) == (2, c.CHUNK_FINISHED, None)
    assert calls[0] == 1  # the retry skipped the start the first attempt had recorded


def test_a_chunk_out_of_retries_fails_the_synthesis_with_a_reason(
    redis_conn: Redis, paper_body: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken(task: Any, index: int, should_stop: Any) -> None:
        if index == 3:
            raise OSError("disk on fire")  # a crash, not the request's fault: retried

    _wrap_run_start(monkeypatch, broken)
    sid = _submit(redis_conn, dict(paper_body, **FAST), chunk_size=2, chunk_retries=1)
    _drain(redis_conn)
    meta = SynthesisStore(redis_conn).meta(sid)
    assert meta.status == c.STATUS_FAILED
    assert meta.error is not None
    assert "chunk 1 (starts 1, 3) gave up after 2 attempt(s)" in meta.error
    assert "OSError: disk on fire" in meta.error


@pytest.mark.parametrize(
    "error", [ValueError("singular"), np.linalg.LinAlgError("Singular matrix"), ZeroDivisionError()]
)
def test_a_deterministic_failure_fails_the_synthesis_once_without_retries(
    redis_conn: Redis,
    paper_body: dict[str, Any],
    monkeypatch: pytest.MonkeyPatch,
    error: Exception,
) -> None:
    calls: Counter[int] = Counter()

    def broken(task: Any, index: int, should_stop: Any) -> None:
        calls[index] += 1
        if index == 3:
            raise error

    _wrap_run_start(monkeypatch, broken)
    sid = _submit(redis_conn, dict(paper_body, **FAST), chunk_size=2, chunk_retries=2)
    _drain(redis_conn)
    store = SynthesisStore(redis_conn)
    meta = store.meta(sid)
    assert meta.status == c.STATUS_FAILED
    assert meta.error is not None and type(error).__name__ in meta.error
    assert calls[3] == 1 and store.chunks(sid)[1].attempts == 1


def test_cancel_before_any_work_drops_the_queued_jobs(
    redis_conn: Redis, paper_body: dict[str, Any]
) -> None:
    sid = _submit(redis_conn, dict(paper_body, **FAST), chunk_size=1)
    assert fanout.cancel(redis_conn, sid, c.DEFAULT_QUEUE_NAME) is True
    queue = fanout.make_queue(redis_conn, c.DEFAULT_QUEUE_NAME)
    assert queue.count == 0
    statuses = {
        job.get_status()
        for job in Job.fetch_many(
            [fanout.chunk_job_id(sid, k) for k in range(4)] + [fanout.finalize_job_id(sid)],
            connection=redis_conn,
            serializer=JSONSerializer,
        )
        if job is not None
    }
    assert statuses == {JobStatus.CANCELED}
    _drain(redis_conn)
    snap = SynthesisStore(redis_conn).snapshot(sid)
    assert (snap.meta.status, snap.done) == (c.STATUS_CANCELED, 0)


def test_cancel_goes_on_past_a_chunk_whose_execution_ends_as_it_is_dropped(
    redis_conn: Redis, paper_body: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    # The cancel read the chunk queued; before rq's cancel of it, a worker started it and
    # its execution ended: rq then reads the job started, lists its executions and fails to
    # read the one that is gone.
    sid = _submit(redis_conn, dict(paper_body, **FAST), chunk_size=1)
    rq_cancel = Job.cancel

    def taken_meanwhile(job: Job, *args: Any, **kwargs: Any) -> None:
        redis_conn.hset(job.key, "status", JobStatus.STARTED.value)
        redis_conn.zadd(f"rq:executions:{job.id}", {"ended-meanwhile": time.time() + 60})
        rq_cancel(job, *args, **kwargs)

    monkeypatch.setattr(Job, "cancel", taken_meanwhile)
    assert fanout.cancel(redis_conn, sid, c.DEFAULT_QUEUE_NAME) is True
    assert SynthesisStore(redis_conn).status(sid) == c.STATUS_CANCELED


def test_cancel_stops_a_running_chunk_inside_a_start(
    redis_conn: Redis, paper_body: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The solver polls should_stop; the chunk turns Cancelled into a clean stop."""
    seen: list[int] = []
    task_sid: list[str] = []

    def long_start(task: Any, index: int, should_stop: Any) -> None:
        seen.append(index)
        if index == 1:
            fanout.cancel(redis_conn, task_sid[0], c.DEFAULT_QUEUE_NAME)
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline:  # a start that would run for a long time
                if should_stop():
                    raise Cancelled("asked to stop")
                time.sleep(0.01)
            raise AssertionError("should_stop never saw the cancel")

    _wrap_run_start(monkeypatch, long_start)
    task_sid.append(_submit(redis_conn, dict(paper_body, **FAST), chunk_size=4))
    _drain(redis_conn)
    store = SynthesisStore(redis_conn)
    snap = store.snapshot(task_sid[0])
    assert snap.meta.status == c.STATUS_CANCELED
    assert seen == [0, 1] and snap.done == 1
    assert snap.chunks[0].state == c.CHUNK_STOPPED


def test_cancel_probe_throttles_and_latches(redis_conn: Redis) -> None:
    store = SynthesisStore(redis_conn)
    store.create("p", {}, [[0]], ttl=60, chunk_size=1)
    probe = CancelProbe(store, "p", interval=3600)
    assert probe.check_now() is False
    store.cancel("p")
    assert probe() is False  # throttled: no read within the interval
    assert probe.check_now() is True
    assert probe() is True  # latched


def test_a_synthesis_past_its_time_limit_is_failed_with_the_reason(
    redis_conn: Redis, paper_body: dict[str, Any]
) -> None:
    sid = _submit(redis_conn, dict(paper_body, **FAST), chunk_size=2, max_seconds=1e-3)
    time.sleep(0.01)
    _drain(redis_conn)
    meta = SynthesisStore(redis_conn).meta(sid)
    assert meta.status == c.STATUS_FAILED
    assert meta.error is not None and "time limit" in meta.error


def test_starts_whose_records_were_lost_run_again_instead_of_failing(
    redis_conn: Redis, paper_body: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A failover can lose a master's last writes: start records of a chunk that finished.
    The fan-in runs those starts again as a new chunk, then merges as usual."""
    body = dict(paper_body, **FAST, seed=4)
    sid = _submit(redis_conn, body, chunk_size=2)
    store = SynthesisStore(redis_conn)
    real_settle = scheduler.settle
    lost = {"done": False}

    def settle_then_lose(connection: Redis, synthesis_id: str, chunk: int, *args: Any, **kwargs: Any) -> Any:
        settled = real_settle(connection, synthesis_id, chunk, *args, **kwargs)
        if not lost["done"]:  # the records of the first chunk's starts went with the old master
            lost["done"] = True
            redis_conn.hdel(store.key(sid, "starts"), "0", "1")
            redis_conn.zrem(store.key(sid, "objectives"), "0", "1")
        return settled

    # After the first chunk settled: the last chunk finds starts missing, so it merges
    # nothing, and the fan-in finds the loss.
    monkeypatch.setattr(scheduler, "settle", settle_then_lose)
    _drain(redis_conn)
    snapshot = store.snapshot(sid)
    assert snapshot.meta.status == c.STATUS_FINISHED, snapshot.meta.error
    assert snapshot.done == 4 and lost["done"]
    assert redis_conn.hget(store.key(sid), "reruns") == b"1"
    expected = solve(parse_synthesis(body))
    assert _without_timing(snapshot.result or {}) == _without_timing(expected)
