"""Faults survived on a real Redis (AOF, as docker-compose.yml runs it) and real processes.

Each test starts its own redis-server, which it may kill: never the suite's shared one.
Heartbeat and maintenance intervals are shortened through settings, as an operator could,
so that recovery takes seconds.
"""

from __future__ import annotations

import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from redis import Redis
from stack_support import FINAL

from service.processes import (
    DurableRedis,
    LocalService,
    kill_tree,
    motionsynth_argv,
    spawn,
    stop,
    wait_until,
)
from tests.private_redis import private_redis
from worker import fanout
from worker.storage import SynthesisStore

FAST = {"job_monitoring_interval": 1, "maintenance_interval": 2, "chunk_size": 4}
QUICK = 5.0
"""Seconds within which the API must answer while Redis is down."""


@pytest.fixture
def redis_server(tmp_path: Path) -> Iterator[DurableRedis]:
    with private_redis(tmp_path) as server:
        yield server


def _submit_all(client: httpx.Client, body: dict[str, Any], n: int) -> list[str]:
    ids = []
    for _ in range(n):
        response = client.post("/v1/syntheses", json=body)
        assert response.status_code == 202, response.text
        ids.append(response.json()["id"])
    return ids


def _statuses(client: httpx.Client, ids: list[str]) -> dict[str, str]:
    return {sid: client.get(f"/v1/syntheses/{sid}").json()["status"] for sid in ids}


def _busy_workers(url: str) -> int:
    from rq import Worker

    with Redis.from_url(url) as redis:
        return sum(1 for w in Worker.all(connection=redis) if w.get_current_job_id())


@pytest.mark.slow
def test_redis_sigkilled_and_restarted_every_accepted_synthesis_completes(
    redis_server: DurableRedis, tmp_path: Path, paper_body: dict[str, Any]
) -> None:
    # 12 chunks of 4 short starts each (12 ms a chunk): 8-start syntheses were all done in
    # 0.3 s at times, before a look saw both workers busy.
    body = dict(paper_body, starts=48, options={"max_iterations": 40})
    with LocalService(redis_server.url, workers=2, log_dir=tmp_path, settings=FAST) as stack, \
            httpx.Client(base_url=stack.base_url, timeout=30) as client:
        ids = _submit_all(client, body, 12)
        wait_until(lambda: _busy_workers(redis_server.url) == 2, 60, "both workers busy", interval=0.01)
        redis_server.kill()

        # While Redis is down: 503 with Retry-After, quickly, and /readyz says so.
        t0 = time.monotonic()
        down = client.post("/v1/syntheses", json=body)
        assert down.status_code == 503 and time.monotonic() - t0 < QUICK
        assert down.headers["retry-after"] and "Redis" in down.json()["detail"]
        assert "127.0.0.1" not in down.text and redis_server.argv[2] not in down.text
        ready = client.get("/readyz")
        assert ready.status_code == 503 and ready.json()["status"] == "unavailable"
        assert client.get(f"/v1/syntheses/{ids[0]}").status_code == 503
        time.sleep(3.0)  # long enough for busy workers to hit the loss

        redis_server.start()
        wait_until(
            lambda: set(_statuses(client, ids).values()) <= FINAL,
            180,
            "every accepted synthesis to end",
            interval=0.5,
        )
        statuses = _statuses(client, ids)
        survived = sum(1 for s in statuses.values() if s == "finished")
        print(f"\nsyntheses that survived the Redis kill -9: {survived} of {len(ids)}")
        assert survived == len(ids), statuses
        # The workers reconnected: the same processes, never restarted by hand.
        for name in stack.worker_names:
            assert stack.processes[name].poll() is None, stack.log(name)[-3000:]
        assert client.get("/readyz").status_code == 200


