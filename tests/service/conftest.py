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
def stack(
    tmp_path_factory: pytest.TempPathFactory, request: pytest.FixtureRequest
) -> Iterator[LocalService]:
    """API (``motionsynth serve`` with REDIS_URL) and two ``motionsynth worker`` processes."""
    conn = _redis_or_fail(REDIS_URL)
    conn.flushdb()
    service = LocalService(
        REDIS_URL, workers=2, log_dir=tmp_path_factory.mktemp("stack"), settings=STACK_SETTINGS
    )
    try:
        with service:
            request.session.stash[STACK_KEY] = service
            yield service
    finally:
        if STACK_KEY in request.session.stash:
            del request.session.stash[STACK_KEY]
        conn.flushdb()
        conn.close()


STACK_KEY = pytest.StashKey[LocalService]()
"""Where the session's stack is kept while it runs, for :func:`stack_logs_hold_no_traceback`."""


def _log_sizes(service: LocalService | None) -> dict[str, int]:
    if service is None:
        return {}
    return {name: len(service.log(name)) for name in ["api", *service.worker_names]}


@pytest.fixture(autouse=True, scope="module")
def stack_logs_hold_no_traceback(request: pytest.FixtureRequest) -> Iterator[None]:
    """After each module that used the stack: what the module added to its logs holds no
    traceback (a 500, a crashed job, a handler that raised), attributed to that module."""
    before = _log_sizes(request.session.stash.get(STACK_KEY, None))
    yield
    service = request.session.stash.get(STACK_KEY, None)
    if service is None:
        return
    for name in ["api", *service.worker_names]:
        added = service.log(name)[before.get(name, 0):]
        assert "Traceback" not in added, (request.module.__name__, name, added[-3000:])


@pytest.fixture
def client(stack: LocalService) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=stack.base_url, timeout=30) as c:
        yield c


@pytest.fixture
def paper_body() -> dict[str, Any]:
    """The paper's planar RR task (10 locations) as a request body."""
    body: dict[str, Any] = json.loads(EXAMPLE.read_text())
    return body
