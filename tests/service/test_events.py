"""Server-sent events: progress while the starts finish, one final event, then the end."""

from __future__ import annotations

import json
import statistics
import time
from pathlib import Path
from typing import Any

import httpx
from stack_support import wait_final

from service.routes.syntheses import EVENT_MIN_GAP

PLANAR_4R = Path(__file__).resolve().parents[2] / "examples" / "planar_4r.json"


def _read_events(response: httpx.Response) -> list[tuple[str, dict[str, Any]]]:
    events = []
    name, data = "message", []
    for line in response.iter_lines():
        if line.startswith(":"):  # keep-alive comment
            continue
        if not line:
            if data:
                events.append((name, json.loads("\n".join(data))))
            name, data = "message", []
        elif line.startswith("event:"):
            name = line.split(":", 1)[1].strip()
        elif line.startswith("data:"):
            data.append(line.split(":", 1)[1].strip())
    return events


def test_events_stream_progress_then_a_final_event(
    client: httpx.Client, paper_body: dict[str, Any]
) -> None:
    body = dict(paper_body, starts=12, options={"max_iterations": 40})
    sid = client.post("/v1/syntheses", json=body).raise_for_status().json()["id"]
    with client.stream("GET", f"/v1/syntheses/{sid}/events", timeout=120) as response:
        assert response.status_code == 200
        assert response.headers["content-type"].startswith("text/event-stream")
        events = _read_events(response)  # returns only once the server closed the stream

    names = [name for name, _ in events]
    assert names[-1] == "finished" and names.count("finished") == 1
    progress = [data for name, data in events if name == "progress"]
    assert progress, names
    assert [p["done"] for p in progress] == sorted(p["done"] for p in progress)
    assert progress[-1]["done"] == progress[-1]["total"] == 12
    final = events[-1][1]
    assert final["status"] == "finished" and final["progress"] == {"done": 12, "total": 12}
    assert final["best"]["objective"] > 0


def test_events_of_an_unknown_id_answer_404(client: httpx.Client) -> None:
    response = client.get("/v1/syntheses/no-such-id/events")
    assert response.status_code == 404
    assert "no-such-id" in response.json()["detail"]


def _timed_events(response: httpx.Response) -> list[tuple[float, str, dict[str, Any]]]:
    """Events with the time each one was received (the blank line that ends it)."""
    events = []
    name, data = "message", []
    for line in response.iter_lines():
        if line.startswith(":"):
            continue
        if not line:
            if data:
                events.append((time.time(), name, json.loads("\n".join(data))))
            name, data = "message", []
        elif line.startswith("event:"):
            name = line.split(":", 1)[1].strip()
        elif line.startswith("data:"):
            data.append(line.split(":", 1)[1].strip())
    return events


def _submit_and_follow(client: httpx.Client, body: dict[str, Any]) -> list[tuple[float, str, dict[str, Any]]]:
    """Submit, then follow the synthesis' event stream to its end (:func:`_timed_events`)."""
    sid = client.post("/v1/syntheses", json=body).raise_for_status().json()["id"]
    with client.stream("GET", f"/v1/syntheses/{sid}/events", timeout=120) as response:
        return _timed_events(response)


def test_progress_is_pushed_within_100_ms_of_a_start_finishing_in_the_median(client: httpx.Client) -> None:
    # 96 planar_4r starts of about 15 ms each keep two workers busy for most of a second:
    # a dozen 50 ms gaps between events, each event reporting the starts recorded since.
    body = json.loads(PLANAR_4R.read_text())
    events = _submit_and_follow(client, dict(body, starts=96, seed=3))
    # `at` is when the worker recorded the start (and published it): the delay is the push
    # through Redis pub/sub, the stream's read and the HTTP write, clocks of one machine.
    delays = [received - data["at"] for received, name, data in events if data.get("at")]
    print(f"push delays, ms: {sorted(round(d * 1000, 1) for d in delays)}")  # shown with -s
    assert len(delays) >= 5, events
    assert all(d >= 0 for d in delays)
    # The median, so that one start landing while a loaded machine runs other tests'
    # processes (a 2-core box shared with the suite's workers) does not fail the claim; the
    # slowest must still be a push, far below the 15 s idle re-read (EVENT_IDLE_CHECK).
    shown = sorted(round(d * 1000, 1) for d in delays)
    assert statistics.median(delays) <= 0.100, shown
    assert max(delays) < 1.0, shown


def test_progress_faster_than_the_gap_is_reported_together(
    client: httpx.Client, paper_body: dict[str, Any]
) -> None:
    # planar_rr starts take milliseconds: hundreds finish faster than one per 50 ms.
    events = _submit_and_follow(client, dict(paper_body, starts=256, seed=5))
    progress = [(received, data) for received, name, data in events if name == "progress"]
    assert events[-1][1] == "finished" and progress[-1][1]["done"] == 256
    span = progress[-1][0] - progress[0][0]
    # Sent at least EVENT_MIN_GAP apart; three more for the client's own jitter.
    assert len(progress) <= span / EVENT_MIN_GAP + 1 + 3, (len(progress), span)
    assert len(progress) < 256


def test_a_late_or_reconnecting_client_first_gets_the_current_state(
    client: httpx.Client, paper_body: dict[str, Any]
) -> None:
    body = dict(paper_body, starts=40)
    sid = client.post("/v1/syntheses", json=body).raise_for_status().json()["id"]
    url = f"/v1/syntheses/{sid}/events"
    with client.stream("GET", url, timeout=120) as response:
        lines = response.iter_lines()
        seen = 0
        for line in lines:  # follow until a few starts are done, then drop the connection
            if line.startswith("id:"):
                seen = int(line.split(":", 1)[1])
                if seen >= 8:
                    break
    with client.stream("GET", url, headers={"Last-Event-ID": str(seen)}, timeout=120) as again:
        first_name, first = _timed_events_first(again)
    assert first_name == "progress"
    assert first["done"] >= seen and first["at"] is None  # the state now, not a replay
    wait_final(client, sid)
    with client.stream("GET", url, timeout=30) as late:  # after the end: state, then the end
        names = [name for _, name, _ in _timed_events(late)]
    assert names == ["progress", "finished"]


def _timed_events_first(response: httpx.Response) -> tuple[str, dict[str, Any]]:
    name, data = "message", []
    for line in response.iter_lines():
        if not line and data:
            return name, json.loads("\n".join(data))
        if line.startswith("event:"):
            name = line.split(":", 1)[1].strip()
        elif line.startswith("data:"):
            data.append(line.split(":", 1)[1].strip())
    raise AssertionError("the stream ended without an event")
