"""Constants and helpers of the service tests (importable, unlike conftest.py)."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import httpx

REDIS_URL = os.environ["MOTIONSYNTH_TEST_REDIS_URL"] + "/12"
"""Database 12 of the test run's own redis-server (tests/conftest.py): flushed when the stack
starts and when it stops."""

OWN_REDIS_URL = os.environ["MOTIONSYNTH_TEST_REDIS_URL"] + "/11"
"""Database 11: for a test that starts a service with workers of its own, flushed before and
after. Never the stack's database: its workers would share the queue with the stack's, and
a ``worker-1`` of its own takes the name of the stack's over."""

KEYED_REDIS_URL = os.environ["MOTIONSYNTH_TEST_REDIS_URL"] + "/14"
"""Database 14: the API with keys of tests/service/test_auth.py, flushed before and after.
Each stack has a database of its own (12 the shared stack, 11 a test's own service, 10
schemathesis', 13 the worker tests'), so that no flush or quota count sees another's
syntheses; test_auth.py and OWN_REDIS_URL once shared 11."""

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "planar_rr.json"

# Settings of the stack under test: small chunks (so that 32 starts make 8 chunks and both
# workers get some), and limits low enough to test without huge bodies.
STACK_SETTINGS = {
    "chunk_size": 4,
    "max_starts": 5000,
    "max_locations": 50,
    "max_body_bytes": 200_000,
    "cors_origins": "http://client.example",
    "max_batch": 10,
}

FINAL = {"finished", "failed", "canceled"}


def wait_final(client: httpx.Client, synthesis_id: str, timeout: float = 180) -> dict[str, Any]:
    """Poll a synthesis until its status is final; return its last view."""
    deadline = time.monotonic() + timeout
    while True:
        view: dict[str, Any] = client.get(f"/v1/syntheses/{synthesis_id}").raise_for_status().json()
        if view["status"] in FINAL:
            return view
        if time.monotonic() > deadline:
            raise TimeoutError(
                f"synthesis {synthesis_id} still {view['status']}: {view['progress']}"
            )
        time.sleep(0.1)
