"""Server-sent events: progress while the starts finish, one final event, then the end."""

from __future__ import annotations

import json
from typing import Any

import httpx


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
