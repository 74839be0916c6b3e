"""API keys, owners and quotas, on a live API with keys set (no workers: syntheses stay
queued, which is what the quota counts)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from redis import Redis
from stack_support import KEYED_REDIS_URL

from service.processes import LocalService
from worker.storage import SynthesisStore

ALICE, BOB = "alice-key-0123456789abcdef", "bob-key-fedcba9876543210"
QUOTA = 3


@pytest.fixture(scope="module")
def keyed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LocalService]:
    with Redis.from_url(KEYED_REDIS_URL) as redis:
        redis.flushdb()
    service = LocalService(
        KEYED_REDIS_URL,
        workers=0,
        log_dir=tmp_path_factory.mktemp("keyed"),
        settings={"api_keys": f"{ALICE}, {BOB}", "max_active_per_key": QUOTA},
    )
    try:
        with service:
            yield service
    finally:
        with Redis.from_url(KEYED_REDIS_URL) as redis:
            redis.flushdb()


def _client(service: LocalService, key: str | None) -> httpx.Client:
    headers = {"X-API-Key": key} if key is not None else {}
    return httpx.Client(base_url=service.base_url, timeout=30, headers=headers)


@pytest.mark.parametrize("key", [None, "", "wrong", ALICE + "x", ALICE[:-1]])
@pytest.mark.parametrize(
    ("method", "path"),
    [
        ("POST", "/v1/syntheses"),
        ("GET", "/v1/syntheses/0123456789abcdef0123456789abcdef"),
        ("GET", "/v1/syntheses/0123456789abcdef0123456789abcdef/trace"),
        ("GET", "/v1/syntheses/0123456789abcdef0123456789abcdef/events"),
        ("DELETE", "/v1/syntheses/0123456789abcdef0123456789abcdef"),
        ("POST", "/v1/evaluate"),
        ("GET", "/v1/chains"),
    ],
)
def test_v1_without_a_valid_key_answers_401(
    keyed: LocalService, paper_body: dict[str, Any], method: str, path: str, key: str | None
) -> None:
    with _client(keyed, key) as client:
        response = client.request(method, path, json=paper_body if method == "POST" else None)
    assert response.status_code == 401, response.text
    assert response.headers["www-authenticate"].startswith("APIKey")
    assert "X-API-Key" in response.json()["detail"]


@pytest.mark.parametrize(
    "content",
    [b"{not json", b"\xff\xfe", b"[" * 10_000, b'{"chain": "planar_rr"}'],
    ids=["bad-json", "not-utf8", "deep", "invalid"],
)
@pytest.mark.parametrize("key", [None, "wrong"])
def test_the_key_is_checked_before_the_body_is_read(
    keyed: LocalService, content: bytes, key: str | None
) -> None:
    """No key and bad JSON got a 422 with the parser's detail, before the 401."""
    headers = {"content-type": "application/json"}
    with _client(keyed, key) as client:
        for path in ("/v1/syntheses", "/v1/syntheses:batch", "/v1/evaluate"):
            response = client.post(path, content=content, headers=headers)
            assert response.status_code == 401, (path, response.text)
            assert response.json() == {
                "detail": "a valid API key is required in the X-API-Key header"
            }


def test_probes_and_the_page_stay_open(keyed: LocalService) -> None:
    with _client(keyed, None) as client:
        assert client.get("/healthz").status_code == 200
        assert client.get("/readyz").status_code == 200
        assert client.get("/").status_code == 200
        assert client.get("/openapi.json").status_code == 200


def test_another_keys_synthesis_is_not_found_anywhere(
    keyed: LocalService, paper_body: dict[str, Any]
) -> None:
    with _client(keyed, ALICE) as alice, _client(keyed, BOB) as bob:
        created = alice.post("/v1/syntheses", json=dict(paper_body, starts=1))
        assert created.status_code == 202, created.text
        sid = created.json()["id"]
        assert alice.get(f"/v1/syntheses/{sid}").status_code == 200
        unknown = bob.get("/v1/syntheses/0123456789abcdef0123456789abcdef")
        for method, path in [
            ("GET", f"/v1/syntheses/{sid}"),
            ("GET", f"/v1/syntheses/{sid}/trace"),
            ("GET", f"/v1/syntheses/{sid}/events"),
            ("DELETE", f"/v1/syntheses/{sid}"),
        ]:
            response = bob.request(method, path)
            # Exactly what an id that does not exist answers, so ids cannot be probed.
            assert response.status_code == 404, (method, path, response.text)
            assert response.json()["detail"].replace(sid, "X") == unknown.json()[
                "detail"
            ].replace("0123456789abcdef0123456789abcdef", "X")
        assert alice.get(f"/v1/syntheses/{sid}").json()["status"] == "queued"  # not canceled
        assert alice.delete(f"/v1/syntheses/{sid}").json()["status"] == "canceled"


