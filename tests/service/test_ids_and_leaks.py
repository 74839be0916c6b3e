"""Ids are checked by their pattern, and nothing an anonymous caller sees names Redis
(issue 21, item 5), on the live stack.

A probe found ``GET /v1/syntheses/{id}:chunks`` answering 500 (the path reached a hash of
chunk records as if it were a synthesis), ``{id}:request`` answering 503 with warnings in
the log (an outage signal any client could fake), and another key's ``{id}:chunks`` a 500
where an unknown id is a 404.
"""

from __future__ import annotations

import json
import re
from typing import Any

import httpx
import pytest
from redis import Redis
from stack_support import EXAMPLE, REDIS_URL, wait_final

from service.deps import SYNTHESIS_ID_PATTERN
from service.processes import LocalService

UNKNOWN = "0123456789abcdef0123456789abcdef"

PARTS = (":chunks", ":starts", ":request", ":result", ":shared", ":objectives", ":appraised", "x", "-chunk-0")
"""Suffixes that name a synthesis' other keys or jobs (the scan below adds any new one)."""


def _unknown_detail(client: httpx.Client) -> str:
    detail: str = client.get(f"/v1/syntheses/{UNKNOWN}").json()["detail"]
    return detail.replace(UNKNOWN, "<id>")


@pytest.fixture(scope="module")
def finished_id(stack: LocalService) -> str:
    """A finished synthesis of the paper's task: every key of the layout exists for it."""
    body: dict[str, Any] = json.loads(EXAMPLE.read_text())
    with httpx.Client(base_url=stack.base_url, timeout=30) as client:
        created = client.post("/v1/syntheses", json=dict(body, starts=4))
        sid: str = created.raise_for_status().json()["id"]
        assert wait_final(client, sid)["status"] == "finished"
    return sid


def _suffixes(sid: str) -> set[str]:
    """Every way the stack's Redis spells a key beside this synthesis' own."""
    with Redis.from_url(REDIS_URL) as redis:
        keys = [k.decode() for k in redis.scan_iter(f"*{sid}*", count=1000)]
    found = {key.split(sid, 1)[1] for key in keys} - {""}
    assert found, keys  # the layout has per-synthesis keys; the test must see them
    return found | set(PARTS)


def test_every_path_beside_an_id_answers_404_like_an_unknown_id(
    client: httpx.Client, stack: LocalService, finished_id: str
) -> None:
    expected = _unknown_detail(client)
    warnings_before = stack.log("api").count("Redis unavailable")
    for suffix in sorted(_suffixes(finished_id)):
        bad = finished_id + suffix
        for method, path in [
            ("GET", f"/v1/syntheses/{bad}"),
            ("GET", f"/v1/syntheses/{bad}/trace"),
            ("GET", f"/v1/syntheses/{bad}/events"),
            ("GET", f"/v1/syntheses/{bad}/plot.svg"),
            ("DELETE", f"/v1/syntheses/{bad}"),
        ]:
            response = client.request(method, path)
            assert response.status_code == 404, (method, path, response.text)
            assert response.json()["detail"].replace(bad, "<id>") == expected, path
    # None of it reached Redis as an error: no outage signal in the log.
    assert stack.log("api").count("Redis unavailable") == warnings_before
    assert client.get(f"/v1/syntheses/{finished_id}").json()["status"] == "finished"


@pytest.mark.parametrize(
    "bad",
    [UNKNOWN.upper(), UNKNOWN[:-1], UNKNOWN + "0", "a" * 10_000, "..", "%2A", "*"],
    ids=["upper", "short", "long", "10kB", "dots", "pct-star", "star"],
)
def test_ids_of_another_shape_answer_404(client: httpx.Client, bad: str) -> None:
    for method, suffix in [("GET", ""), ("GET", "/trace"), ("GET", "/events"), ("DELETE", "")]:
        response = client.request(method, f"/v1/syntheses/{bad}{suffix}")
        assert response.status_code == 404, (method, bad[:40], response.text[:200])


def test_the_schema_documents_the_pattern_and_new_ids_match_it(
    client: httpx.Client, finished_id: str
) -> None:
    spec = client.get("/openapi.json").json()
    (param,) = spec["paths"]["/v1/syntheses/{synthesis_id}"]["get"]["parameters"]
    assert param["schema"]["pattern"] == SYNTHESIS_ID_PATTERN
    assert re.fullmatch(SYNTHESIS_ID_PATTERN, finished_id)
