"""What a generator never sends: each gets a clean 4xx JSON error naming the field or the
reason, and no log holds a traceback (the live stack of conftest.py, whose teardown of each
module checks the logs)."""

from __future__ import annotations

import http.client
import json
import subprocess
from typing import Any
from urllib.parse import urlsplit

import httpx
import pytest
from stack_support import STACK_SETTINGS, wait_final

from service.processes import LocalService

SPATIAL_LOCATIONS = [
    {"axis": [0, 0, 1], "angle_deg": 10.0 * k, "translation": [k, 0.5 * k, 0.1 * k * k]}
    for k in range(6)
]
PLANAR_DESIGN = {"u": [14.98, -2.08], "v": [-11.22, 4.62], "a": 6.45}


def _detail(response: httpx.Response, status: int = 422) -> Any:
    assert response.status_code == status, response.text
    assert response.headers["content-type"].startswith("application/json")
    return response.json()["detail"]


def _locs(response: httpx.Response) -> list[list[Any]]:
    return [e["loc"] for e in _detail(response)]


def _raw(client: httpx.Client, content: bytes, content_type: str | None) -> httpx.Response:
    headers = {"content-type": content_type} if content_type else {}
    return client.post("/v1/syntheses", content=content, headers=headers)


def test_deeply_nested_json_answers_422(client: httpx.Client) -> None:
    levels = 100_000  # 200 000 bytes: exactly the stack's body limit, so it reaches the parser
    body = b"[" * levels + b"]" * levels
    assert len(body) <= int(STACK_SETTINGS["max_body_bytes"])  # type: ignore[call-overload]
    assert _locs(_raw(client, body, "application/json")) == [["body"]]


@pytest.mark.parametrize("content", [b"\xff\xfe\x00{", b'{"chain": "planar_rr\xc3\x28"}'])
def test_bytes_that_are_not_utf8_answer_422(client: httpx.Client, content: bytes) -> None:
    assert _locs(_raw(client, content, "application/json"))[0][0] == "body"


def test_malformed_json_answers_422_not_400(client: httpx.Client) -> None:
    assert _locs(_raw(client, b'{"chain": ', "application/json"))[0][0] == "body"


@pytest.mark.parametrize(
    "content_type", ["text/plain", "application/x-www-form-urlencoded", "multipart/form-data"]
)
def test_a_body_not_sent_as_json_answers_415(
    client: httpx.Client, paper_body: dict[str, Any], content_type: str
) -> None:
    detail = _detail(_raw(client, json.dumps(paper_body).encode(), content_type), 415)
    assert "application/json" in detail


def test_a_body_without_content_type_answers_415(
    client: httpx.Client, paper_body: dict[str, Any]
) -> None:
    detail = _detail(_raw(client, json.dumps(dict(paper_body, starts=1)).encode(), None), 415)
    assert "Content-Type" in detail


@pytest.mark.parametrize(
    ("value", "loc"),
    [("2", "starts"), (True, "starts"), (2.5, "starts"), ("7", "seed"), (False, "seed")],
)
def test_a_count_must_be_a_json_integer(
    client: httpx.Client, paper_body: dict[str, Any], value: Any, loc: str
) -> None:
    assert ["body", loc] in _locs(client.post("/v1/syntheses", json={**paper_body, loc: value}))


def test_a_boolean_is_not_a_number(client: httpx.Client, paper_body: dict[str, Any]) -> None:
    body = {"chain": "planar_rr", "locations": paper_body["locations"],
            "design": dict(PLANAR_DESIGN, a=False)}
    assert ["body", "design", "a"] in _locs(client.post("/v1/evaluate", json=body))


