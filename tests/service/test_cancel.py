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

CANCEL_LIMIT = 10.0
"""Seconds from DELETE until no worker runs the canceled synthesis' horse."""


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


def test_cancelling_a_heavy_synthesis_stops_its_running_start_at_once(
    client: httpx.Client, stack: LocalService, paper_body: dict[str, Any]
) -> None:
    """One outer iteration of this request takes seconds (the paper's grid search, 2^19 grid
    points for each of 16 locations): the cancel flag, read between iterations, would wait
    for it; rq's stop-job command ends the running horse."""
    locations = [dict(loc, x=loc["x"] + 0.01 * k) for k in range(2) for loc in
                 paper_body["locations"]][:16]
    body = dict(paper_body, locations=locations, starts=2,
                options={"inner": "grid", "grid": 4096, "max_iterations": 50})
    created = client.post("/v1/syntheses", json=body)
    assert created.status_code == 202, created.text
    url = created.headers["location"]
    with Redis.from_url(REDIS_URL) as redis:
        busy = lambda: [w for w in Worker.all(connection=redis) if w.get_current_job_id()]  # noqa: E731
        wait_until(lambda: client.get(url).json()["chunks"]["running"] > 0, 60, "a chunk to run")
        time.sleep(1.0)  # inside its first outer iteration
        t0 = time.monotonic()
        assert client.delete(url).json()["status"] == "canceled"
        wait_until(lambda: not busy(), 30, "the workers to stop")
        took = time.monotonic() - t0
    # Without rq's stop command the horse would run on through 50 outer iterations of
    # seconds each; with it, the stop is a signal. The budget covers the worker's 1 s pubsub
    # poll (PUBSUB_POLL_INTERVAL) and the registry polls above, on a loaded 2-core machine.
    assert took < CANCEL_LIMIT, f"cancel took {took:.1f} s"
    assert wait_final(client, sid := created.json()["id"])["status"] == "canceled", sid
