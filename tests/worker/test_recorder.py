"""A chunk's records, sent while the next starts compute: in order, all of them by close,
the status and the idle workers seen, the starts of a batch interval in one send, and a
write that fails sent again or raised."""

from __future__ import annotations

import logging
import time

import pytest
from redis import Redis, RedisError

from worker import constants as c
from worker import scheduler
from worker.recorder import Recorder
from worker.storage import SynthesisStore


def _start(index: int) -> dict[str, object]:
    return {"index": index, "objective": 1.0 / (index + 1), "design": {"a": index}, "trace": [1.0]}


def _recorders_connection(redis_conn: Redis) -> int:
    """The id of the client whose last command was the recorder's count of idle workers."""
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        ids = [int(client["id"]) for client in redis_conn.client_list() if client["cmd"] == "zcount"]
        if ids:
            return ids[0]
        time.sleep(0.01)
    raise AssertionError("the recorder's connection never counted the idle workers")


def test_every_record_is_written_in_order_by_close_and_the_status_seen(redis_conn: Redis) -> None:
    store = SynthesisStore(redis_conn)
    store.create("r1", {"chain": "planar_rr"}, [list(range(50))], ttl=600, chunk_size=50)
    seen: list[str | None] = []
    idle: list[int] = []
    recorder = Recorder(store, "r1", 600, seen.append, lambda count, at: idle.append(count), batch_seconds=0)
    for i in range(50):
        recorder.record(_start(i))
        if i == 25:
            recorder.save_shared_state({"key": "k"})
            redis_conn.zadd(scheduler.HUNGRY_KEY, {"worker-2": time.time()})
    recorder.close()
    recorder.close()  # idempotent
    assert store.done_indices("r1") == set(range(50))
    assert seen == [c.STATUS_QUEUED] * 50
    # The count each record made, in order (record 25 counted before the note); the first
    # record is sent through the store if this Redis has not run the script yet, and
    # brings none.
    assert idle[-24:] == [1] * 24 and idle[:-24] in ([0] * 26, [0] * 25)
    assert store.shared_state("r1") == {"key": "k"}
    assert store.snapshot("r1").best == {"objective": 1.0 / 50, "design": {"a": 49}, "start": 49}


def test_the_records_of_a_batch_interval_go_in_one_send(redis_conn: Redis) -> None:
    store = SynthesisStore(redis_conn)
    store.create("r5", {"chain": "planar_rr"}, [list(range(20))], ttl=600, chunk_size=20)
    store.record_start("r5", _start(0), 600)  # the script is loaded: no record goes through the store
    seen: list[str | None] = []
    sends: list[float] = []
    recorder = Recorder(store, "r5", 600, seen.append, lambda count, at: sends.append(at), batch_seconds=60)
    recorder.record(_start(1))  # the first send goes at once
    for i in range(2, 10):
        recorder.record(_start(i))
    assert store.done_indices("r5") == {0, 1} and len(sends) == 1
    recorder.save_shared_state({"key": "k"})  # after the records before it
    assert store.done_indices("r5") == set(range(10)) and len(sends) == 2
    for i in range(10, 20):
        recorder.record(_start(i))
    assert store.done_indices("r5") == set(range(10))
    recorder.close()
    assert store.done_indices("r5") == set(range(20))
    assert seen == [c.STATUS_QUEUED] * 19 and len(sends) == 3
    assert store.snapshot("r5").best == {"objective": 1.0 / 20, "design": {"a": 19}, "start": 19}


def test_a_record_whose_script_redis_lost_is_sent_again_through_the_store(redis_conn: Redis) -> None:
    store = SynthesisStore(redis_conn)
    store.create("r3", {"chain": "planar_rr"}, [[0, 1, 2]], ttl=600, chunk_size=3)
    redis_conn.script_flush()  # as after a restart or a failover: EVALSHA answers NOSCRIPT
    seen: list[str | None] = []
    recorder = Recorder(store, "r3", 600, seen.append)
    for i in range(3):
        recorder.record(_start(i))
    recorder.close()
    assert store.done_indices("r3") == {0, 1, 2}
    assert seen == [c.STATUS_QUEUED] * 3


def test_a_record_in_flight_on_a_lost_connection_is_sent_again(
    redis_conn: Redis, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger="worker.recorder")
    store = SynthesisStore(redis_conn)
    store.create("r4", {"chain": "planar_rr"}, [[0, 1, 2]], ttl=600, chunk_size=3)
    seen: list[str | None] = []
    recorder = Recorder(store, "r4", 600, seen.append, batch_seconds=0)
    recorder.record(_start(0))
    recorder.record(_start(1))
    redis_conn.client_kill_filter(_id=_recorders_connection(redis_conn))
    recorder.record(_start(2))  # reads 1's reply from a closed connection: 1 again, 2 anew
    recorder.close()
    assert "go through the store again" in caplog.text
    assert store.done_indices("r4") == {0, 1, 2}
    assert seen == [c.STATUS_QUEUED] * 3


def test_a_failed_write_is_raised_in_the_chunk_and_the_rest_dropped(
    redis_conn: Redis, monkeypatch: pytest.MonkeyPatch
) -> None:
    store = SynthesisStore(redis_conn)
    store.create("r2", {"chain": "planar_rr"}, [[0, 1, 2, 3]], ttl=600, chunk_size=4)

    def lost(synthesis_id: str, start: dict[str, object], ttl: int) -> str | None:
        raise RedisError("connection lost")

    recorder = Recorder(store, "r2", 600, lambda status: None, batch_seconds=0)
    recorder.record(_start(0))
    recorder.record(_start(1))
    monkeypatch.setattr(store, "record_start", lost)  # the store's client cannot write it either
    redis_conn.client_kill_filter(_id=_recorders_connection(redis_conn))
    with pytest.raises(RedisError, match="connection lost"):  # by the next record, or close
        recorder.record(_start(2))
        recorder.record(_start(3))
        recorder.close()
    with pytest.raises(RedisError):  # and on any later record, and at close
        recorder.record(_start(4))
    with pytest.raises(RedisError):
        recorder.close()
    recorder.close(quietly=True)
    # 1 was in flight on the killed connection: written if Redis ran it before the kill.
    assert store.done_indices("r2") in ({0}, {0, 1})
