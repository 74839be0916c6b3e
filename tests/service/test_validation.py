"""Bad input answers 422 with the field path and a message; unknown ids 404; never a 500."""

from __future__ import annotations

import json
from typing import Any

import httpx
import pytest
from stack_support import STACK_SETTINGS

PAPER_DESIGN = {"u": [14.98, -2.08], "v": [-11.22, 4.62], "a": 6.45}


def _post_raw(client: httpx.Client, path: str, text: str) -> httpx.Response:
    return client.post(path, content=text, headers={"content-type": "application/json"})


def _errors(response: httpx.Response) -> list[dict[str, Any]]:
    assert response.status_code == 422, response.text
    detail: list[dict[str, Any]] = response.json()["detail"]
    assert detail and all(e["msg"] for e in detail)
    return detail


def _locs(response: httpx.Response) -> list[list[str | int]]:
    return [e["loc"] for e in _errors(response)]


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity", "1e400"])
@pytest.mark.parametrize("path", ["/v1/syntheses", "/v1/evaluate"])
def test_non_finite_numbers_answer_422_with_the_field(
    client: httpx.Client, paper_body: dict[str, Any], path: str, literal: str
) -> None:
    body = dict(paper_body)
    if path == "/v1/evaluate":
        body = {"chain": "planar_rr", "locations": paper_body["locations"], "design": PAPER_DESIGN}
    text = json.dumps(body).replace('"x": 4.5', f'"x": {literal}', 1)
    assert literal in text
    errors = _errors(_post_raw(client, path, text))
    assert errors[0]["loc"] == ["body", "locations", 1, "x"]
    assert "finite" in errors[0]["msg"]


@pytest.mark.parametrize(
    ("change", "loc"),
    [
        ({"locations": "everywhere"}, ["body", "locations"]),
        ({"locations": [{"x": 0, "y": 0}] * 6}, ["body", "locations", 0, "theta_deg"]),
        ({"starts": "many"}, ["body", "starts"]),
        ({"starts": 0}, ["body", "starts"]),
        ({"seed": -1}, ["body", "seed"]),
        ({"options": {"inner": "psychic"}}, ["body", "options", "inner"]),
        ({"options": {"starts_from": ["psychic"]}}, ["body", "options", "starts_from", 0]),
        ({"options": {"starts_from": ["exact", "exact"]}}, ["body", "options", "starts_from"]),
        ({"options": {"starts_from": []}}, ["body", "options", "starts_from"]),
        ({"colour": "blue"}, ["body", "colour"]),
        ({"options": {"bounds": {"link_length": [5, 2]}}}, ["body", "options", "bounds", "link_length"]),
        ({"options": {"bounds": {"fixed_pivot": {"box": [[1, 0], [0, 1]]}}}},
         ["body", "options", "bounds", "fixed_pivot", "box"]),
        ({"options": {"bounds": {"min_transmission_angle_deg": 40}}},  # planar_rr has none
         ["body", "options", "bounds", "min_transmission_angle_deg"]),
    ],
)
def test_wrong_shapes_answer_422_with_the_field(
    client: httpx.Client, paper_body: dict[str, Any], change: dict[str, Any], loc: list[Any]
) -> None:
    assert loc in _locs(client.post("/v1/syntheses", json=dict(paper_body, **change)))


@pytest.mark.parametrize("path", ["/v1/syntheses", "/v1/evaluate"])
def test_a_metric_the_chain_has_not_answers_422_on_it(client: httpx.Client, path: str) -> None:
    body = {"chain": "spatial_cc", "options": {"metric": "bi_invariant"},
            "locations": [{"quaternion": [0, 0, 0, 1], "translation": [float(i), 0, 0]} for i in range(6)]}
    if path == "/v1/evaluate":
        body["design"] = {"fixed_line": {"point": [0, 0, 0], "direction": [0, 0, 1]},
                          "moving_line": {"point": [1, 0, 0], "direction": [0, 1, 0]}, "alpha_deg": 90, "a": 1}
    errors = _errors(client.post(path, json=body))
    assert errors[0]["loc"] == ["body", "options", "metric"]
    assert "only the metric(s) image" in errors[0]["msg"]


