"""A chunk's records, written in a thread: in order, all of them by close, errors raised."""

from __future__ import annotations

import pytest
from redis import Redis, RedisError

from worker import constants as c
from worker.recorder import Recorder
from worker.storage import SynthesisStore


def _start(index: int) -> dict[str, object]:
    return {"index": index, "objective": 1.0 / (index + 1), "design": {"a": index}, "trace": [1.0]}


def test_every_record_is_written_in_order_by_close_and_the_status_seen(redis_conn: Redis) -> None:
    store = SynthesisStore(redis_conn)
    store.create("r1", {"chain": "planar_rr"}, [list(range(50))], ttl=600, chunk_size=50)
    seen: list[str | None] = []
    recorder = Recorder(store, "r1", 600, seen.append)
    for i in range(50):
        recorder.record(_start(i))
        if i == 25:
            recorder.save_shared_state({"key": "k"})
    recorder.close()
    recorder.close()  # idempotent
    assert store.done_indices("r1") == set(range(50))
    assert seen == [c.STATUS_QUEUED] * 50
    assert store.shared_state("r1") == {"key": "k"}
    assert store.snapshot("r1").best == {"objective": 1.0 / 50, "design": {"a": 49}, "start": 49}


def test_a_failed_write_is_raised_in_the_chunks_thread_and_the_rest_dropped(
    redis_conn: Redis, monkeypatch: pytest.MonkeyPatch
) -> None:
    store = SynthesisStore(redis_conn)
    store.create("r2", {"chain": "planar_rr"}, [[0, 1, 2]], ttl=600, chunk_size=3)
    written = store.record_start

    def lost_on_the_second(synthesis_id: str, start: dict[str, object], ttl: int) -> str | None:
        if start["index"] == 1:
            raise RedisError("connection lost")
        return written(synthesis_id, start, ttl)

    monkeypatch.setattr(store, "record_start", lost_on_the_second)
    recorder = Recorder(store, "r2", 600, lambda status: None)
    for i in range(3):
        recorder.record(_start(i))
    with pytest.raises(RedisError, match="connection lost"):
        recorder.close()
    assert store.done_indices("r2") == {0}
    with pytest.raises(RedisError):  # and on any later record
        recorder.record(_start(3))
    recorder.close(quietly=True)