@pytest.mark.slow
def test_the_api_killed_and_restarted_loses_nothing(
    redis_server: DurableRedis, tmp_path: Path, paper_body: dict[str, Any]
) -> None:
    body = dict(paper_body, starts=8, options={"max_iterations": 40})
    with LocalService(redis_server.url, workers=2, log_dir=tmp_path, settings=FAST) as stack, \
            httpx.Client(base_url=stack.base_url, timeout=10) as client:
        ids = _submit_all(client, body, 6)
        stack.kill("api")
        with pytest.raises(httpx.TransportError):
            client.get(f"/v1/syntheses/{ids[0]}")
        time.sleep(1.0)  # workers go on meanwhile
        stack.restart("api")

        def polled_final() -> bool:
            # A client polling through the restart: connection errors are "not yet".
            return set(_statuses(client, ids).values()) <= FINAL

        wait_until(polled_final, 180, "the syntheses to end, polled through the restart")
        assert set(_statuses(client, ids).values()) == {"finished"}


@pytest.mark.slow
def test_a_job_dequeued_and_lost_with_redis_is_run_after_all(
    redis_server: DurableRedis, tmp_path: Path, paper_body: dict[str, Any]
) -> None:
    # What a Redis kill -9 between a worker's LPOP and its registering the job leaves (the
    # fault test above hits it now and then): the first chunk's job, queued by its status,
    # in no queue, run by no worker. A worker started afterwards must run it all the same.
    body = dict(paper_body, starts=8, options={"max_iterations": 40})
    with LocalService(redis_server.url, workers=0, log_dir=tmp_path, settings=FAST) as stack, \
            httpx.Client(base_url=stack.base_url, timeout=30) as client, \
            Redis.from_url(redis_server.url) as redis:
        sid = _submit_all(client, body, 1)[0]
        lost = fanout.chunk_job_id(sid, 0)
        assert redis.lpop(f"rq:queue:{stack.queue_name}") == lost.encode()
        late = spawn(
            motionsynth_argv("worker", "--name", "late"), env=stack.env,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )
        try:
            view = wait_until(
                lambda: (v := client.get(f"/v1/syntheses/{sid}").json())["status"] in FINAL and v,
                120,
                "the synthesis with a lost job to end",
            )
        finally:
            stop(late, "late", (signal.SIGTERM, signal.SIGTERM))
    assert view["status"] == "finished", view["error"]
    assert view["result"]["starts"]["total"] == 8


@pytest.mark.slow
def test_a_worker_killed_in_the_merge_leaves_it_to_another(
    redis_server: DurableRedis, tmp_path: Path, paper_body: dict[str, Any]
) -> None:
    # 400 quick starts: the merge, which reports every start's locations, takes seconds. The
    # last chunk merges once every start is recorded; killed then, its job is retried by
    # another worker, which finds every start recorded and merges.
    body = dict(paper_body, starts=400, options={"max_iterations": 2})
    settings = dict(FAST, chunk_size=200)
    with LocalService(redis_server.url, workers=1, log_dir=tmp_path, settings=settings) as stack, \
            httpx.Client(base_url=stack.base_url, timeout=30) as client, \
            Redis.from_url(redis_server.url) as redis:
        sid = _submit_all(client, body, 1)[0]
        records = SynthesisStore(redis).key(sid, "starts")
        victim = stack.worker_names[0]
        wait_until(
            lambda: redis.hlen(records) == 400,
            180,
            "the worker to record every start and merge",
            interval=0.005,
        )
        assert redis.hget(f"rq:worker:{victim}", "current_job") == fanout.chunk_job_id(sid, 1).encode()
        kill_tree(stack.processes[victim].pid)
        stack.processes[victim].wait()
        assert client.get(f"/v1/syntheses/{sid}").json()["status"] == "running"
        survivor = spawn(
            motionsynth_argv("worker", "--name", "survivor"), env=stack.env,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )
        try:
            wait_until(
                lambda: client.get(f"/v1/syntheses/{sid}").json()["status"] in FINAL, 120,
                "another worker to merge",
            )
        finally:
            stop(survivor, "survivor", (signal.SIGTERM, signal.SIGTERM))
        view = client.get(f"/v1/syntheses/{sid}").json()
        assert view["status"] == "finished", view["error"]
        assert view["result"]["starts"]["total"] == 400