def test_unknown_and_missing_chain_answer_422_on_chain(
    client: httpx.Client, paper_body: dict[str, Any]
) -> None:
    unknown = _errors(client.post("/v1/syntheses", json=dict(paper_body, chain="warp_drive")))
    assert unknown[0]["loc"] == ["body", "chain"] and "planar_rr" in unknown[0]["msg"]
    body = {k: v for k, v in paper_body.items() if k != "chain"}
    assert _locs(client.post("/v1/syntheses", json=body)) == [["body", "chain"]]


def test_a_body_that_is_not_json_answers_422(client: httpx.Client) -> None:
    assert _errors(_post_raw(client, "/v1/syntheses", '{"chain": "planar_rr",'))
    assert _errors(_post_raw(client, "/v1/syntheses", "[1, 2, 3]"))


def test_limits_from_settings_answer_422_naming_the_field(
    client: httpx.Client, paper_body: dict[str, Any]
) -> None:
    too_many_starts = dict(paper_body, starts=STACK_SETTINGS["max_starts"] + 1)  # type: ignore[operator]
    errors = _errors(client.post("/v1/syntheses", json=too_many_starts))
    assert errors[0]["loc"] == ["body", "starts"] and "at most 5000 starts" in errors[0]["msg"]

    locations = (paper_body["locations"] * 6)[:51]
    errors = _errors(client.post("/v1/syntheses", json=dict(paper_body, locations=locations)))
    assert errors[0]["loc"] == ["body", "locations"] and "at most 50 locations" in errors[0]["msg"]


def test_a_body_over_the_size_limit_answers_413(
    client: httpx.Client, paper_body: dict[str, Any]
) -> None:
    body = dict(paper_body, padding="x" * 300_000)
    response = client.post("/v1/syntheses", json=body)  # rejected by its Content-Length
    assert response.status_code == 413
    assert "200000 bytes" in response.json()["detail"]

    def chunks() -> Any:  # no Content-Length: rejected while it streams in
        yield b'{"padding": "'
        for _ in range(30):
            yield b"x" * 10_000
        yield b'"}'

    response = client.post(
        "/v1/syntheses", content=chunks(), headers={"content-type": "application/json"}
    )
    assert response.status_code == 413
    assert "200000 bytes" in response.json()["detail"]


@pytest.mark.parametrize("suffix", ["", "/trace", "/events"])
def test_unknown_ids_answer_404(client: httpx.Client, suffix: str) -> None:
    response = client.get(f"/v1/syntheses/0123456789abcdef{suffix}")
    assert response.status_code == 404
    assert "0123456789abcdef" in response.json()["detail"]


def test_deleting_an_unknown_id_answers_404(client: httpx.Client) -> None:
    assert client.delete("/v1/syntheses/0123456789abcdef").status_code == 404


def test_evaluate_answers_at_once(client: httpx.Client, paper_body: dict[str, Any]) -> None:
    body = {"chain": "planar_rr", "locations": paper_body["locations"], "design": PAPER_DESIGN}
    response = client.post("/v1/evaluate", json=body)
    assert response.status_code == 200, response.text
    result = response.json()
    assert result["objective"] == pytest.approx(3.611e-3, rel=0.01)
    assert len(result["locations"]) == 10


def test_evaluate_with_a_design_missing_a_field_answers_422(
    client: httpx.Client, paper_body: dict[str, Any]
) -> None:
    body = {"chain": "planar_rr", "locations": paper_body["locations"], "design": {"u": [1, 2]}}
    locs = _locs(client.post("/v1/evaluate", json=body))
    assert ["body", "design", "v"] in locs and ["body", "design", "a"] in locs


def test_evaluate_of_a_linkage_that_cannot_close_answers_422_on_design(
    client: httpx.Client, paper_body: dict[str, Any]
) -> None:
    design = {"O": [0, 0], "A": [0, 0], "C": [100, 0], "B": [1, 0], "a": 1, "b": 1}
    body = {"chain": "planar_4r", "locations": paper_body["locations"], "design": design}
    errors = _errors(client.post("/v1/evaluate", json=body))
    assert errors[0]["loc"] == ["body", "design"] and "assembled" in errors[0]["msg"]


def test_chains_lists_the_catalogue(client: httpx.Client) -> None:
    chains = client.get("/v1/chains").raise_for_status().json()["chains"]
    names = {c["name"] for c in chains}
    assert {"planar_rr", "planar_4r"} <= names
    rr = next(c for c in chains if c["name"] == "planar_rr")
    assert {"u", "v", "a"} <= set(rr["design_fields"])
