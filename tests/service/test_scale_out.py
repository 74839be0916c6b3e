"""Scale-out over separate process groups: the API and each worker are their own processes,
each with its own Redis client. A worker added while a synthesis runs takes chunks; one
removed with SIGTERM finishes its current start, gives the rest of its chunk back, and
nothing is counted twice."""

from __future__ import annotations

import json
import signal
import subprocess
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from redis import Redis
from stack_support import EXAMPLE, OWN_REDIS_URL, wait_final

from service.processes import LocalService, motionsynth_argv, spawn, stop, wait_until
from worker import constants as c
from worker.storage import ChunkRecord, SynthesisStore

REDIS_URL = OWN_REDIS_URL

CHUNK = 6


@pytest.fixture
def service(tmp_path: Path) -> Iterator[LocalService]:
    with Redis.from_url(REDIS_URL) as redis:
        redis.flushdb()
    with LocalService(REDIS_URL, workers=1, log_dir=tmp_path, settings={"chunk_size": CHUNK}) as svc:
        yield svc
    with Redis.from_url(REDIS_URL) as redis:
        redis.flushdb()


def _running_chunk_of(store: SynthesisStore, sid: str, worker: str) -> ChunkRecord | None:
    for record in store.chunks(sid):
        if record.state == c.CHUNK_RUNNING and record.worker == worker:
            return record
    return None


@pytest.mark.slow
def test_a_worker_added_takes_chunks_and_one_stopped_gives_the_rest_back(
    service: LocalService, tmp_path: Path
) -> None:
    # Starts slow enough that worker-1 is still busy with the first chunks when the added
    # worker has started and warmed up: a 4R by the paper's fine direct search (about a
    # second a start here). The compiled searches would end the whole synthesis first (a
    # spatial_4c start, once 0.8 s, is now about 0.05 s).
    body = dict(json.loads(EXAMPLE.with_name("planar_4r.json").read_text()), starts=4 * CHUNK,
                options={"inner": "grid", "grid": 720})
    redis = Redis.from_url(REDIS_URL)
    store = SynthesisStore(redis)
    added: subprocess.Popen[bytes] | None = None
    with httpx.Client(base_url=service.base_url, timeout=30) as client:
        sid = client.post("/v1/syntheses", json=body).raise_for_status().json()["id"]
        wait_until(lambda: _running_chunk_of(store, sid, "worker-1"), 60, "worker-1 to start")
        log = open(tmp_path / "added.log", "wb")  # closed below
        try:
            added = spawn(
                motionsynth_argv("worker", "--name", "added"),
                env=service.env,
                stdout=log,
                stderr=subprocess.STDOUT,
            )
            # The new worker takes a chunk; once it recorded a start, stop it gracefully.
            record = wait_until(
                lambda: _running_chunk_of(store, sid, "added"), 120, "the added worker's chunk"
            )
            wait_until(
                lambda: set(record.starts) & store.done_indices(sid), 120, "a start of its chunk"
            )
            added.send_signal(signal.SIGTERM)
            assert added.wait(timeout=120) == 0  # a warm shutdown, not a kill
        finally:
            if added is not None and added.poll() is None:
                stop(added, "added")
            log.close()
        view = wait_final(client, sid, timeout=300)
    assert view["status"] == "finished", view["error"]

    records = store.chunks(sid)
    redis.close()
    handed = next(r for r in records if r.chunk == record.chunk)
    assert handed.workers == ["added"] and handed.state == c.CHUNK_FINISHED
    assert 1 <= len(handed.starts) < CHUNK  # its current start finished, the rest went back
    # The rest went to new chunks (the given-back one, and any split off it since), which
    # worker-1, alone again, ran.
    given_back = {i for i in record.starts if i not in handed.starts}
    later = [r for r in records if r.chunk >= 4]
    assert given_back <= {i for r in later for i in r.starts}
    assert all(r.worker == "worker-1" and r.state == c.CHUNK_FINISHED for r in later)
    # Every start exactly once, in exactly one chunk; progress and result agree.
    covered = sorted(i for r in records for i in r.starts)
    assert covered == list(range(4 * CHUNK))
    assert sum(r.done for r in records) == 4 * CHUNK
    assert view["progress"] == {"done": 4 * CHUNK, "total": 4 * CHUNK}
    assert view["result"]["starts"]["total"] == 4 * CHUNK
    assert view["chunks"]["total"] == view["chunks"]["finished"] == len(records) >= 5
