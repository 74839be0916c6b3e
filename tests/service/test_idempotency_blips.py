"""An Idempotency-Key that a Redis pause or a dead API process cannot wedge (issue 21, item 3).

Each test runs an API of its own (no workers: only what is stored matters) on a private
redis-server that it SIGSTOPs. The key's claim and the synthesis are stored in one
transaction, so a retry with the same key and body finds either both (the first
synthesis, replayed) or neither (a fresh accept), never a claim without a synthesis.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from redis import Redis

from service.processes import DurableRedis, LocalService, wait_until
from tests.private_redis import private_redis

KEY = {"Idempotency-Key": "blip-proof-7"}
QUICK = {"starts": 4, "seed": 3}


@pytest.fixture
def paused_redis(tmp_path: Path) -> Iterator[DurableRedis]:
    with private_redis(tmp_path / "redis-data") as server:
        yield server


def _retries_agree(client: httpx.Client, body: dict[str, Any], rounds: int = 5) -> str:
    """POST the keyed body ``rounds`` times; each must be accepted (202) or replayed (200
    or 202 with the replay header), all with one id; return it."""
    ids = set()
    for _ in range(rounds):
        response = client.post("/v1/syntheses", json=body, headers=KEY)
        assert response.status_code in (200, 202), response.text
        ids.add(response.json()["id"])
    assert len(ids) == 1, ids
    (synthesis_id,) = ids
    assert client.get(f"/v1/syntheses/{synthesis_id}").status_code == 200
    return synthesis_id


def _idempotency_claims(url: str) -> list[bytes]:
    with Redis.from_url(url) as redis:
        return [redis.get(k) or b"" for k in redis.scan_iter(match="motionsynth:idem:*")]


def test_a_redis_pause_during_a_keyed_post_leaves_retries_working(
    paused_redis: DurableRedis, tmp_path: Path, paper_body: dict[str, Any]
) -> None:
    body = dict(paper_body, **QUICK)
    with LocalService(paused_redis.url, workers=0, log_dir=tmp_path) as api:
        with httpx.Client(base_url=api.base_url, timeout=60) as client:
            assert paused_redis.process is not None
            paused_redis.process.send_signal(signal.SIGSTOP)
            try:
                during = client.post("/v1/syntheses", json=body, headers=KEY)
            finally:
                paused_redis.process.send_signal(signal.SIGCONT)
            assert during.status_code == 503, during.text
            assert during.headers["retry-after"]
            synthesis_id = _retries_agree(client, body)
    (claim,) = _idempotency_claims(paused_redis.url)
    assert claim.decode().startswith(f"{synthesis_id}:"), claim


def test_an_api_killed_between_claim_and_store_leaves_no_wedge(
    paused_redis: DurableRedis, tmp_path: Path, paper_body: dict[str, Any]
) -> None:
    """The API is SIGKILLed while its keyed POST waits on a stopped Redis: whatever it had
    sent is executed when Redis runs again, with nobody left to finish the POST."""
    body = dict(paper_body, **QUICK)
    with LocalService(paused_redis.url, workers=0, log_dir=tmp_path) as api:
        answers: list[Any] = []

        def post() -> None:
            try:
                with httpx.Client(base_url=api.base_url, timeout=60) as client:
                    answers.append(client.post("/v1/syntheses", json=body, headers=KEY))
            except httpx.HTTPError as exc:  # the API died under it: the expected end
                answers.append(exc)

        assert paused_redis.process is not None
        paused_redis.process.send_signal(signal.SIGSTOP)
        try:
            poster = threading.Thread(target=post)
            poster.start()
            # The POST is waiting on Redis once the API process has a connection to it
            # with unread bytes; a second is ample (its timeout is two).
            poster.join(1.0)
            api.kill("api")
        finally:
            paused_redis.process.send_signal(signal.SIGCONT)
        poster.join(30)
        assert answers and not isinstance(answers[0], httpx.Response), answers
        api.restart("api")
        with httpx.Client(base_url=api.base_url, timeout=60) as client:
            wait_until(lambda: client.get("/readyz").status_code == 200, 120, "the API again",
                       interval=0.2)
            synthesis_id = _retries_agree(client, body)
    (claim,) = _idempotency_claims(paused_redis.url)
    assert claim.decode().startswith(f"{synthesis_id}:"), claim
