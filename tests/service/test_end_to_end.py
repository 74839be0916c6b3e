"""The paper's planar RR task through HTTP, farmed over two real workers."""

from __future__ import annotations

import json
from datetime import datetime
from pathlib import Path
from typing import Any

import httpx
import pytest
from redis import Redis
from stack_support import OWN_REDIS_URL, wait_final

from service.processes import LocalService
from solver.synthesis.multistart import solve
from solver.synthesis.schema import parse_synthesis

PAPER_OBJECTIVE = 3.62e-3


def _leaves(value: Any, path: str = "") -> dict[str, Any]:
    """A nested JSON value as {path: leaf}, for approximate comparison."""
    if isinstance(value, dict):
        return {
            k: v for key, item in value.items() for k, v in _leaves(item, f"{path}.{key}").items()
        }
    if isinstance(value, list):
        return {
            k: v for i, item in enumerate(value) for k, v in _leaves(item, f"{path}.{i}").items()
        }
    return {path: value}


def test_paper_planar_rr_end_to_end(
    client: httpx.Client, stack: LocalService, paper_body: dict[str, Any]
) -> None:
    body = dict(paper_body, starts=32, seed=0)
    created = client.post("/v1/syntheses", json=body)
    assert created.status_code == 202, created.text
    sid = created.json()["id"]
    assert created.json()["status"] == "queued"
    assert created.headers["location"] == f"/v1/syntheses/{sid}"

    view = wait_final(client, sid)
    assert view["status"] == "finished", view["error"]
    result = view["result"]

    # The optimum, and the very same result as `motionsynth solve` for this seed.
    cli = solve(parse_synthesis(body))
    assert result["best"]["objective"] <= PAPER_OBJECTIVE
    assert result["best"]["objective"] == pytest.approx(cli["best"]["objective"], rel=1e-12)
    assert _leaves(result["best"]["design"]) == pytest.approx(
        _leaves(cli["best"]["design"]), rel=1e-9
    )
    # The service adds the wall time from submission beside elapsed_s, the synthesis' own
    # compute (its starts' time, as one process would spend it).
    assert result.keys() == cli.keys() | {"wall_s"}
    assert 0 < result["elapsed_s"] and 0 < result["wall_s"]
    assert len(result["solutions"]) == len(cli["solutions"])
    assert view["best"]["objective"] == result["best"]["objective"]

    # Progress reached the total; timestamps are ordered.
    assert view["progress"] == {"done": 32, "total": 32}
    created_at, started_at, finished_at = (
        datetime.fromisoformat(view[k]) for k in ("created_at", "started_at", "finished_at")
    )
    assert created_at <= started_at <= finished_at

    # The traces are there, one per start, each decreasing to its start's objective.
    trace = client.get(f"/v1/syntheses/{sid}/trace").raise_for_status().json()
    assert [s["index"] for s in trace["starts"]] == list(range(32))
    for start in trace["starts"]:
        assert len(start["trace"]) >= 1
        assert start["trace"][-1] == pytest.approx(start["objective"])

    # The 8 chunks (and any split off for a waiting worker) were spread over both workers.
    chunks = view["chunks"]
    assert chunks["total"] == chunks["finished"] >= 8
    assert chunks["workers"] == len(stack.worker_names), chunks


def test_defects_require_and_seeds_are_the_same_through_http_as_from_the_solver(
    client: httpx.Client,
) -> None:
    """Issue 11's options and reports (require, starts_from, bounds; defects, degeneracy,
    seeds) reach the workers and come back as `solve` gives them."""
    example = Path(__file__).resolve().parents[2] / "examples" / "planar_4r.json"
    bounds = {"fixed_pivot": {"circle": {"centre": [6.0, -9.0], "radius": 9.5}}}
    body = dict(json.loads(example.read_text()), starts=4, seed=1,
                options={"require": ["circuit", "branch"], "starts_from": ["exact", "random"],
                         "bounds": bounds})
    created = client.post("/v1/syntheses", json=body)
    assert created.status_code == 202, created.text
    view = wait_final(client, created.json()["id"], timeout=300)
    assert view["status"] == "finished", view["error"]
    result = view["result"]
    cli = solve(parse_synthesis(body))
    for key in ("require", "seeds", "bounds"):
        assert result[key] == cli[key]
    timing = ("median_time_s",)
    assert {k: v for k, v in result["starts"].items() if k not in timing} == {
        k: v for k, v in cli["starts"].items() if k not in timing
    }
    assert len(result["solutions"]) == len(cli["solutions"])
    for ours, theirs in zip(result["solutions"], cli["solutions"], strict=True):
        assert ours["objective"] == pytest.approx(theirs["objective"], rel=1e-12)
        assert ours["defects"]["buildable"] == theirs["defects"]["buildable"]
        assert ours["defects"]["circuit"] and ours["defects"]["branch"]
        assert "degeneracy" in ours
        assert ours["bounds"] == theirs["bounds"] and ours["bounds"]["within"]
    # The request schema documents both options.
    schemas = json.dumps(client.get("/openapi.json").json()["components"]["schemas"])
    assert all(f'"{name}"' in schemas for name in ("starts_from", "require", "bounds"))


def test_the_services_degeneracy_limits_fill_what_a_request_leaves_unset(
    tmp_path: Path, paper_body: dict[str, Any]
) -> None:
    settings = {"degenerate_max_size": 15.0, "degenerate_min_travel_deg": 2.5}
    with Redis.from_url(OWN_REDIS_URL) as redis:
        redis.flushdb()
        try:
            with LocalService(OWN_REDIS_URL, workers=1, log_dir=tmp_path, settings=settings) as service, \
                    httpx.Client(base_url=service.base_url, timeout=30) as client:
                given = {"min_travel_deg": 1.0, "max_link_ratio": 30.0, "max_size": 40.0}
                ids = [
                    client.post("/v1/syntheses", json=dict(paper_body, starts=1, **extra)).json()["id"]
                    for extra in ({}, {"options": {"degenerate": given}})
                ]
                unset, set_ = (wait_final(client, sid)["result"]["options"]["degenerate"] for sid in ids)
        finally:
            redis.flushdb()
    assert unset == {"min_travel_deg": 2.5, "max_link_ratio": 20.0, "max_size": 15.0}
    assert set_ == given
