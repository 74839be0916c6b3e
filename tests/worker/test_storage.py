"""The Redis layout: creation, per-start records, status transitions, TTLs, owners."""

from __future__ import annotations

import pytest
from redis import Redis

from worker import constants as c
from worker.exceptions import AlreadyFinal, NoSuchSynthesis
from worker.storage import SynthesisStore


def _start(index: int, objective: float | None) -> dict[str, object]:
    return {
        "index": index,
        "objective": objective,
        "design": {"a": index},
        "iterations": 3,
        "converged": objective is not None,
        "trace": [1.0, 0.5],
        "elapsed_s": 0.01,
    }


@pytest.fixture
def store(redis_conn: Redis) -> SynthesisStore:
    s = SynthesisStore(redis_conn)
    s.create("s1", {"chain": "planar_rr"}, [[0, 1], [2, 3]], ttl=600, chunk_size=2)
    return s


def test_create_then_snapshot(store: SynthesisStore) -> None:
    snap = store.snapshot("s1")
    assert snap.meta.status == c.STATUS_QUEUED
    assert (snap.meta.total, snap.meta.n_chunks, snap.done) == (4, 2, 0)
    assert snap.best is None and snap.result is None
    assert [r.starts for r in snap.chunks] == [[0, 1], [2, 3]]
    assert snap.meta.created_at.endswith("+00:00")
    assert store.request("s1") == {"chain": "planar_rr"}


def test_unknown_id_raises(store: SynthesisStore) -> None:
    with pytest.raises(NoSuchSynthesis):
        store.snapshot("nope")
    with pytest.raises(NoSuchSynthesis):
        store.cancel("nope")


def test_progress_counts_each_start_once_and_tracks_the_best(store: SynthesisStore) -> None:
    store.record_start("s1", _start(2, 0.5), ttl=600)
    store.record_start("s1", _start(2, 0.5), ttl=600)  # a retried chunk rewrites the same start
    store.record_start("s1", _start(0, None), ttl=600)  # an infeasible start is never the best
    store.record_start("s1", _start(3, 0.25), ttl=600)
    snap = store.snapshot("s1")
    assert snap.done == 3
    assert snap.best == {"objective": 0.25, "design": {"a": 3}, "start": 3}
    assert [s["index"] for s in store.start_results("s1")] == [0, 2, 3]
    assert store.done_indices("s1") == {0, 2, 3}


def test_every_key_gets_the_ttl(store: SynthesisStore, redis_conn: Redis) -> None:
    store.record_start("s1", _start(1, 0.1), ttl=600)
    keys = redis_conn.keys(SynthesisStore.key("s1") + "*")
    assert len(keys) == 5  # meta, request, starts, objectives, chunks (no result yet)
    assert all(0 < redis_conn.ttl(k) <= 600 for k in keys)


def test_a_record_renews_the_ttl_publishes_progress_and_reads_the_status(
    store: SynthesisStore, redis_conn: Redis
) -> None:
    from worker import events

    redis_conn.expire(SynthesisStore.key("s1"), 5)
    with redis_conn.pubsub() as listener:
        listener.subscribe(events.channel("s1"))
        assert listener.get_message(timeout=1)["type"] == "subscribe"  # type: ignore[index]
        assert store.record_start("s1", _start(1, 0.1), ttl=600) == c.STATUS_QUEUED
        published = listener.get_message(timeout=1)
    assert published is not None and events.parse(published["data"])["kind"] == events.PROGRESS
    assert redis_conn.ttl(SynthesisStore.key("s1")) > 5
    store.cancel("s1")
    assert store.record_start("s1", _start(2, float("nan")), ttl=600) == c.STATUS_CANCELED
    assert store.record_start("gone", _start(0, 0.1), ttl=600) is None


def test_first_chunk_marks_running_once(store: SynthesisStore) -> None:
    assert store.mark_running("s1")
    started = store.meta("s1").started_at
    assert not store.mark_running("s1")
    assert store.meta("s1").started_at == started
    assert store.meta("s1").status == c.STATUS_RUNNING