def test_a_million_locations_answer_413_whatever_the_client(
    stack: LocalService, paper_body: dict[str, Any]
) -> None:
    body = json.dumps(dict(paper_body, locations=paper_body["locations"] * 100_000)).encode()
    with httpx.Client(base_url=stack.base_url, timeout=60) as client:
        assert "bytes" in _detail(_raw(client, body, "application/json"), 413)
    url = urlsplit(stack.base_url)
    connection = http.client.HTTPConnection(url.hostname, url.port, timeout=60)
    try:
        try:
            connection.request(
                "POST", "/v1/syntheses", body=body, headers={"Content-Type": "application/json"}
            )
        except (BrokenPipeError, ConnectionResetError):
            pass  # the server answered and closed before the whole body was sent
        answer = connection.getresponse()
        assert answer.status == 413 and "bytes" in json.loads(answer.read())["detail"]
    finally:
        connection.close()
    curl = subprocess.run(
        ["curl", "-s", "-o", "-", "-w", "\n%{http_code}", "-X", "POST",
         "-H", "Content-Type: application/json", "--data-binary", "@-",
         f"{stack.base_url}/v1/syntheses"],
        input=body, capture_output=True, timeout=60,
    )
    text, _, code = curl.stdout.decode().rpartition("\n")
    assert code == "413" and "bytes" in json.loads(text)["detail"]


@pytest.mark.parametrize(
    ("change", "loc", "words"),
    [
        ({"starts": 10**9}, ["body", "starts"], "less than or equal"),
        ({"options": {"grid": 10**9}}, ["body", "options", "grid"], "4096"),
        ({"options": {"grid": 0}}, ["body", "options", "grid"], "8"),
        ({"options": {"max_iterations": 10**9}}, ["body", "options", "max_iterations"], ""),
        ({"options": {"max_iterations": 0}}, ["body", "options", "max_iterations"], ""),
        ({"options": {"characteristic_length": 0}},
         ["body", "options", "characteristic_length"], "greater than 0"),
        ({"options": {"characteristic_length": 1e300}},
         ["body", "options", "characteristic_length"], "between"),
        ({"options": {"characteristic_length": 1e-300}},
         ["body", "options", "characteristic_length"], "between"),
        ({"options": {"max_iterations": 5000}}, ["body", "options", "max_iterations"],
         "at most 1000"),
        ({"locations": [{"x": 1.0, "y": 2.0, "theta_deg": 3.0}] * 6}, ["body", "locations"],
         "distinct"),
    ],
)
def test_huge_zero_and_degenerate_knobs_answer_422_naming_the_field(
    client: httpx.Client, paper_body: dict[str, Any], change: dict[str, Any], loc: list[Any],
    words: str,
) -> None:
    errors = _detail(client.post("/v1/syntheses", json={**paper_body, **change}))
    # A union's errors name its member too (characteristic_length: a number or 'auto').
    named = [e for e in errors if e["loc"][: len(loc)] == loc]
    assert named, errors
    assert any(words in e["msg"] for e in named), errors


def test_numbers_past_any_mechanism_answer_422_not_an_overflow(
    client: httpx.Client, paper_body: dict[str, Any]
) -> None:
    # schemathesis found these: 1e204 squared overflowed the solver into a 500.
    locations = [dict(loc) for loc in paper_body["locations"]]
    locations[2] = dict(locations[2], x=2.8e204)
    design = {"a": 1.0, "u": [0.0, 0.0], "v": [1e300, 0.0]}
    for path, body, loc in (
        ("/v1/syntheses", {**paper_body, "locations": locations}, ["body", "locations", 2, "x"]),
        ("/v1/evaluate", {**paper_body, "locations": locations, "design": design},
         ["body", "locations", 2, "x"]),
        ("/v1/motion", {**paper_body, "design": design}, ["body", "design", "v", 0]),
    ):
        errors = _detail(client.post(path, json=body))
        assert any(e["loc"] == loc and "1000000000000" in e["msg"] for e in errors), errors


