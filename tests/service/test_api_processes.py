"""More than one API process on one port (``MOTIONSYNTH_API_WORKERS``, a README claim with no
test before): each serves, they share the one Redis, and losing one loses no service."""

from __future__ import annotations

import os
import signal
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from redis import Redis
from stack_support import OWN_REDIS_URL

from service.processes import LocalService, child_pids, wait_until

pytestmark = pytest.mark.stack


@pytest.fixture
def two_apis(tmp_path: Path) -> Iterator[LocalService]:
    with Redis.from_url(OWN_REDIS_URL) as redis:
        redis.flushdb()
    try:
        with LocalService(OWN_REDIS_URL, workers=0, log_dir=tmp_path,
                          settings={"api_workers": 2}) as service:
            yield service
    finally:
        with Redis.from_url(OWN_REDIS_URL) as redis:
            redis.flushdb()


def _api_processes(service: LocalService) -> list[int]:
    """uvicorn's worker processes (multiprocessing's spawned children; its resource tracker,
    the other child, serves nothing)."""
    def spawned(pid: int) -> bool:
        try:
            return b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes()
        except OSError:
            return False

    return sorted(pid for pid in child_pids(service.processes["api"].pid) if spawned(pid))


def test_two_api_processes_serve_one_port_and_survive_losing_one(
    two_apis: LocalService, paper_body: dict[str, Any]
) -> None:
    wait_until(lambda: len(_api_processes(two_apis)) == 2, 60, "two API processes")
    first, second = _api_processes(two_apis)
    # A connection per request, so that the kernel hands each to either process.
    fresh = {"Connection": "close"}
    with httpx.Client(base_url=two_apis.base_url, timeout=30, headers=fresh) as client:
        # Created through either process, read through either: one store.
        ids = [client.post("/v1/syntheses", json=dict(paper_body, starts=1)).json()["id"]
               for _ in range(10)]
        for sid in ids:
            assert client.get(f"/v1/syntheses/{sid}").json()["status"] == "queued"
    os.kill(first, signal.SIGKILL)
    with httpx.Client(base_url=two_apis.base_url, timeout=30, headers=fresh) as client:
        # The other process answers meanwhile.
        for sid in ids:
            assert client.get(f"/v1/syntheses/{sid}").status_code == 200
        # uvicorn's supervisor replaces the lost process.
        wait_until(lambda: len(_api_processes(two_apis)) == 2 and first not in _api_processes(two_apis),
                   60, "uvicorn to replace the killed API process")
        assert second in _api_processes(two_apis)
        for sid in ids:
            assert client.delete(f"/v1/syntheses/{sid}").json()["status"] == "canceled"
