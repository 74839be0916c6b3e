"""Appraisals made ahead of the merge by a worker whose chunk ended while another runs the
last starts (issue 23), on a real Redis, the chunks drained by rq's SimpleWorker."""

from __future__ import annotations

import json
from typing import Any

import pytest
from redis import Redis

import worker.jobs
from solver.synthesis import report
from solver.synthesis.multistart import prepare, run_start, solve
from solver.synthesis.schema import parse_synthesis
from tests.worker.test_jobs import _drain_chunks, _submit, _without_timing, _wrap_run_start
from worker import constants as c
from worker import fanout, scheduler
from worker.storage import SynthesisStore

BODY = {"starts": 6, "seed": 0, "options": {"max_iterations": 30}}


def _take_job(redis_conn: Redis, sid: str, chunk: int) -> None:
    """Another worker dequeues the chunk's job and starts it (as its record then says)."""
    queue = fanout.make_queue(redis_conn, c.DEFAULT_QUEUE_NAME)
    assert redis_conn.lrem(queue.key, 0, scheduler.chunk_job_id(sid, chunk)) == 1
    SynthesisStore(redis_conn).update_chunk(sid, chunk, worker="other", state=c.CHUNK_RUNNING)


def _give_job_back(redis_conn: Redis, sid: str, chunk: int) -> None:
    queue = fanout.make_queue(redis_conn, c.DEFAULT_QUEUE_NAME)
    redis_conn.rpush(queue.key, scheduler.chunk_job_id(sid, chunk))


def _counting_appraise(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    made: list[int] = []
    real = worker.jobs.appraise

    def appraise(task: Any, start: dict[str, Any]) -> report.Appraisal:
        made.append(int(start["index"]))
        return real(task, start)

    monkeypatch.setattr(worker.jobs, "appraise", appraise)
    return made


def test_a_chunk_that_ends_before_the_last_one_appraises_ahead_and_the_merge_reads_it(
    redis_conn: Redis, paper_body: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    body = dict(paper_body, **BODY)
    sid = _submit(redis_conn, body, chunk_size=3)
    made = _counting_appraise(monkeypatch)
    # Chunk 0's start fed chunk 1 to the queue, where another worker takes it.
    _wrap_run_start(monkeypatch, lambda task, index, stop: index == 0 and _take_job(redis_conn, sid, 1))
    _drain_chunks(redis_conn)  # chunk 0 runs, and ends while chunk 1 is "running"
    store = SynthesisStore(redis_conn)
    assert store.status(sid) == c.STATUS_RUNNING
    task = prepare(parse_synthesis(body))
    first = store.start_results(sid)
    expected = [int(r["index"]) for r in reversed(report.representatives(task, first))]
    assert made == expected and expected  # the worst first
    saved = store.appraisals(sid)
    assert saved is not None and sorted(saved) == sorted(expected)
    for index in expected:  # what the merge would compute, as JSON gives it back
        start = next(r for r in first if r["index"] == index)
        assert saved[index] == json.loads(json.dumps(report.appraise(task, start)))
    (record, _) = store.chunks(sid)
    assert record.phases["ahead"] > 0
    assert 0 < redis_conn.ttl(store.key(sid, "appraised")) <= c.DEFAULT_RESULT_TTL

    made.clear()
    monkeypatch.setattr(worker.jobs, "run_start", run_start)
    _give_job_back(redis_conn, sid, 1)
    _drain_chunks(redis_conn)  # chunk 1, the last, merges
    snap = store.snapshot(sid)
    assert snap.meta.status == c.STATUS_FINISHED, snap.meta.error
    assert snap.result is not None
    assert _without_timing(snap.result) == _without_timing(solve(parse_synthesis(body)))
    firsts = {s["starts"][0] for s in snap.result["solutions"]}
    assert not set(made) & set(expected)  # the merge appraised none of those again
    assert firsts - set(made) <= set(expected)
    assert not store.appraising(sid)  # only a merge reads them: gone with it


def test_no_worker_appraises_ahead_while_a_chunk_is_queued_or_a_job_waits(
    redis_conn: Redis, paper_body: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    body = dict(paper_body, **BODY)
    made = _counting_appraise(monkeypatch)
    # A lone worker: each chunk but the last ends with the next one queued.
    sid = _submit(redis_conn, body, chunk_size=2)
    _drain_chunks(redis_conn)
    store = SynthesisStore(redis_conn)
    assert store.status(sid) == c.STATUS_FINISHED
    assert store.appraisals(sid) is None and made == []  # the merge made its own

    # Another synthesis' job waits: the worker takes it rather than appraise.
    made.clear()
    sid = _submit(redis_conn, body, chunk_size=3)
    task = prepare(parse_synthesis(body))
    for start in (run_start(task, i) for i in range(3)):
        store.record_start(sid, start, 600)
    store.mark_running(sid)
    store.update_chunk(sid, 0, worker="w", state=c.CHUNK_FINISHED)
    store.update_chunk(sid, 1, worker="other", state=c.CHUNK_RUNNING)
    assert fanout.make_queue(redis_conn, c.DEFAULT_QUEUE_NAME).count > 0  # chunk 0's job
    assert worker.jobs.appraise_ahead(store, sid, 0, task, "w", 600, c.DEFAULT_QUEUE_NAME) == 0
    assert made == [] and not store.appraising(sid)  # its claims given back

    # With the queue empty it appraises; a second worker then finds them claimed.
    redis_conn.delete(fanout.make_queue(redis_conn, c.DEFAULT_QUEUE_NAME).key)
    count = worker.jobs.appraise_ahead(store, sid, 0, task, "w", 600, c.DEFAULT_QUEUE_NAME)
    assert count == len(made) > 0
    assert worker.jobs.appraise_ahead(store, sid, 2, task, "w2", 600, c.DEFAULT_QUEUE_NAME) == 0
    assert len(made) == count

    # Nor once the synthesis is canceled.
    redis_conn.delete(store.key(sid, "appraised"))
    made.clear()
    store.cancel(sid)
    assert worker.jobs.appraise_ahead(store, sid, 0, task, "w", 600, c.DEFAULT_QUEUE_NAME) == 0
    assert made == []
