"""The fair feeder on a real Redis: which chunk goes next, give-backs, and crash recovery.

No worker runs here: a test "starts" a chunk by taking its job out of the queue (as a
worker's dequeue does) and feeds, as the chunk's first step does.
"""

from __future__ import annotations

import time
from typing import Any

import pytest
from redis import Redis
from rq.exceptions import NoSuchJobError
from rq.job import Job, JobStatus
from rq.serializers import JSONSerializer

from solver.synthesis.schema import parse_synthesis
from worker import constants as c
from worker import fanout, scheduler
from worker.storage import SynthesisStore, run_sync


def _submit(
    redis_conn: Redis, body: dict[str, Any], starts: int, owner: str | None = None, chunk_size: int = 1
) -> str:
    request = parse_synthesis(dict(body, starts=starts))
    options = fanout.FarmOptions(chunk_size=chunk_size)
    return fanout.submit(redis_conn, request.model_dump(mode="json"), request, options, owner).id


def _take(redis_conn: Redis) -> tuple[str, int]:
    """Dequeue the one queued chunk, as a worker would, and feed; return (synthesis, chunk)."""
    queue = fanout.make_queue(redis_conn, c.DEFAULT_QUEUE_NAME)
    (job_id,) = queue.job_ids
    queue.remove(job_id)
    scheduler.feed(redis_conn, c.DEFAULT_QUEUE_NAME, window=1)
    job = Job.fetch(job_id, connection=redis_conn, serializer=JSONSerializer)
    return job.args[0], job.args[1]


def _finish(redis_conn: Redis, synthesis_id: str, chunk: int) -> None:
    scheduler.settle(redis_conn, synthesis_id, chunk, c.DEFAULT_QUEUE_NAME)


def test_only_a_window_of_chunks_is_queued(redis_conn: Redis, paper_body: dict[str, Any]) -> None:
    sid = _submit(redis_conn, paper_body, starts=50)
    queue = fanout.make_queue(redis_conn, c.DEFAULT_QUEUE_NAME)
    assert queue.job_ids == [fanout.chunk_job_id(sid, 0)]
    assert SynthesisStore(redis_conn).meta(sid).fed == 1


def test_a_new_synthesis_gets_the_next_chunks_until_its_share_is_even(
    redis_conn: Redis, paper_body: dict[str, Any]
) -> None:
    big = _submit(redis_conn, paper_body, starts=100)
    assert _take(redis_conn) == (big, 0)  # two workers run big chunks; one more is queued
    assert _take(redis_conn) == (big, 1)
    small = _submit(redis_conn, paper_body, starts=3)
    # big has chunks 0, 1 running and 2 queued (load 3): small goes next, then again while
    # its load is lower, and on a tie too (it was fed less so far).
    assert _take(redis_conn) == (big, 2)
    assert _take(redis_conn) == (small, 0)
    _finish(redis_conn, big, 0)
    _finish(redis_conn, small, 0)
    assert _take(redis_conn) == (small, 1)
    _finish(redis_conn, small, 1)
    assert _take(redis_conn) == (small, 2)
    assert _take(redis_conn) == (big, 3)  # small is fully fed: it left the round-robin


def test_owners_share_first_then_their_syntheses(
    redis_conn: Redis, paper_body: dict[str, Any]
) -> None:
    a1 = _submit(redis_conn, paper_body, starts=20, owner="alice")
    a2 = _submit(redis_conn, paper_body, starts=20, owner="alice")
    b1 = _submit(redis_conn, paper_body, starts=20, owner="bob")
    order = []
    for _ in range(8):  # every chunk finishes at once: only the rotation decides
        sid, chunk = _take(redis_conn)
        order.append(sid)
        _finish(redis_conn, sid, chunk)
    # alice's first chunk was queued at her first submission; then the owners alternate, and
    # alice's turns alternate between her two syntheses.
    assert order[1:] == [b1, a2, b1, a1, b1, a2, b1]
    assert order[0] == a1


