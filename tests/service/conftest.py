"""The live stack of the service tests: real Redis (db 12), real workers, real uvicorn.

One stack serves the whole session, because starting processes is the slow part; each test
works on its own syntheses and waits for them to end, so tests do not disturb each other.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from redis import Redis
from stack_support import EXAMPLE, REDIS_URL, STACK_SETTINGS

from service.processes import LocalService


def _redis_or_fail(url: str) -> Redis:
    conn = Redis.from_url(url)
    try:
        conn.ping()
    except Exception as exc:
        conn.close()
        pytest.fail(f"these tests need a real Redis at {url} (.ci/run starts one): {exc}")
    return conn


@pytest.fixture(scope="session")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LocalService]:
    """API (``motionsynth serve`` with REDIS_URL) and two ``motionsynth worker`` processes."""
    conn = _redis_or_fail(REDIS_URL)
    conn.flushdb()
    service = LocalService(
        REDIS_URL, workers=2, log_dir=tmp_path_factory.mktemp("stack"), settings=STACK_SETTINGS
    )
    try:
        with service:
            yield service
    finally:
        conn.flushdb()
        conn.close()


@pytest.fixture
def client(stack: LocalService) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=stack.base_url, timeout=30) as c:
        yield c


@pytest.fixture
def paper_body() -> dict[str, Any]:
    """The paper's planar RR task (10 locations) as a request body."""
    body: dict[str, Any] = json.loads(EXAMPLE.read_text())
    return body