def test_the_owner_is_a_keyed_hash_and_no_key_is_stored_or_logged(
    keyed: LocalService, paper_body: dict[str, Any]
) -> None:
    with _client(keyed, BOB) as bob:
        sid = bob.post("/v1/syntheses", json=dict(paper_body, starts=1)).json()["id"]
        bob.delete(f"/v1/syntheses/{sid}")
    with Redis.from_url(KEYED_REDIS_URL) as redis:
        owner = redis.hget(SynthesisStore.key(sid), "owner")
        assert owner is not None and len(owner) == 64  # hex HMAC-SHA256
        dump = b"".join(
            redis.dump(key) or b"" for key in redis.scan_iter(count=1000)
        )
    for key in (ALICE, BOB):
        assert key.encode() not in dump
        assert key not in keyed.log("api")
    assert "open, without authentication" not in keyed.log("api")


def test_ids_carry_at_least_122_random_bits(keyed: LocalService, paper_body: dict[str, Any]) -> None:
    with _client(keyed, ALICE) as alice:
        sid = alice.post("/v1/syntheses", json=dict(paper_body, starts=1)).json()["id"]
        alice.delete(f"/v1/syntheses/{sid}")
    assert len(sid) == 32 and int(sid, 16) >> 76 & 0xF == 4  # a uuid4: 122 random bits


def test_a_key_past_its_quota_answers_429_and_others_are_not_affected(
    keyed: LocalService, paper_body: dict[str, Any]
) -> None:
    body = dict(paper_body, starts=1)
    with _client(keyed, ALICE) as alice, _client(keyed, BOB) as bob:
        for sid in _active_ids(alice):
            alice.delete(f"/v1/syntheses/{sid}")
        ids = [alice.post("/v1/syntheses", json=body).json()["id"] for _ in range(QUOTA)]
        refused = alice.post("/v1/syntheses", json=body)
        assert refused.status_code == 429, refused.text
        assert int(refused.headers["retry-after"]) > 0
        assert str(QUOTA) in refused.json()["detail"]
        accepted = bob.post("/v1/syntheses", json=body)
        assert accepted.status_code == 202
        # A canceled synthesis no longer counts.
        alice.delete(f"/v1/syntheses/{ids[0]}")
        again = alice.post("/v1/syntheses", json=body)
        assert again.status_code == 202
        for sid in [*ids[1:], again.json()["id"]]:
            alice.delete(f"/v1/syntheses/{sid}")
        bob.delete(f"/v1/syntheses/{accepted.json()['id']}")


def _active_ids(client: httpx.Client) -> list[str]:
    # The test's own bookkeeping through Redis (this database belongs to these tests).
    with Redis.from_url(KEYED_REDIS_URL) as redis:
        return [
            k.decode().split(":")[2].strip("{}")
            for k in redis.scan_iter("motionsynth:syn:*")
            if k.count(b":") == 2 and redis.hget(k, "status") in (b"queued", b"running")
        ]


def test_openapi_declares_the_api_key_scheme(keyed: LocalService) -> None:
    with _client(keyed, None) as client:
        spec = client.get("/openapi.json").json()
    schemes = spec["components"]["securitySchemes"]
    assert any(s["type"] == "apiKey" and s["name"] == "X-API-Key" for s in schemes.values())
    post = spec["paths"]["/v1/syntheses"]["post"]
    assert post["security"] and "401" in post["responses"] and "429" in post["responses"]
    assert "security" not in spec["paths"]["/healthz"]["get"]


def test_open_mode_says_so_once_at_start(stack: LocalService) -> None:
    assert stack.log("api").count("the service is open, without authentication") == 1