def test_a_pick_weighs_the_ends_of_a_long_ring_only_and_still_shares_fairly(
    redis_conn: Redis, paper_body: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    """With more syntheses than twice the scan, a pick reads the ring's ends: the oldest
    waiting go first, in order, while the syntheses in flight (at the tail) still load their
    owner, so that another owner's synthesis is served before a second chunk of alice's."""
    monkeypatch.setattr(c, "PICK_SCAN", 2)
    alice = [_submit(redis_conn, paper_body, starts=2, owner="alice") for _ in range(8)]
    picking = scheduler.pick_commands(redis_conn, c.DEFAULT_QUEUE_NAME, 1)
    (_, (_, numkeys, *_rest), _) = picking[0]
    assert numkeys == 2 + 1 + 3 * 4  # two at each end of alice's one ring, not all eight
    assert _take(redis_conn) == (alice[0], 0)  # queued at its submission; alice[1] is next
    bob = _submit(redis_conn, paper_body, starts=2, owner="bob")
    assert _take(redis_conn) == (alice[1], 0)
    # alice has two chunks in flight, of alice[0] and alice[1], at her ring's tail: bob, with
    # one, stays the less loaded for his second chunk too (a scan of the head alone would
    # see alice unloaded, and feed alice[2] first).
    assert _take(redis_conn) == (bob, 0)
    assert _take(redis_conn) == (bob, 1)
    assert _take(redis_conn) == (alice[2], 0)


def test_a_given_back_rest_becomes_a_new_chunk_and_the_fan_in_waits_for_it(
    redis_conn: Redis, paper_body: dict[str, Any]
) -> None:
    sid = _submit(redis_conn, paper_body, starts=4, chunk_size=4)
    assert _take(redis_conn) == (sid, 0)
    new = scheduler.settle(redis_conn, sid, 0, c.DEFAULT_QUEUE_NAME, give_back=[2, 3])
    assert new == 1
    store = SynthesisStore(redis_conn)
    assert store.meta(sid).n_chunks == 2
    assert store.chunks(sid)[1].starts == [2, 3]
    fanin = fanout.make_queue(redis_conn, scheduler.fanin_queue_name(c.DEFAULT_QUEUE_NAME))
    assert fanin.count == 0  # chunk 1 is still to run
    assert _take(redis_conn) == (sid, 1)
    _finish(redis_conn, sid, 1)
    assert fanin.job_ids == [fanout.finalize_job_id(sid)]
    _finish(redis_conn, sid, 1)  # settling twice enqueues nothing more
    assert fanin.count == 1


def test_a_split_gives_part_of_a_running_chunk_to_a_new_chunk_fed_at_once(
    redis_conn: Redis, paper_body: dict[str, Any]
) -> None:
    sid = _submit(redis_conn, paper_body, starts=4, chunk_size=4)
    assert _take(redis_conn) == (sid, 0)
    assert scheduler.split(redis_conn, sid, 0, [0, 1], [2, 3], c.DEFAULT_QUEUE_NAME) == 1
    store = SynthesisStore(redis_conn)
    assert store.meta(sid).n_chunks == 2
    assert [r.starts for r in store.chunks(sid)] == [[0, 1], [2, 3]]
    queue = fanout.make_queue(redis_conn, c.DEFAULT_QUEUE_NAME)
    assert queue.job_ids == [fanout.chunk_job_id(sid, 1)]  # for the idle worker, now
    fanin = fanout.make_queue(redis_conn, scheduler.fanin_queue_name(c.DEFAULT_QUEUE_NAME))
    _finish(redis_conn, sid, 0)
    assert fanin.count == 0  # the split-off chunk is still to run
    assert _take(redis_conn) == (sid, 1)
    _finish(redis_conn, sid, 1)
    assert fanin.job_ids == [fanout.finalize_job_id(sid)]


def test_a_canceled_synthesis_splits_nothing(redis_conn: Redis, paper_body: dict[str, Any]) -> None:
    sid = _submit(redis_conn, paper_body, starts=4, chunk_size=4)
    assert _take(redis_conn) == (sid, 0)
    store = SynthesisStore(redis_conn)
    assert store.cancel(sid)
    assert scheduler.split(redis_conn, sid, 0, [0, 1], [2, 3], c.DEFAULT_QUEUE_NAME) is None
    assert store.meta(sid).n_chunks == 1 and store.chunks(sid)[0].starts == [0, 1, 2, 3]


def test_a_worker_waiting_with_nothing_queued_is_served_once_by_another(
    redis_conn: Redis, paper_body: dict[str, Any]
) -> None:
    q = c.DEFAULT_QUEUE_NAME
    assert scheduler.note_idle(redis_conn, "idle", q)
    # Never for itself: a worker that asks runs a chunk, so its own note is stale.
    assert scheduler.serve_hungry(redis_conn, "idle", q) is None
    assert scheduler.serve_hungry(redis_conn, "busy", q) is None
    assert scheduler.note_idle(redis_conn, "idle", q)
    assert scheduler.serve_hungry(redis_conn, "busy", q) == "idle"
    assert scheduler.serve_hungry(redis_conn, "busy", q) is None  # once
    # A job in the queue is the idle worker's next: nothing splits for it meanwhile.
    assert scheduler.note_idle(redis_conn, "idle", q)
    sid = _submit(redis_conn, paper_body, starts=1)
    assert not scheduler.note_idle(redis_conn, "late", q)  # it will take that job
    assert scheduler.serve_hungry(redis_conn, "busy", q) is None
    assert _take(redis_conn) == (sid, 0)
    assert scheduler.serve_hungry(redis_conn, "busy", q) == "idle"
    # A worker that took a job, and an old note, are no longer hungry.
    assert scheduler.note_idle(redis_conn, "idle", q)
    scheduler.no_longer_idle(redis_conn, "idle")
    assert scheduler.serve_hungry(redis_conn, "busy", q) is None
    redis_conn.zadd(scheduler.HUNGRY_KEY, {"gone": time.time() - c.HUNGRY_KEEP - 1})
    assert scheduler.serve_hungry(redis_conn, "busy", q) is None


def test_recovery_feeds_a_stored_synthesis_and_requeues_a_lost_job(
    redis_conn: Redis, paper_body: dict[str, Any]
) -> None:
    request = parse_synthesis(dict(paper_body, starts=2))
    options = fanout.FarmOptions(chunk_size=1)
    commands, meta = fanout.submission(request.model_dump(mode="json"), request, options)
    run_sync(redis_conn, commands)  # stored, then the process died before feeding
    queue = fanout.make_queue(redis_conn, c.DEFAULT_QUEUE_NAME)
    assert queue.count == 0
    scheduler.feed(redis_conn, c.DEFAULT_QUEUE_NAME, window=1)  # any worker's maintenance
    assert queue.job_ids == [fanout.chunk_job_id(meta.id, 0)]
    # A pick whose enqueue never happened: the chunk is fed, its job missing.
    queue.remove(fanout.chunk_job_id(meta.id, 0))
    Job.fetch(fanout.chunk_job_id(meta.id, 0), connection=redis_conn).delete()
    # The first pass only notes it: a live feed enqueues within milliseconds of its pick.
    assert scheduler.recover(redis_conn, c.DEFAULT_QUEUE_NAME, unclaimed_grace=60) == []
    assert scheduler.recover(redis_conn, c.DEFAULT_QUEUE_NAME, unclaimed_grace=0) == [
        f"requeued {fanout.chunk_job_id(meta.id, 0)}"
    ]
    assert queue.job_ids == [fanout.chunk_job_id(meta.id, 0)]


def test_a_recovery_pass_between_a_pick_and_its_enqueue_queues_the_chunk_once(
    redis_conn: Redis, paper_body: dict[str, Any]
) -> None:
    request = parse_synthesis(dict(paper_body, starts=2))
    commands, meta = fanout.submission(
        request.model_dump(mode="json"), request, fanout.FarmOptions(chunk_size=2)
    )
    run_sync(redis_conn, commands)
    picking = scheduler.pick_commands(redis_conn, c.DEFAULT_QUEUE_NAME, 1)
    (picked,) = scheduler._run(redis_conn, picking)
    # Another worker's maintenance pass, in the moment between this feed's pick and enqueue.
    assert scheduler.recover(redis_conn, c.DEFAULT_QUEUE_NAME) == []
    scheduler.enqueue_picks(redis_conn, c.DEFAULT_QUEUE_NAME, picked)
    queue = fanout.make_queue(redis_conn, c.DEFAULT_QUEUE_NAME)
    assert queue.job_ids == [fanout.chunk_job_id(meta.id, 0)]
    # The job is there now: later passes leave it alone, whatever the grace.
    assert scheduler.recover(redis_conn, c.DEFAULT_QUEUE_NAME, unclaimed_grace=0) == []
    assert queue.job_ids == [fanout.chunk_job_id(meta.id, 0)]


def test_recovery_requeues_a_job_dequeued_by_a_worker_that_lost_redis(
    redis_conn: Redis, paper_body: dict[str, Any]
) -> None:
    # A worker on two queues dequeues by LPOP (rq keeps no intermediate list then): when
    # Redis dies before the horse registers the job, the job is queued by its status, yet no
    # queue holds it and no worker runs it.
    sid = _submit(redis_conn, paper_body, starts=2)
    queue = fanout.make_queue(redis_conn, c.DEFAULT_QUEUE_NAME)
    lost = fanout.chunk_job_id(sid, 0)
    assert redis_conn.lpop(queue.key) == lost.encode()
    # The first pass only notes it: a live worker's dequeue registers within milliseconds.
    assert scheduler.recover(redis_conn, c.DEFAULT_QUEUE_NAME, unclaimed_grace=60) == []
    assert queue.job_ids == []
    assert scheduler.recover(redis_conn, c.DEFAULT_QUEUE_NAME, unclaimed_grace=0) == [
        f"requeued unclaimed {lost}"
    ]
    assert queue.job_ids == [lost]
    assert scheduler.recover(redis_conn, c.DEFAULT_QUEUE_NAME, unclaimed_grace=0) == []
    assert queue.job_ids == [lost]


def test_recovery_requeues_an_unclaimed_fan_in(redis_conn: Redis, paper_body: dict[str, Any]) -> None:
    sid = _submit(redis_conn, paper_body, starts=1)
    assert _take(redis_conn) == (sid, 0)
    _finish(redis_conn, sid, 0)
    fanin = fanout.make_queue(redis_conn, scheduler.fanin_queue_name(c.DEFAULT_QUEUE_NAME))
    assert redis_conn.lpop(fanin.key) == fanout.finalize_job_id(sid).encode()
    assert scheduler.recover(redis_conn, c.DEFAULT_QUEUE_NAME, unclaimed_grace=0) == [
        f"requeued unclaimed {fanout.finalize_job_id(sid)}"
    ]
    assert fanin.job_ids == [fanout.finalize_job_id(sid)]


def _lose_registration(redis_conn: Redis, job_id: str, worker_name: str | None) -> Job:
    """A job the horse marked started whose started-registry entry Redis lost."""
    job = Job.fetch(job_id, connection=redis_conn, serializer=JSONSerializer)
    job.worker_name = worker_name
    job.save()
    job.set_status(JobStatus.STARTED)
    return job


def test_recovery_hands_a_started_job_no_registry_holds_to_rq_as_abandoned(
    redis_conn: Redis, paper_body: dict[str, Any]
) -> None:
    sid = _submit(redis_conn, paper_body, starts=2)
    lost = fanout.chunk_job_id(sid, 0)
    assert _take(redis_conn) == (sid, 0)
    retries = _lose_registration(redis_conn, lost, "gone").retries_left
    queue = fanout.make_queue(redis_conn, c.DEFAULT_QUEUE_NAME)
    assert scheduler.recover(redis_conn, c.DEFAULT_QUEUE_NAME, unclaimed_grace=60) == []
    assert scheduler.recover(redis_conn, c.DEFAULT_QUEUE_NAME, unclaimed_grace=0) == [f"abandoned {lost}"]
    assert lost in queue.started_job_registry.get_expired_job_ids()
    queue.started_job_registry.cleanup()  # what any worker's maintenance runs
    job = Job.fetch(lost, connection=redis_conn, serializer=JSONSerializer)
    assert lost in queue.job_ids and job.get_status() == JobStatus.QUEUED
    assert job.retries_left == retries - 1  # rq's retry path: the attempt counts
    assert scheduler.recover(redis_conn, c.DEFAULT_QUEUE_NAME, unclaimed_grace=0) == []


def test_recovery_leaves_a_started_job_its_worker_runs(redis_conn: Redis, paper_body: dict[str, Any]) -> None:
    sid = _submit(redis_conn, paper_body, starts=2)
    running = fanout.chunk_job_id(sid, 0)
    assert _take(redis_conn) == (sid, 0)
    _lose_registration(redis_conn, running, "busy")
    redis_conn.hset("rq:worker:busy", "current_job", running)
    for _ in range(2):
        assert scheduler.recover(redis_conn, c.DEFAULT_QUEUE_NAME, unclaimed_grace=0) == []


def test_recovery_runs_again_a_fan_in_that_finished_without_a_final_synthesis(
    redis_conn: Redis, paper_body: dict[str, Any]
) -> None:
    sid = _submit(redis_conn, paper_body, starts=1)
    assert _take(redis_conn) == (sid, 0)
    _finish(redis_conn, sid, 0)
    fanin = fanout.make_queue(redis_conn, scheduler.fanin_queue_name(c.DEFAULT_QUEUE_NAME))
    finalize = fanout.finalize_job_id(sid)
    assert redis_conn.lpop(fanin.key) == finalize.encode()
    Job.fetch(finalize, connection=redis_conn, serializer=JSONSerializer).set_status(JobStatus.FINISHED)
    assert not SynthesisStore(redis_conn).meta(sid).is_final
    assert scheduler.recover(redis_conn, c.DEFAULT_QUEUE_NAME, unclaimed_grace=60) == []
    assert scheduler.recover(redis_conn, c.DEFAULT_QUEUE_NAME, unclaimed_grace=0) == [f"fan-in of {sid} again"]
    assert fanin.job_ids == [finalize]


def test_recovery_takes_a_job_hash_without_its_data_for_a_missing_job(
    redis_conn: Redis, paper_body: dict[str, Any]
) -> None:
    sid = _submit(redis_conn, paper_body, starts=2)
    broken = fanout.chunk_job_id(sid, 0)
    queue = fanout.make_queue(redis_conn, c.DEFAULT_QUEUE_NAME)
    queue.remove(broken)
    redis_conn.hdel(Job.key_for(broken), "data")
    with pytest.raises(NoSuchJobError):  # what stopped every maintenance pass
        Job.fetch_many([broken], connection=redis_conn, serializer=JSONSerializer)
    assert scheduler.recover(redis_conn, c.DEFAULT_QUEUE_NAME, unclaimed_grace=60) == []
    assert scheduler.recover(redis_conn, c.DEFAULT_QUEUE_NAME, unclaimed_grace=0) == [f"requeued {broken}"]
    assert queue.job_ids == [broken]
    assert Job.fetch(broken, connection=redis_conn, serializer=JSONSerializer).args[0] == sid


def test_a_running_chunk_asks_for_idle_workers_only_when_its_records_saw_one(
    redis_conn: Redis, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A record's count of idle workers, younger than the probe's interval, stands in for
    the probe's own ask when it is zero; a count above zero, or an old one, asks. (So a
    probe that could not subscribe to the hungry channel: one that did asks on its
    messages, tests/worker/test_jobs.py.)"""
    import worker.jobs
    from worker.jobs import SplitProbe

    monkeypatch.setattr(worker.jobs, "_hunger_bell", lambda connection: None)
    asks: list[str | None] = []
    serve = scheduler.serve_hungry
    monkeypatch.setattr(scheduler, "serve_hungry", lambda *args: asks.append(serve(*args)) or asks[-1])
    q = c.DEFAULT_QUEUE_NAME
    probe = SplitProbe(redis_conn, "busy", q, interval=0.05)
    probe.heard(0, time.monotonic())
    assert not probe() and asks == []  # a fresh record saw no one idle
    assert scheduler.note_idle(redis_conn, "idle", q)
    probe.heard(1, time.monotonic())
    assert probe() and asks == ["idle"]  # it saw one: the ask takes its note
    time.sleep(0.06)  # past the probe's interval since that ask
    probe.heard(0, time.monotonic())
    probe.heard(1, time.monotonic() - 1.0)  # older than the count it has: ignored
    assert not probe() and asks == ["idle"]
    time.sleep(0.06)
    assert scheduler.note_idle(redis_conn, "idle", q)
    assert probe() and asks == ["idle", "idle"]  # the count is old: it asks
