"""``python -m worker.health``, docker-compose.yml's worker healthcheck, with a real worker."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from redis import Redis
from rq import Worker
from worker_support import REDIS_URL, worker_process

from service.processes import wait_until

pytestmark = pytest.mark.process


def _check(**env: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "worker.health"],
        env={**os.environ, "REDIS_URL": REDIS_URL, **env},
        capture_output=True, text=True, timeout=60,
    )


def test_healthy_exactly_while_a_worker_of_this_host_is_registered(redis_conn: Redis) -> None:
    before = _check()
    assert before.returncode == 1 and "no worker of" in before.stderr
    with worker_process("health") as process:
        wait_until(lambda: "health" in {w.name for w in Worker.all(connection=redis_conn)},
                   60, "the worker to register", alive=process)
        assert _check().returncode == 0
    # A worker that stopped took its registration with it (as one that stops heartbeating
    # loses it after worker_ttl).
    after = _check()
    assert after.returncode == 1, after.stderr


def test_an_unreachable_redis_is_unhealthy_and_no_url_is_printed(redis_conn: Redis) -> None:
    from service.processes import free_port

    url = f"redis://:s3cret@127.0.0.1:{free_port()}/0"
    done = _check(REDIS_URL=url)
    assert done.returncode == 1 and "Redis failed" in done.stderr
    assert "s3cret" not in done.stderr and "127.0.0.1" not in done.stderr
