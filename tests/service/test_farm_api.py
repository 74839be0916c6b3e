"""What a farm's users expect: listing with cursors, batches, idempotent retries, metrics."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from typing import Any

import httpx
import pytest
from stack_support import EXAMPLE, wait_final

from service.processes import LocalService

SPHERICAL = json.loads(EXAMPLE.with_name("spherical_rr.json").read_text())
QUICK = {"starts": 1, "options": {"max_iterations": 5}}


def test_a_batch_answers_an_id_or_the_errors_per_item(
    client: httpx.Client, paper_body: dict[str, Any]
) -> None:
    bad = dict(paper_body, locations=paper_body["locations"][:3])
    batch = {"requests": [dict(paper_body, **QUICK), bad, {"chain": "nope"}, dict(SPHERICAL, **QUICK)]}
    response = client.post("/v1/syntheses:batch", json=batch)
    assert response.status_code == 200, response.text
    items = response.json()["items"]
    assert [(i["index"], i["status_code"]) for i in items] == [(0, 202), (1, 422), (2, 422), (3, 202)]
    assert items[1]["detail"][0]["loc"] == ["body", "requests", 1, "locations"]
    assert items[2]["detail"][0]["loc"] == ["body", "requests", 2, "chain"]
    for item in (items[0], items[3]):
        assert wait_final(client, item["id"])["status"] == "finished"


def test_a_batch_over_the_cap_is_a_422_naming_requests(
    client: httpx.Client, paper_body: dict[str, Any]
) -> None:
    response = client.post("/v1/syntheses:batch", json={"requests": [paper_body] * 11})
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"] == ["body", "requests"]
    assert "at most 10" in response.json()["detail"][0]["msg"]


def test_listing_is_newest_first_with_cursors_and_filters(client: httpx.Client) -> None:
    batch = {"requests": [dict(SPHERICAL, **QUICK, seed=k) for k in range(5)]}
    ids = [i["id"] for i in client.post("/v1/syntheses:batch", json=batch).json()["items"]]
    for sid in ids:
        wait_final(client, sid)
    listed: list[str] = []
    cursor = None
    pages = 0
    while True:
        params: dict[str, Any] = {"chain": "spherical_rr", "status": "finished", "limit": 2}
        if cursor:
            params["cursor"] = cursor
        page = client.get("/v1/syntheses", params=params).raise_for_status().json()
        pages += 1
        assert len(page["items"]) <= 2
        assert all(i["chain"] == "spherical_rr" and i["status"] == "finished" for i in page["items"])
        listed += [i["id"] for i in page["items"]]
        cursor = page["next_cursor"]
        if cursor is None:
            break
    assert len(listed) == len(set(listed)), "a page repeated an item"
    mine = [sid for sid in listed if sid in ids]
    assert mine == ids[::-1]  # newest first
    assert pages >= 3
    created = [i["created_at"] for i in client.get("/v1/syntheses", params={"limit": 50}).json()["items"]]
    assert created == sorted(created, reverse=True)


def test_listing_rejects_bad_filters_and_cursors(client: httpx.Client) -> None:
    for params, field in (
        ({"status": "sleeping"}, "status"),
        ({"chain": "planar_9r"}, "chain"),
        ({"limit": 0}, "limit"),
        ({"cursor": "!!"}, "cursor"),
    ):
        response = client.get("/v1/syntheses", params=params)
        assert response.status_code == 422, (params, response.text)
        assert response.json()["detail"][0]["loc"] == ["query", field]


def test_an_idempotency_key_makes_a_retry_return_the_first_synthesis(
    client: httpx.Client, paper_body: dict[str, Any]
) -> None:
    body = dict(paper_body, **QUICK, seed=11)
    headers = {"Idempotency-Key": "retry-me-42"}
    first = client.post("/v1/syntheses", json=body, headers=headers)
    again = client.post("/v1/syntheses", json=body, headers=headers)
    assert first.status_code == again.status_code == 202
    assert first.json()["id"] == again.json()["id"]
    assert again.headers["idempotent-replayed"] == "true"
    other = client.post("/v1/syntheses", json=dict(body, seed=12), headers=headers)
    assert other.status_code == 409 and "different request body" in other.json()["detail"]
    fresh = client.post("/v1/syntheses", json=body)  # no key: a new synthesis
    assert fresh.json()["id"] != first.json()["id"]
    for sid in (first.json()["id"], fresh.json()["id"]):
        wait_final(client, sid)


def _sample(text: str, name: str, **labels: str) -> float:
    wanted = ",".join(f'{k}="{v}"' for k, v in labels.items())
    pattern = "^" + re.escape(name) + (r"\{" + re.escape(wanted) + r"\}" if labels else "") + r" (\S+)$"
    match = re.search(pattern, text, re.MULTILINE)
    assert match, f"{name} {labels} not in /metrics"
    return float(match.group(1))


def test_metrics_count_the_work_just_done(
    client: httpx.Client, stack: LocalService, paper_body: dict[str, Any]
) -> None:
    """Each metric moves by what one known synthesis does: 12 starts in chunks of 4 (the
    stack's chunk size; a chunk split for an idle worker makes one more chunk), one fan-in,
    one accepted POST, and it ends with nothing queued."""
    starts, chunk_size = 12, 4
    before = client.get("/metrics").text
    sid = client.post("/v1/syntheses", json=dict(paper_body, starts=starts,
                                                  options={"max_iterations": 5})).json()["id"]
    assert wait_final(client, sid)["status"] == "finished"
    response = client.get("/metrics")
    assert response.status_code == 200
    assert response.headers["content-type"].startswith("text/plain")
    after = response.text

    def moved(name: str, **labels: str) -> float:
        return _sample(after, name, **labels) - _sample_or_zero(before, name, **labels)

    assert moved("motionsynth_syntheses", status="finished") == 1
    assert moved("motionsynth_starts_total", chain="planar_rr") == starts
    chunks = moved("motionsynth_chunk_duration_seconds_count", chain="planar_rr")
    assert starts // chunk_size <= chunks <= starts  # each chunk that ran a start, splits too
    assert moved("motionsynth_fanin_latency_seconds_count") == 1
    assert moved("motionsynth_api_request_duration_seconds_count", method="POST",
                 route="/v1/syntheses", status="202") == 1
    assert _sample(after, "motionsynth_queue_depth", queue=stack.queue_name) == 0
    assert _sample(after, "motionsynth_queue_depth", queue=f"{stack.queue_name}-fanin") == 0
    assert _sample(after, "motionsynth_workers_alive") == 2
    rate = _sample(after, "motionsynth_starts_per_second", chain="planar_rr")
    total = _sample(after, "motionsynth_starts_total", chain="planar_rr")
    seconds = _sample(after, "motionsynth_chunk_duration_seconds_sum", chain="planar_rr")
    assert rate == pytest.approx(total / seconds, rel=1e-6)  # starts over their chunks' time


def _sample_or_zero(text: str, name: str, **labels: str) -> float:
    try:
        return _sample(text, name, **labels)
    except AssertionError:  # a series appears with its first observation
        return 0.0


def test_rq_info_reads_the_service_redis_with_the_json_serializer(stack: LocalService) -> None:
    # The README's command, as a user would type it (`rq` is `python -m rq.cli`).
    command = [sys.executable, "-m", "rq.cli", "info", "--serializer",
               "rq.serializers.JSONSerializer", "-u", stack.redis_url]  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 0, done.stderr
    assert "2 workers" in done.stdout
    assert f"{stack.queue_name}-fanin, {stack.queue_name}" in done.stdout