def test_a_4x4_that_is_not_rigid_answers_422(client: httpx.Client) -> None:
    shear = [[1, 0.5, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    locations = [dict(loc) for loc in SPATIAL_LOCATIONS]
    locations[2] = {"matrix": shear}
    errors = _detail(client.post("/v1/syntheses", json={"chain": "spatial_cc",
                                                        "locations": locations}))
    assert errors[0]["loc"][:3] == ["body", "locations", 2]


def test_a_10_kb_id_answers_404_like_any_unknown_id(client: httpx.Client) -> None:
    # Not a 422: an id of another shape is no synthesis (tests/service/test_ids_and_leaks.py).
    for suffix in ("", "/trace", "/events"):
        assert "no synthesis" in _detail(client.get(f"/v1/syntheses/{'a' * 10_000}{suffix}"), 404)
    assert "no synthesis" in _detail(client.delete(f"/v1/syntheses/{'a' * 10_000}"), 404)


def test_the_probes_heavy_requests_are_refused_up_front(
    client: httpx.Client, paper_body: dict[str, Any]
) -> None:
    """The probe's evaluate ran out of memory in the API; its synthesis took 2.56 GB."""
    many = (paper_body["locations"] * 5)[:50]
    heavy = {"inner": "grid", "grid": 4096}
    body = {"chain": "planar_rr", "locations": many, "design": PLANAR_DESIGN, "options": heavy}
    errors = _detail(client.post("/v1/evaluate", json=body))
    assert errors[0]["loc"] == ["body", "options", "grid"] and "cap" in errors[0]["msg"]
    synthesis = dict(paper_body, locations=many, options={**heavy, "max_iterations": 10_000})
    locs = _locs(client.post("/v1/syntheses", json=synthesis))
    assert ["body", "options", "grid"] in locs and ["body", "options", "max_iterations"] in locs


def test_the_schema_states_the_services_limits(client: httpx.Client) -> None:
    schemas = client.get("/openapi.json").json()["components"]["schemas"]
    rr = schemas["PlanarRrSynthesisRequest"]["properties"]
    assert rr["starts"]["maximum"] == STACK_SETTINGS["max_starts"]
    assert rr["locations"]["maxItems"] == STACK_SETTINGS["max_locations"]
    assert schemas["PlanarRrEvaluateRequest"]["properties"]["locations"]["maxItems"] == 50
    options = rr["options"]["$ref"].rpartition("/")[2]  # each chain's own (its metrics)
    assert schemas[options]["properties"]["max_iterations"]["maximum"] == 1000


def test_errors_of_events_are_documented_as_json(client: httpx.Client) -> None:
    spec = client.get("/openapi.json").json()
    responses = spec["paths"]["/v1/syntheses/{synthesis_id}/events"]["get"]["responses"]
    for status in ("404", "503"):
        assert "application/json" in responses[status]["content"]
    response = client.get("/v1/syntheses/0123456789abcdef/events")
    assert response.status_code == 404
    assert response.headers["content-type"].startswith("application/json")


def test_a_wrong_method_lists_every_allowed_one(client: httpx.Client) -> None:
    for method in ("OPTIONS", "PATCH", "PUT"):
        response = client.request(method, "/v1/syntheses/0123456789abcdef")
        assert response.status_code == 405
        allowed = {m.strip() for m in response.headers["allow"].split(",")}
        assert {"GET", "DELETE"} <= allowed and "POST" not in allowed
    allowed = client.request("PUT", "/v1/syntheses").headers["allow"]
    assert "POST" in allowed and "DELETE" not in allowed


def test_a_view_shows_how_many_workers_not_their_names(
    client: httpx.Client, paper_body: dict[str, Any], stack: LocalService
) -> None:
    sid = client.post("/v1/syntheses", json=dict(paper_body, starts=8)).json()["id"]
    view = wait_final(client, sid)
    assert isinstance(view["chunks"]["workers"], int)
    assert not any(name in json.dumps(view) for name in stack.worker_names)

