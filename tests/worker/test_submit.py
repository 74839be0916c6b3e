"""Submission is one transaction: a Redis failure in its middle leaves nothing behind."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from redis import Redis, RedisError
from worker_support import REDIS_URL

from solver.schema import parse_synthesis
from worker import constants as c
from worker import fanout


@pytest.fixture
def no_rpush_user(redis_conn: Redis) -> Iterator[Redis]:
    """A client of the test's own Redis whose user may do everything but RPUSH, the command
    that puts the chunk jobs into the queue, late in a submission."""
    redis_conn.acl_setuser(
        "no-rpush", enabled=True, passwords=["+pw"], keys=["*"], channels=["*"],
        commands=["+@all", "-rpush"], reset=True,
    )
    limited = Redis.from_url(REDIS_URL, username="no-rpush", password="pw")
    try:
        yield limited
    finally:
        limited.close()
        redis_conn.acl_deluser("no-rpush")


def test_a_submission_that_fails_midway_leaves_no_trace(
    redis_conn: Redis, no_rpush_user: Redis, paper_body: dict[str, Any]
) -> None:
    request = parse_synthesis(dict(paper_body, starts=8))
    with pytest.raises(RedisError):
        fanout.submit(
            no_rpush_user, request.model_dump(mode="json"), request,
            fanout.FarmOptions(chunk_size=2), owner="someone",
        )
    # Nothing: no synthesis, no job, no quota slot taken (the old three-step submission left
    # a synthesis whose chunks never ran, "running" for a week).
    assert list(redis_conn.scan_iter("motionsynth:*")) == []
    assert list(redis_conn.scan_iter("rq:job:*")) == []
    assert fanout.make_queue(redis_conn, c.DEFAULT_QUEUE_NAME).count == 0


def test_a_submission_stores_the_synthesis_its_chunks_and_its_deferred_fan_in(
    redis_conn: Redis, paper_body: dict[str, Any]
) -> None:
    request = parse_synthesis(dict(paper_body, starts=8))
    meta = fanout.submit(
        redis_conn, request.model_dump(mode="json"), request, fanout.FarmOptions(chunk_size=2)
    )
    queue = fanout.make_queue(redis_conn, c.DEFAULT_QUEUE_NAME)
    assert queue.job_ids == [fanout.chunk_job_id(meta.id, k) for k in range(4)]
    assert queue.deferred_job_registry.get_job_ids() == [fanout.finalize_job_id(meta.id)]
