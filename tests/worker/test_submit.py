"""Submission is one transaction: a Redis failure in its middle leaves nothing behind, one
after it loses nothing, and a full quota stores nothing."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from redis import Redis, RedisError
from redis.exceptions import ConnectionError as RedisConnectionError
from worker_support import REDIS_URL

from solver.synthesis.schema import parse_synthesis
from worker import constants as c
from worker import fanout, scheduler
from worker.exceptions import AlreadyClaimed, QuotaExceeded, ReplicationShortfall
from worker.storage import SynthesisStore


def _limited_user(redis_conn: Redis, name: str, denied: list[str]) -> Redis:
    redis_conn.acl_setuser(
        name, enabled=True, passwords=["+pw"], keys=["*"], channels=["*"],
        commands=["+@all", *(f"-{command}" for command in denied)], reset=True,
    )
    return Redis.from_url(REDIS_URL, username=name, password="pw")


@pytest.fixture
def no_eval_user(redis_conn: Redis) -> Iterator[Redis]:
    """A client that may not run scripts: the transaction's last commands (the scheduler's
    enlisting and picking) fail after the synthesis' own writes were queued."""
    limited = _limited_user(redis_conn, "no-eval", ["eval", "evalsha"])
    try:
        yield limited
    finally:
        limited.close()
        redis_conn.acl_deluser("no-eval")


def _request(paper_body: dict[str, Any]) -> Any:
    return parse_synthesis(dict(paper_body, starts=8))


def test_a_submission_that_fails_midway_leaves_no_trace(
    redis_conn: Redis, no_eval_user: Redis, paper_body: dict[str, Any]
) -> None:
    request = _request(paper_body)
    with pytest.raises(RedisError):
        fanout.submit(
            no_eval_user, request.model_dump(mode="json"), request,
            fanout.FarmOptions(chunk_size=2), owner="someone",
        )
    # Nothing: no synthesis, no job, no quota slot taken (a three-step submission once left
    # a synthesis whose chunks never ran, "running" for a week).
    assert list(redis_conn.scan_iter("motionsynth:*")) == []
    assert list(redis_conn.scan_iter("rq:job:*")) == []
    assert fanout.make_queue(redis_conn, c.DEFAULT_QUEUE_NAME).count == 0