def test_cancel_wins_over_a_later_finish(store: SynthesisStore) -> None:
    store.mark_running("s1")
    assert store.cancel("s1") is True
    assert store.cancel("s1") is False  # idempotent
    assert not store.finish("s1", {"best": {"objective": 1.0, "design": {}}})
    assert not store.fail("s1", "late")
    snap = store.snapshot("s1")
    assert snap.meta.status == c.STATUS_CANCELED
    assert snap.result is None and snap.meta.finished_at is not None


def test_finish_writes_the_result_and_blocks_cancel(store: SynthesisStore) -> None:
    result = {"best": {"objective": 0.125, "design": {"a": 1}, "starts": [3, 0]}, "solutions": []}
    assert store.finish("s1", result)
    snap = store.snapshot("s1")
    assert snap.meta.status == c.STATUS_FINISHED
    assert snap.result == result
    assert snap.best == {"objective": 0.125, "design": {"a": 1}, "start": 3}
    with pytest.raises(AlreadyFinal):
        store.cancel("s1")


def test_fail_keeps_the_reason(store: SynthesisStore) -> None:
    assert store.fail("s1", "chunk 1 gave up")
    meta = store.meta("s1")
    assert (meta.status, meta.error) == (c.STATUS_FAILED, "chunk 1 gave up")


def test_chunk_records_count_attempts_and_workers(store: SynthesisStore) -> None:
    store.update_chunk("s1", 1, worker="w1", state=c.CHUNK_RUNNING)
    store.update_chunk("s1", 1, state=c.CHUNK_FAILED, error="boom")
    record = store.update_chunk("s1", 1, worker="w2", state=c.CHUNK_FINISHED, error=None, done=2)
    assert (record.attempts, record.workers, record.worker) == (2, ["w1", "w2"], "w2")
    assert store.chunks("s1")[1] == record


def test_the_owner_is_stored_and_its_active_set_prunes_final_ones(
    store: SynthesisStore, redis_conn: Redis
) -> None:
    store.create("o1", {}, [[0]], ttl=600, chunk_size=1, owner="abc")
    store.create("o2", {}, [[0]], ttl=600, chunk_size=1, owner="abc")
    store.create("o3", {}, [[0]], ttl=600, chunk_size=1, owner="other")
    assert store.meta("o1").owner == "abc" and store.meta("s1").owner is None
    assert store.count_active("abc") == 2
    store.fail("o1", "boom")
    redis_conn.delete(SynthesisStore.key("o2"))  # expired
    assert store.count_active("abc") == 0
    assert redis_conn.smembers(store.active_key("abc")) == set()
    assert store.count_active("other") == 1


def test_shared_state_round_trips_and_expires_with_the_synthesis(store: SynthesisStore, redis_conn: Redis) -> None:
    assert store.shared_state("s1") is None
    state = {"key": "k", "seeds": {"starts": [[[0.1, 0.2], 1, "exact"]], "subsets": []}, "pool": None}
    store.save_shared_state("s1", state, ttl=600)
    assert store.shared_state("s1") == state
    assert 0 < redis_conn.ttl(SynthesisStore.key("s1", "shared")) <= 600


def test_a_long_trace_is_stored_capped_with_its_first_and_last_values(redis_conn: Redis) -> None:
    store = SynthesisStore(redis_conn)
    store.create("long", {"chain": "planar_rr"}, [[0]], ttl=600, chunk_size=1)
    trace = [1000.0 - i for i in range(1001)]
    store.record_start("long", {"index": 0, "objective": 0.0, "trace": trace}, ttl=600)
    (stored,) = store.start_results("long")
    assert len(stored["trace"]) == c.TRACE_POINTS
    assert stored["trace"][0] == 1000.0 and stored["trace"][-1] == 0.0
    assert stored["trace"] == sorted(stored["trace"], reverse=True)  # in order, no repeats
    assert len(set(stored["trace"])) == c.TRACE_POINTS
    short = [3.0, 2.0, 1.0]
    store.record_start("long", {"index": 1, "objective": 1.0, "trace": short}, ttl=600)
    assert store.start_results("long")[1]["trace"] == short
