"""With Redis gone, the API answers 503 with a clear message, fast; it never hangs or 500s."""

from __future__ import annotations

import shutil
import signal
import subprocess
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import httpx
import pytest

from service.processes import LocalService, free_port, spawn, stop, wait_until
from worker.settings import Settings

REDIS_TIMEOUT = Settings().redis_timeout
"""The API's Redis socket timeout (connect and read), 2 s unless the environment says."""

QUICK = 1.5 * 2 * 2 * REDIS_TIMEOUT
"""Seconds within which an answer counts as quick, not hung: the API's client tries a
command twice (one retry), each try a connect and a read of up to REDIS_TIMEOUT; half as
much again for a loaded 2-core machine. redis-py's own default (10 retries with backoff)
would take over 40 s."""


@pytest.fixture
def api_with_its_own_redis(
    tmp_path: Path,
) -> Iterator[tuple[LocalService, subprocess.Popen[bytes]]]:
    """An API (no workers) on a private redis-server that the test can kill."""
    executable = shutil.which("redis-server")
    if executable is None:
        pytest.skip("needs redis-server on PATH")
    port = free_port()
    workdir = tempfile.mkdtemp(dir=tmp_path)
    redis = spawn(
        [executable, "--port", str(port), "--bind", "127.0.0.1", "--save", "", "--dir", workdir],
        stdout=subprocess.DEVNULL,
    )
    try:
        with LocalService(f"redis://127.0.0.1:{port}/0", workers=0, log_dir=tmp_path) as api:
            yield api, redis
    finally:
        stop(redis, "redis-server")


def _timed(call: Any) -> tuple[httpx.Response, float]:
    t0 = time.monotonic()
    response = call()
    return response, time.monotonic() - t0


def test_post_answers_503_when_redis_dies(
    api_with_its_own_redis: tuple[LocalService, subprocess.Popen[bytes]],
    paper_body: dict[str, Any],
) -> None:
    api, redis = api_with_its_own_redis
    with httpx.Client(base_url=api.base_url, timeout=30) as client:
        assert client.post("/v1/syntheses", json=paper_body).status_code == 202
        redis.send_signal(signal.SIGKILL)
        redis.wait()

        response, took = _timed(lambda: client.post("/v1/syntheses", json=paper_body))
        assert response.status_code == 503, response.text
        assert "Redis" in response.json()["detail"] and took < QUICK
        assert response.headers["retry-after"]

        response, took = _timed(lambda: client.get("/v1/syntheses/0123456789abcdef0123456789abcdef"))
        assert response.status_code == 503 and took < QUICK

        ready, took = _timed(lambda: client.get("/readyz"))
        assert ready.status_code == 503 and took < QUICK
        assert ready.json()["status"] == "unavailable"
        # Anyone may read /readyz: it names no address (the probe saw 127.0.0.1:6391).
        redis_port = urlsplit(api.redis_url).port
        assert "127.0.0.1" not in ready.text and f":{redis_port}" not in ready.text, ready.text
        assert client.get("/healthz").json() == {"status": "ok", "redis": None}

        # Bad input is still a 422: validation comes before any Redis call.
        assert client.post("/v1/syntheses", json={"chain": "nope"}).status_code == 422


def test_an_api_started_without_a_redis_answers_503(
    tmp_path: Path, paper_body: dict[str, Any]
) -> None:
    """Nothing ever listened on the port: readiness waits in vain, POST still answers quickly."""
    api = LocalService(f"redis://127.0.0.1:{free_port()}/0", workers=0, log_dir=tmp_path)
    api.start(wait=False)  # its readiness probe would wait in vain
    try:
        with httpx.Client(base_url=api.base_url, timeout=30) as client:
            wait_until(lambda: client.get("/healthz").status_code == 200, 60, "the API")
            response, took = _timed(lambda: client.post("/v1/syntheses", json=paper_body))
            assert response.status_code == 503 and took < QUICK
            assert "unavailable" in response.json()["detail"]
    finally:
        api.stop()