def test_a_submission_whose_enqueue_fails_is_accepted_and_recovered(
    redis_conn: Redis, paper_body: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    def lost(*args: Any, **kwargs: Any) -> None:
        raise RedisConnectionError("connection lost after the transaction")

    monkeypatch.setattr(scheduler, "enqueue_picks", lost)
    request = _request(paper_body)
    meta = fanout.submit(
        redis_conn, request.model_dump(mode="json"), request, fanout.FarmOptions(chunk_size=2)
    )
    monkeypatch.undo()
    # Stored and enlisted, so the client's 202 is true; its chunk is not in the queue yet.
    assert SynthesisStore(redis_conn).meta(meta.id).status == c.STATUS_QUEUED
    queue = fanout.make_queue(redis_conn, c.DEFAULT_QUEUE_NAME)
    assert queue.count == 0
    # A worker's maintenance pass notes the fed chunk that has no job, and a pass after the
    # grace enqueues it.
    scheduler.recover(redis_conn, c.DEFAULT_QUEUE_NAME)
    assert queue.count == 0
    scheduler.recover(redis_conn, c.DEFAULT_QUEUE_NAME, unclaimed_grace=0)
    assert queue.job_ids == [fanout.chunk_job_id(meta.id, 0)]


def test_a_submission_to_a_full_queue_sends_no_pick(
    redis_conn: Redis, paper_body: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    # A pick's keys grow with the active syntheses; a full queue needs none.
    real = scheduler.pick_commands
    picks: list[int] = []

    def counted(*args: Any, **kwargs: Any) -> Any:
        picks.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(scheduler, "pick_commands", counted)
    request = _request(paper_body)
    body, options = request.model_dump(mode="json"), fanout.FarmOptions(chunk_size=2)
    first = fanout.submit(redis_conn, body, request, options)
    queue = fanout.make_queue(redis_conn, c.DEFAULT_QUEUE_NAME)
    assert picks == [1] and queue.job_ids == [fanout.chunk_job_id(first.id, 0)]
    later = [fanout.submit(redis_conn, body, request, options) for _ in range(3)]
    assert picks == [1] and queue.job_ids == [fanout.chunk_job_id(first.id, 0)]
    # Each is enlisted all the same: the feed of the worker that takes the queued job
    # picks among them (the first synthesis has had its turn).
    queue.pop_job_id()
    scheduler.feed(redis_conn, c.DEFAULT_QUEUE_NAME)
    assert queue.job_ids == [fanout.chunk_job_id(later[0].id, 0)]


def test_a_queue_emptied_during_a_submission_is_fed_after_it(
    redis_conn: Redis, paper_body: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    request = _request(paper_body)
    body, options = request.model_dump(mode="json"), fanout.FarmOptions(chunk_size=2)
    first = fanout.submit(redis_conn, body, request, options)
    queue = fanout.make_queue(redis_conn, c.DEFAULT_QUEUE_NAME)
    real_state = fanout.queue_state

    def read_then_dequeue(connection: Redis, key: str) -> tuple[int, int]:
        state = real_state(connection, key)
        queue.pop_job_id()  # a worker takes the queued job between the read and the transaction
        return state

    monkeypatch.setattr(fanout, "queue_state", read_then_dequeue)
    second = fanout.submit(redis_conn, body, request, options)
    monkeypatch.undo()
    assert queue.job_ids == [fanout.chunk_job_id(second.id, 0)]
    assert first.id != second.id


def test_a_full_quota_stores_nothing(redis_conn: Redis, paper_body: dict[str, Any]) -> None:
    request = _request(paper_body)
    body = request.model_dump(mode="json")
    options = fanout.FarmOptions(chunk_size=2, max_active_per_owner=2)
    first = [fanout.submit(redis_conn, body, request, options, owner="k") for _ in range(2)]
    keys_before = set(redis_conn.scan_iter("motionsynth:syn:*"))
    with pytest.raises(QuotaExceeded):
        fanout.submit(redis_conn, body, request, options, owner="k")
    with pytest.raises(QuotaExceeded):  # a batch that would overflow a quota, whole
        fanout.submit_many(redis_conn, [(body, request)] * 3, options, owner="batch")
    assert set(redis_conn.scan_iter("motionsynth:syn:*")) == keys_before
    # Another owner is not affected; a final synthesis frees its slot.
    fanout.submit(redis_conn, body, request, options, owner="someone-else")
    SynthesisStore(redis_conn).fail(first[0].id, "test")
    fanout.submit(redis_conn, body, request, options, owner="k")


def test_an_idempotency_key_is_stored_with_its_synthesis_and_replays_it(
    redis_conn: Redis, paper_body: dict[str, Any]
) -> None:
    """One connection only: a refused submission must hand it back unwatched, or the next
    transaction on it would fail because a key it no longer cares about changed."""
    request = _request(paper_body)
    body = request.model_dump(mode="json")
    claim = fanout.IdempotencyClaim(SynthesisStore.idempotency_key(None, "k-1"), "digest-1")
    with Redis.from_url(REDIS_URL, max_connections=1) as one:
        first = fanout.submit(one, body, request, fanout.FarmOptions(), claim=claim)
        assert one.get(claim.key) == f"{first.id}:digest-1".encode()
        with pytest.raises(AlreadyClaimed) as replay:
            fanout.submit(one, body, request, fanout.FarmOptions(), claim=claim)
        assert (replay.value.synthesis_id, replay.value.digest) == (first.id, "digest-1")
        assert len(list(redis_conn.scan_iter(match="motionsynth:syn:*", count=1000))) > 0
        assert redis_conn.hlen(SynthesisStore.STATUS_COUNTS_KEY) >= 1
        redis_conn.set(claim.key, "changed")  # the key the refused submission watched
        assert one.pipeline(transaction=True).set("after", 1).execute() == [True]
        # A claim left by an older version, before its synthesis, is taken over.
        redis_conn.set(claim.key, "pending:digest-1")
        second = fanout.submit(one, body, request, fanout.FarmOptions(), claim=claim)
        assert second.id != first.id
        assert one.get(claim.key) == f"{second.id}:digest-1".encode()


def test_without_the_replicas_required_a_submission_and_its_replay_are_refused(
    redis_conn: Redis, paper_body: dict[str, Any]
) -> None:
    """The suite's Redis has no replica: WAIT counts none (the Sentinel test has one)."""
    request = _request(paper_body)
    body = request.model_dump(mode="json")
    claim = fanout.IdempotencyClaim(SynthesisStore.idempotency_key(None, "k-2"), "digest-2")
    durable = fanout.FarmOptions(min_replica_acks=1, replica_ack_timeout=0.05)
    with pytest.raises(ReplicationShortfall):
        fanout.submit(redis_conn, body, request, durable, claim=claim)
    assert redis_conn.get(claim.key) is not None  # stored on the master all the same
    with pytest.raises(ReplicationShortfall):  # a replay is no confirmation either
        fanout.submit(redis_conn, body, request, durable, claim=claim)
    with pytest.raises(AlreadyClaimed):
        fanout.submit(redis_conn, body, request, fanout.FarmOptions(), claim=claim)
