"""Fair farming on the live stack (real Redis, two real workers): a small synthesis submitted
beside a big one is not stuck behind the big one's chunks, and its fan-in is not either."""

from __future__ import annotations

import json
import time
from datetime import datetime
from typing import Any

import httpx
import pytest
from stack_support import EXAMPLE, wait_final

from service.processes import LocalService, wait_until
from solver.synthesis.multistart import prepare, run_start, solve
from solver.synthesis.schema import parse_synthesis

BIG = EXAMPLE.with_name("planar_4r.json")


def _timed_run(client: httpx.Client, body: dict[str, Any]) -> tuple[float, dict[str, Any]]:
    t0 = time.perf_counter()
    sid = client.post("/v1/syntheses", json=body).raise_for_status().json()["id"]
    view = wait_final(client, sid)
    return time.perf_counter() - t0, view


def _chunk_seconds(record: dict[str, Any]) -> float:
    spent = datetime.fromisoformat(record["finished_at"]) - datetime.fromisoformat(
        record["started_at"]
    )
    return spent.total_seconds()


@pytest.mark.slow
def test_a_small_synthesis_beside_a_big_one_finishes_nearly_as_fast_as_alone(
    client: httpx.Client, stack: LocalService, paper_body: dict[str, Any]
) -> None:
    small = dict(paper_body, starts=32, seed=0)
    alone, view = _timed_run(client, small)
    assert view["status"] == "finished", view["error"]

    big = dict(json.loads(BIG.read_text()), starts=1024, seed=0)
    big_id = client.post("/v1/syntheses", json=big).raise_for_status().json()["id"]
    big_url = f"/v1/syntheses/{big_id}"
    try:
        wait_until(
            lambda: client.get(big_url).json()["chunks"]["running"] == 2,
            60,
            "both workers to run chunks of the big synthesis",
        )
        shared, shared_view = _timed_run(client, small)
        assert shared_view["status"] == "finished", shared_view["error"]
        # One chunk of the big job is what the small one may have to wait for, at worst.
        wait_until(
            lambda: client.get(big_url).json()["chunks"]["finished"] >= 1,
            120,
            "a chunk of the big synthesis to finish",
        )
        trace = client.get(f"{big_url}/trace").raise_for_status().json()
    finally:
        client.delete(big_url)  # minutes of work left: the suite does not wait for it
    records = _big_chunk_records(stack, big_id)
    big_chunk = max(_chunk_seconds(r) for r in records)
    assert shared <= 3 * alone + big_chunk, (
        f"alone {alone:.2f} s, beside the big one {shared:.2f} s, big chunk {big_chunk:.2f} s"
    )

    # Both results are the CLI's: the small one whole, the big one for the starts it ran.
    cli = solve(parse_synthesis(small))
    result = shared_view["result"]
    assert result["best"]["objective"] == pytest.approx(cli["best"]["objective"], rel=1e-12)
    assert [s["starts"] for s in result["solutions"]] == [s["starts"] for s in cli["solutions"]]
    task = prepare(parse_synthesis(big))
    for start in trace["starts"][:2]:
        assert start["objective"] == pytest.approx(
            run_start(task, start["index"])["objective"], rel=1e-12
        )
    assert wait_final(client, big_id, timeout=120)["status"] == "canceled"


def _big_chunk_records(stack: LocalService, synthesis_id: str) -> list[dict[str, Any]]:
    from redis import Redis

    from worker.storage import SynthesisStore

    with Redis.from_url(stack.redis_url) as redis:
        records = SynthesisStore(redis).chunks(synthesis_id)
    return [r.__dict__ for r in records if r.started_at and r.finished_at and r.done]
