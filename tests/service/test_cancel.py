"""DELETE cancels: queued chunks are dropped, running ones stop, the status stays canceled."""

from __future__ import annotations

import time
from typing import Any

import httpx
from redis import Redis
from rq import Worker
from stack_support import REDIS_URL, wait_final

from service.processes import LocalService, wait_until
from worker.fanout import make_queue


def test_a_large_job_cancelled_while_running_stops_and_ends_canceled(
    client: httpx.Client, stack: LocalService, paper_body: dict[str, Any]
) -> None:
    body = dict(paper_body, starts=2000)  # 500 chunks: minutes of work for two workers
    sid = client.post("/v1/syntheses", json=body).raise_for_status().json()["id"]
    url = f"/v1/syntheses/{sid}"
    wait_until(lambda: client.get(url).json()["progress"]["done"] > 0, 60, "the job to run")

    canceled = client.delete(url)
    assert canceled.status_code == 200, canceled.text
    assert canceled.json()["status"] == "canceled"

    with Redis.from_url(REDIS_URL) as redis:
        # Queued chunks were dropped at once; the running ones stop at their next check.
        assert make_queue(redis, stack.queue_name).count == 0
        wait_until(
            lambda: all(w.get_current_job_id() is None for w in Worker.all(connection=redis)),
            30,
            "the workers to stop their chunks",
        )
    settled = client.get(url).json()["progress"]["done"]
    time.sleep(1.0)
    view = wait_final(client, sid)
    assert view["status"] == "canceled"
    assert view["progress"]["done"] == settled < 2000
    assert view["result"] is None and view["finished_at"] is not None
    assert view["chunks"]["running"] == 0

    again = client.delete(url)  # cancelling twice is harmless
    assert again.status_code == 200 and again.json()["status"] == "canceled"


def test_cancelling_a_finished_synthesis_answers_409(
    client: httpx.Client, paper_body: dict[str, Any]
) -> None:
    body = dict(paper_body, starts=2, options={"max_iterations": 10})
    sid = client.post("/v1/syntheses", json=body).raise_for_status().json()["id"]
    assert wait_final(client, sid)["status"] == "finished"
    response = client.delete(f"/v1/syntheses/{sid}")
    assert response.status_code == 409
    assert "finished" in response.json()["detail"]
