"""docker-compose.yml's Redis users (deploy/redis/users.acl), run for real: the shipped start
script renders them from secret files, the API runs as ``api`` and the workers as
``worker``, and neither may administer the server (issue 21, items 4 and 6).

No Docker engine is needed: the script and the ACL file are the ones compose mounts, run
here by ``sh`` against the suite's ``redis-server`` executable.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from acl_support import AclRedis, acl_redis_server
from redis import Redis
from redis.exceptions import AuthenticationError, NoPermissionError, ResponseError
from stack_support import EXAMPLE, wait_final

from service.processes import LocalService, wait_until

pytestmark = [pytest.mark.stack, pytest.mark.process]

KEY = "acl-test-key-0123456789"

FORBIDDEN = [
    ("CONFIG", "GET", "*"), ("CONFIG", "SET", "maxmemory", "1"), ("FLUSHALL",), ("FLUSHDB",),
    ("MODULE", "LIST"), ("DEBUG", "SLEEP", "0"), ("ACL", "LIST"), ("KEYS", "*"),
    ("REPLICAOF", "NO", "ONE"), ("SCRIPT", "FLUSH"), ("CLIENT", "KILL", "ID", "1"),
    ("SWAPDB", "0", "1"), ("BGSAVE",), ("SAVE",), ("SHUTDOWN", "NOSAVE"),
]
"""Commands that would hand over the server (each needs -@admin or -@dangerous to go)."""


@pytest.fixture(scope="module")
def acl_redis(tmp_path_factory: pytest.TempPathFactory) -> Iterator[AclRedis]:
    with acl_redis_server(tmp_path_factory.mktemp("acl-redis")) as server:
        yield server


def test_the_rendered_acl_holds_hashes_not_passwords(acl_redis: AclRedis) -> None:
    text = acl_redis.rendered.read_text()
    for password in acl_redis.passwords.values():
        assert password not in text
    assert "_PASSWORD_HASH@" not in text  # every placeholder was filled
    assert oct(acl_redis.rendered.stat().st_mode & 0o777) == "0o600"


def test_nobody_gets_in_without_a_user(acl_redis: AclRedis) -> None:
    with Redis(port=acl_redis.port) as anonymous, pytest.raises((AuthenticationError, ResponseError)):
        anonymous.ping()
    with Redis(port=acl_redis.port, username="healthcheck", password="x") as health:
        assert health.ping()
        with pytest.raises(NoPermissionError):
            health.get("motionsynth:owner-secret")
    with pytest.raises(AuthenticationError):
        Redis(port=acl_redis.port, username="api", password="wrong").ping()


@pytest.mark.parametrize("user", ["api", "worker"])
def test_neither_user_may_administer_the_server(acl_redis: AclRedis, user: str) -> None:
    with acl_redis.client(user) as redis:
        for command in FORBIDDEN:
            with pytest.raises(NoPermissionError):
                redis.execute_command(*command)
        with pytest.raises(NoPermissionError):
            redis.set("someone-elses:key", 1)
        with pytest.raises(NoPermissionError):
            redis.publish("someone-elses-channel", "x")
        assert redis.ping()
        assert redis.set("motionsynth:acl-test", 1) and redis.delete("motionsynth:acl-test")
        assert redis.info("memory")["used_memory"] > 0  # the admission's read


def test_the_stack_runs_under_the_api_and_worker_users(acl_redis: AclRedis, tmp_path: Path) -> None:
    """A synthesis, its events, trace, pictures, a listing, a batch, an idempotent retry, and
    the cancel of a running chunk (rq's stop command: a PUBLISH on rq:pubsub:<worker>)."""
    body: dict[str, Any] = json.loads(EXAMPLE.read_text())
    service = LocalService(
        acl_redis.url("api"),
        workers=2,
        log_dir=tmp_path,
        settings={"chunk_size": 4, "api_keys": KEY, "open": "0"},
        role_env={"api": acl_redis.role_env("api"), "worker": acl_redis.role_env("worker")},
        probe_url=acl_redis.url("worker", with_password=True),
    )
    with service, httpx.Client(base_url=service.base_url, timeout=60, headers={"X-API-Key": KEY}) as client:
        sid = client.post("/v1/syntheses", json=dict(body, starts=16)).raise_for_status().json()["id"]
        # Waited for first, with a deadline: a denied write leaves a synthesis running for
        # good (its chunks fail, its fan-in cannot settle), and a stream would wait with it.
        view = wait_final(client, sid, timeout=120)
        assert view["status"] == "finished" and view["progress"]["done"] == 16, view
        with client.stream("GET", f"/v1/syntheses/{sid}/events") as stream:
            names = [line for line in stream.iter_lines() if line.startswith("event:")]
        assert names[-1] == "event: finished", names
        assert len(client.get(f"/v1/syntheses/{sid}/trace").json()["starts"]) == 16
        assert client.get(f"/v1/syntheses/{sid}/plot.svg").status_code == 200
        assert sid in {item["id"] for item in client.get("/v1/syntheses").json()["items"]}
        retry = {"Idempotency-Key": "acl-1"}
        first = client.post("/v1/syntheses", json=dict(body, starts=4), headers=retry).json()["id"]
        assert client.post("/v1/syntheses", json=dict(body, starts=4), headers=retry).json()["id"] == first
        batch = client.post("/v1/syntheses:batch", json={"requests": [dict(body, starts=4)]}).json()
        for other in [first, batch["items"][0]["id"]]:
            assert wait_final(client, other)["status"] == "finished"
        heavy = dict(body, starts=2, options={"inner": "grid", "grid": 2048, "max_iterations": 50})
        hid = client.post("/v1/syntheses", json=heavy).json()["id"]
        wait_until(lambda: client.get(f"/v1/syntheses/{hid}").json()["chunks"]["running"] > 0,
                   60, "the heavy chunk to run")
        assert client.delete(f"/v1/syntheses/{hid}").json()["status"] == "canceled"
        with acl_redis.client("worker") as redis:
            from rq import Worker

            wait_until(lambda: not [w for w in Worker.all(connection=redis) if w.get_current_job_id()],
                       60, "the canceled chunk's horse to stop")
        metrics = client.get("/metrics").text
        assert "motionsynth" in metrics
        assert client.get("/readyz").json()["status"] == "ready"
    for name in ["api", *service.worker_names]:
        log = service.log(name)
        assert "NOPERM" not in log and "no permissions" not in log, (name, log[-3000:])
        assert "Traceback" not in log, (name, log[-3000:])
