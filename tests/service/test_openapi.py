"""The OpenAPI schema is complete, /docs works, and CORS follows the settings."""

from __future__ import annotations

from typing import Any

import httpx


def _schema(spec: dict[str, Any], ref: str) -> dict[str, Any]:
    schema: dict[str, Any] = spec["components"]["schemas"][ref.rsplit("/", 1)[-1]]
    return schema


def _resolve(spec: dict[str, Any], node: dict[str, Any]) -> dict[str, Any]:
    """A property's schema through its ``$ref`` (or a one-element ``allOf``)."""
    if "allOf" in node and len(node["allOf"]) == 1:
        node = node["allOf"][0]
    return _schema(spec, node["$ref"]) if "$ref" in node else node


def test_openapi_lists_every_operation_with_its_models(client: httpx.Client) -> None:
    spec = client.get("/openapi.json").raise_for_status().json()
    paths = spec["paths"]
    expected = {
        "/v1/syntheses": {"post"},
        "/v1/syntheses/{synthesis_id}": {"get", "delete"},
        "/v1/syntheses/{synthesis_id}/trace": {"get"},
        "/v1/syntheses/{synthesis_id}/events": {"get"},
        "/v1/evaluate": {"post"},
        "/v1/chains": {"get"},
        "/healthz": {"get"},
        "/readyz": {"get"},
    }
    for path, methods in expected.items():
        assert methods <= set(paths[path]), path

    post = paths["/v1/syntheses"]["post"]
    body = post["requestBody"]["content"]["application/json"]["schema"]
    assert body["discriminator"]["propertyName"] == "chain"
    rr = _schema(spec, body["discriminator"]["mapping"]["planar_rr"])
    assert {"chain", "locations", "starts", "seed", "initial_guesses", "options"} <= set(
        rr["properties"]
    )
    location = _schema(spec, rr["properties"]["locations"]["items"]["$ref"])
    assert set(location["required"]) == {"x", "y", "theta_deg"}
    # Each chain's options document the bounds it has (issue 11, docs/bounds.md).
    for chain, names in (("planar_rr", {"fixed_pivot", "moving_pivot", "link_length"}),
                         ("spherical_4r", {"fixed_axis", "moving_axis", "twist_deg",
                                           "min_transmission_angle_deg"})):
        request = _schema(spec, body["discriminator"]["mapping"][chain])
        options = _resolve(spec, request["properties"]["options"])
        bounds = _resolve(spec, options["properties"]["bounds"])
        assert set(bounds["properties"]) == names, chain
        assert bounds["additionalProperties"] is False
    assert {"202", "413", "422", "503"} <= set(post["responses"])
    created = post["responses"]["202"]["content"]["application/json"]["schema"]["$ref"]
    assert set(_schema(spec, created)["properties"]) == {"id", "status", "links"}
    view = _schema(spec, "SynthesisView")
    assert {"status", "progress", "best", "created_at", "result"} <= set(view["properties"])
    events = paths["/v1/syntheses/{synthesis_id}/events"]["get"]["responses"]["200"]["content"]
    assert "text/event-stream" in events


def test_docs_page_is_served(client: httpx.Client) -> None:
    docs = client.get("/docs")
    assert docs.status_code == 200 and "swagger" in docs.text.lower()
    # Its assets are the app's own: nothing loads from a CDN.
    assert "/docs/assets/swagger-ui-bundle.js" in docs.text and "cdn" not in docs.text.lower()
    assert client.get("/docs/assets/swagger-ui-bundle.js").status_code == 200
    assert client.get("/redoc").status_code == 404


def test_cors_allows_the_configured_origin_only(client: httpx.Client) -> None:
    allowed = client.get("/healthz", headers={"Origin": "http://client.example"})
    assert allowed.headers["access-control-allow-origin"] == "http://client.example"
    other = client.get("/healthz", headers={"Origin": "http://elsewhere.example"})
    assert "access-control-allow-origin" not in other.headers
    preflight = client.options(
        "/v1/syntheses",
        headers={"Origin": "http://client.example", "Access-Control-Request-Method": "POST"},
    )
    assert preflight.status_code == 200


def test_the_web_page_is_served_at_the_root(client: httpx.Client) -> None:
    page = client.get("/")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert '<script src="/static/page.js">' in page.text
    script = client.get("/static/page.js")
    assert script.status_code == 200 and "/v1/syntheses" in script.text and "X-API-Key" in script.text
