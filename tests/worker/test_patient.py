"""The workers' client on a full Redis: writes wait for room, once each; reads never wait.

A redis-server of the test's own gets a ``maxmemory`` just above its use and is filled with
ballast; a thread deletes the ballast a moment later, as expiring results would.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from redis import Redis, WatchError
from redis.exceptions import OutOfMemoryError

from service.processes import DurableRedis
from tests.full_store import empty, make_full
from tests.private_redis import private_redis
from worker.patient import PatientRedis
from worker.storage import SynthesisStore

BALLAST = 1_000_000
"""Bytes of ballast: Redis refuses writes until it is deleted."""

ROOM_AFTER = 1.0
"""Seconds after which the ballast is deleted (the patient write must outwait it)."""


@pytest.fixture
def full_redis(tmp_path: Path) -> Iterator[DurableRedis]:
    """A private redis-server at its maxmemory (noeviction)."""
    with private_redis(tmp_path) as server, Redis.from_url(server.url) as redis:
        make_full(redis, BALLAST)
        yield server


def _room_later(url: str) -> threading.Thread:
    def make_room() -> None:
        time.sleep(ROOM_AFTER)
        with Redis.from_url(url) as redis:
            empty(redis)

    thread = threading.Thread(target=make_room, daemon=True)
    thread.start()
    return thread


def _timed(call: Any) -> tuple[Any, float]:
    began = time.monotonic()
    value = call()
    return value, time.monotonic() - began


def test_a_plain_client_is_refused_and_a_patient_one_waits_for_room(
    full_redis: DurableRedis,
) -> None:
    with Redis.from_url(full_redis.url) as plain, PatientRedis.from_url(full_redis.url) as patient:
        with pytest.raises(OutOfMemoryError):
            plain.hincrby("counter", "n", 1)
        room = _room_later(full_redis.url)
        answer, took = _timed(lambda: patient.hincrby("counter", "n", 1))
        room.join()
        assert answer == 1 and took >= ROOM_AFTER * 0.9
        assert plain.hget("counter", "n") == b"1"


def test_a_refused_transaction_is_sent_again_whole_and_applied_once(
    full_redis: DurableRedis,
) -> None:
    with PatientRedis.from_url(full_redis.url) as patient:
        room = _room_later(full_redis.url)
        with patient.pipeline(transaction=True) as pipe:
            pipe.hincrby("counter", "n", 1).rpush("list", "x").expire("list", 60)
            replies = pipe.execute()
        room.join()
        assert replies == [1, 1, True]
        assert patient.lrange("list", 0, -1) == [b"x"]


def test_a_plain_pipeline_sends_again_only_what_was_refused(full_redis: DurableRedis) -> None:
    with PatientRedis.from_url(full_redis.url) as patient:
        patient.execute_command("DEL", "counter")  # a delete is never refused
        room = _room_later(full_redis.url)
        with patient.pipeline(transaction=False) as pipe:
            pipe.get("absent").hincrby("counter", "n", 1).hincrby("counter", "n", 1)
            replies = pipe.execute()
        room.join()
        assert replies == [None, 1, 2]
        assert patient.hget("counter", "n") == b"2"


def test_a_watched_transaction_refused_for_memory_raises_watch_error(
    full_redis: DurableRedis,
) -> None:
    with PatientRedis.from_url(full_redis.url) as patient:
        with patient.pipeline(transaction=True) as pipe:
            pipe.watch("counter")
            pipe.multi()
            pipe.hincrby("counter", "n", 1)
            with pytest.raises(WatchError):
                pipe.execute()
        assert patient.hget("counter", "n") is None


def test_status_reads_answer_on_a_full_redis(
    full_redis: DurableRedis, paper_body: dict[str, Any]
) -> None:
    """A read in MULTI is refused too: the store's status read must not use one."""
    with Redis.from_url(full_redis.url) as redis:
        empty(redis)
        store = SynthesisStore(redis)
        store.create("s1", paper_body, [[0, 1]], ttl=600, chunk_size=2)
        store.record_start("s1", {"index": 0, "objective": 0.5, "design": {"a": 1}}, ttl=600)
        make_full(redis, BALLAST)
        with pytest.raises(OutOfMemoryError):
            redis.set("one-more", b"\0" * 100_000)
        snapshot = store.snapshot("s1")
        assert snapshot.meta.status == "queued" and snapshot.done == 1
        assert snapshot.best is not None and snapshot.best["objective"] == 0.5
        assert [r.chunk for r in snapshot.chunks] == [0]
        assert store.start_results("s1")[0]["index"] == 0
