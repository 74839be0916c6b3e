"""A full Redis (``noeviction`` at its ``maxmemory``) delays accepted work and refuses new work.

The API, two real workers and a redis-server of the test's own. Syntheses are accepted,
then the store is made full under them (ballast, and a ``maxmemory`` below the used
memory): the workers' writes wait, the syntheses neither fail nor finish, reads answer,
new work gets 503 with Retry-After and /readyz says not ready. Once the ballast is deleted
the accepted syntheses finish and admission resumes; at 90 % of ``maxmemory`` it stops
again (the threshold is 80 %), although nothing is refused by Redis yet.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import httpx
from redis import Redis
from stack_support import FINAL, wait_final

from service.processes import LocalService, wait_until
from tests.full_store import empty, limit_at, make_full, used_memory
from tests.private_redis import private_redis

SETTINGS = {
    "job_monitoring_interval": 1,
    "maintenance_interval": 2,
    "chunk_size": 4,
    "memory_check_interval": 0.2,
    "full_retry_after": 7,
}

STARTS = 256
"""Starts per synthesis: 64 chunks of 4, seconds of work for two workers."""


def _post(client: httpx.Client, body: dict[str, Any]) -> httpx.Response:
    return client.post("/v1/syntheses", json=body)


def _full_for_long(service: LocalService) -> bool:
    return any("waits for room" in service.log(name) for name in service.worker_names)


def test_a_full_store_delays_accepted_syntheses_and_refuses_new_ones(
    tmp_path: Path, paper_body: dict[str, Any]
) -> None:
    body = dict(paper_body, starts=STARTS)
    with (
        private_redis(tmp_path / "redis") as server,
        LocalService(server.url, workers=2, log_dir=tmp_path, settings=SETTINGS) as service,
        httpx.Client(base_url=service.base_url, timeout=60) as client,
        Redis.from_url(server.url) as redis,
    ):
        ids = []
        for seed in range(3):
            accepted = _post(client, dict(body, seed=seed))
            assert accepted.status_code == 202, accepted.text
            ids.append(accepted.json()["id"])
        # Ballast twice the data and more: once deleted, the syntheses have room to end.
        make_full(redis, 2 * used_memory(redis) + 32_000_000)

        refused = wait_until(
            lambda: (r := _post(client, dict(body, seed=9))).status_code == 503 and r,
            30, "a refusal for memory",
        )
        assert refused.headers["retry-after"] == "7", refused.headers
        assert "full" in refused.json()["detail"]
        # The refusal may be Redis' own (OOM) before the gauge's next reading; /readyz
        # reads the gauge, which sees the store full within memory_check_interval.
        ready = wait_until(lambda: (r := client.get("/readyz")).status_code == 503 and r,
                           10, "/readyz to say full")
        assert "full" in ready.json()["redis"], ready.text
        time.sleep(3)  # what would fail, fails by now
        for sid in ids:
            view = client.get(f"/v1/syntheses/{sid}")
            assert view.status_code == 200, view.text  # reads answer on a full store
            assert view.json()["status"] not in FINAL, view.json()
            assert client.get(f"/v1/syntheses/{sid}/trace").status_code == 200
        wait_until(lambda: _full_for_long(service), 60, "a worker to wait for room")

        assert empty(redis) > 0
        for sid in ids:
            final = wait_final(client, sid, timeout=240)
            assert final["status"] == "finished", final
            assert final["progress"]["done"] == STARTS
        again = wait_until(
            lambda: (r := _post(client, dict(body, starts=4))).status_code == 202 and r,
            30, "admission to resume",
        )
        assert client.get("/readyz").status_code == 200
        assert wait_final(client, again.json()["id"])["status"] == "finished"

        # Near the limit, under the threshold's view: no new work, though Redis has room.
        limit_at(redis, 0.9)
        wait_until(lambda: _post(client, dict(body, starts=4)).status_code == 503, 30,
                   "a refusal at 90 % of maxmemory")
        assert client.get("/readyz").status_code == 503
        redis.config_set("maxmemory", 0)  # no limit: no admission by memory
        assert wait_until(lambda: _post(client, dict(body, starts=4)).status_code == 202,
                          30, "admission without a maxmemory")


def test_a_store_that_fills_before_the_gauge_sees_it_refuses_as_full(
    tmp_path: Path, paper_body: dict[str, Any]
) -> None:
    """The API's memory gauge reuses a reading for ``memory_check_interval``: a store that
    fills in between refuses the submission's write itself (OOM). That is the same 503 as
    the gauge's, its Retry-After and a "full" reason, not "unavailable"."""
    settings = dict(SETTINGS, memory_check_interval=3600)  # the first reading stays
    with (
        private_redis(tmp_path / "redis") as server,
        LocalService(server.url, workers=0, log_dir=tmp_path, settings=settings) as service,
        httpx.Client(base_url=service.base_url, timeout=60) as client,
        Redis.from_url(server.url) as redis,
    ):
        assert _post(client, dict(paper_body, starts=4)).status_code == 202  # read: room
        make_full(redis, 2 * used_memory(redis) + 8_000_000)
        refused = _post(client, dict(paper_body, starts=4, seed=1))
        assert refused.status_code == 503, refused.text
        assert refused.headers["retry-after"] == "7", refused.headers
        assert "full" in refused.json()["detail"], refused.text
        assert "Redis unavailable" not in service.log("api")