@pytest.mark.parametrize("presented", ["k1-aaaa", "k2-bbbb", "k3-cccc", "k2-bbb", "", "x" * 500])
def test_keys_are_compared_in_constant_time(
    monkeypatch: pytest.MonkeyPatch, presented: str
) -> None:
    """Every configured key is compared, each with hmac.compare_digest, whichever matches:
    neither a short-circuit after the match nor ``==`` (whose time tells how much of a key
    matched)."""
    import hmac

    from service import auth

    keys = ("k1-aaaa", "k2-bbbb", "k3-cccc")
    compared: list[tuple[bytes, bytes]] = []
    real = hmac.compare_digest

    def counting(a: bytes, b: bytes) -> bool:
        assert isinstance(a, bytes) and isinstance(b, bytes)  # str would allow only ASCII
        compared.append((a, b))
        return real(a, b)

    monkeypatch.setattr(auth.hmac, "compare_digest", counting)
    found = auth.match_key(presented, keys)
    assert found == (presented if presented in keys else None)
    assert [b for _, b in compared] == [k.encode() for k in keys]
    assert all(a == presented.encode() for a, _ in compared)


def test_the_owner_is_a_keyed_hash_of_the_key() -> None:
    from service.auth import owner_of

    assert owner_of("k1-aaaa", b"s") != owner_of("k1-aaaa", b"t") != "k1-aaaa"


@pytest.mark.stack
def test_the_owner_hash_survives_an_api_restart(tmp_path: Path, paper_body: dict[str, Any]) -> None:
    settings = {"api_keys": ALICE}
    with Redis.from_url(KEYED_REDIS_URL) as redis:
        redis.delete("motionsynth:owner-secret")
    with LocalService(KEYED_REDIS_URL, workers=0, log_dir=tmp_path, settings=settings) as api:
        with _client(api, ALICE) as alice:
            sid = alice.post("/v1/syntheses", json=dict(paper_body, starts=1)).json()["id"]
    with LocalService(KEYED_REDIS_URL, workers=0, log_dir=tmp_path, settings=settings) as api:
        with _client(api, ALICE) as alice:
            assert alice.get(f"/v1/syntheses/{sid}").status_code == 200
            alice.delete(f"/v1/syntheses/{sid}")


def test_an_idempotency_key_is_per_owner_and_kept_a_day(
    keyed: LocalService, paper_body: dict[str, Any]
) -> None:
    """The same Idempotency-Key and body from two keys are two syntheses (a key cannot reach
    another's through a guessed Idempotency-Key), and a retry within the day gets the first."""
    from worker import constants as c
    from worker.storage import SynthesisStore

    body, retry = dict(paper_body, starts=1), {"Idempotency-Key": "same-for-both"}
    with _client(keyed, ALICE) as alice, _client(keyed, BOB) as bob:
        for sid in _active_ids(alice):
            alice.delete(f"/v1/syntheses/{sid}")
        first = alice.post("/v1/syntheses", json=body, headers=retry)
        again = alice.post("/v1/syntheses", json=body, headers=retry)
        other = bob.post("/v1/syntheses", json=body, headers=retry)
        assert first.status_code == 202 and again.status_code in (200, 202), again.text
        assert again.json()["id"] == first.json()["id"]
        assert again.headers.get("idempotent-replayed") == "true"
        assert other.status_code == 202 and other.json()["id"] != first.json()["id"]
        assert "idempotent-replayed" not in other.headers
        with Redis.from_url(KEYED_REDIS_URL) as redis:
            for client, sid in ((alice, first.json()["id"]), (bob, other.json()["id"])):
                owner = redis.hget(SynthesisStore.key(sid), "owner").decode()  # type: ignore[union-attr]
                ttl = redis.ttl(SynthesisStore.idempotency_key(owner, "same-for-both"))
                assert c.IDEMPOTENCY_TTL - 60 <= ttl <= c.IDEMPOTENCY_TTL, ttl
                client.delete(f"/v1/syntheses/{sid}")


def test_a_refused_request_is_counted_in_the_metrics(keyed: LocalService) -> None:
    with _client(keyed, None) as client:
        assert client.post("/v1/evaluate", content=b"{bad").status_code == 401
        text = client.get("/metrics").text
    assert any('status="401"' in line and not line.startswith("#") for line in text.splitlines())
