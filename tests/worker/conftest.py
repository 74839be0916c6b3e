"""Fixtures of the worker tests: a real Redis on a dedicated, flushed database (rq's way)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

import pytest
from redis import Redis
from worker_support import EXAMPLE, REDIS_URL


@pytest.fixture
def redis_conn() -> Iterator[Redis]:
    """A client on the test database, flushed around the test."""
    conn = Redis.from_url(REDIS_URL)
    try:
        conn.ping()
    except Exception as exc:
        conn.close()
        pytest.fail(f"these tests need a real Redis at {REDIS_URL} (.ci/run starts one): {exc}")
    conn.flushdb()
    yield conn
    conn.flushdb()
    conn.close()


@pytest.fixture
def paper_body() -> dict[str, Any]:
    """The paper's planar RR task (10 locations) as a request body."""
    body: dict[str, Any] = json.loads(EXAMPLE.read_text())
    return body
