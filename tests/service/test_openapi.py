"""The OpenAPI schema is complete, /docs works, and CORS follows the settings."""

from __future__ import annotations

import re
from typing import Any

import httpx
import pytest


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
    assert '<script type="module" src="/static/page.js">' in page.text
    script = client.get("/static/page.js")
    assert script.status_code == 200 and "/v1/syntheses" in script.text
    # Every module the page imports is served by the app (nothing from elsewhere).
    modules = set(re.findall(r'from "\./([a-z0-9]+\.js)"', script.text))
    assert "api.js" in modules and len(modules) >= 5
    for name in modules:
        module = client.get(f"/static/{name}")
        assert module.status_code == 200 and "javascript" in module.headers["content-type"], name
        assert "http://" not in module.text and "https://" not in module.text, name
    assert "X-API-Key" in client.get("/static/api.js").text


# -- the schema's limits are the server's (issue 21, item 5) ------------------------------

LIMIT_KEYWORDS = {"maximum", "minimum", "exclusiveMaximum", "exclusiveMinimum", "maxItems",
                  "minItems", "maxLength", "minLength"}

SMALL_CAPS = {"max_locations": 12, "max_starts": 9, "max_iterations": 11,
              "min_characteristic_length": 0.5, "max_characteristic_length": 2.0}
"""Caps under every model limit, so that the service's own must show in the schema."""


def _limits(node: Any, path: tuple[str, ...] = ()) -> dict[tuple[str, ...], float]:
    """Every numeric limit in a schema, by its path of keys (anyOf variants by index)."""
    found: dict[tuple[str, ...], float] = {}
    if isinstance(node, dict):
        for key, value in node.items():
            if key in LIMIT_KEYWORDS and isinstance(value, int | float):
                found[(*path, key)] = value
            else:
                found.update(_limits(value, (*path, key)))
    elif isinstance(node, list):
        for index, value in enumerate(node):
            found.update(_limits(value, (*path, str(index))))
    return found


def _served_schemas(caps: dict[str, Any]) -> dict[str, Any]:
    from service.app import create_app
    from worker.settings import Settings

    app = create_app(Settings(redis_url="redis://127.0.0.1:1/0", **caps))
    schemas: dict[str, Any] = app.openapi()["components"]["schemas"]
    return schemas


def _model_schemas() -> dict[str, Any]:
    from pydantic import TypeAdapter

    from solver.synthesis.schema import EvaluateRequest, SynthesisRequest

    defs: dict[str, Any] = {}
    for model in (SynthesisRequest, EvaluateRequest):
        defs.update(TypeAdapter(model).json_schema()["$defs"])
    return defs


def _refusal_at(body: dict[str, Any], caps: dict[str, Any]) -> set[tuple[Any, ...]]:
    """The field paths the server refuses in ``body``: the POST's own validation and caps."""
    from fastapi.exceptions import RequestValidationError
    from pydantic import ValidationError

    from service.limits import check_limits
    from solver.synthesis.schema import parse_synthesis
    from worker.settings import Settings

    try:
        check_limits(parse_synthesis(body), Settings(redis_url="redis://unused", **caps))
    except ValidationError as exc:
        return {tuple(map(str, e["loc"][1:])) for e in exc.errors()}  # [0] is the chain tag
    except RequestValidationError as exc:
        return {tuple(map(str, e["loc"][1:])) for e in exc.errors()}  # [0] is "body"
    return set()


def _body(field: str, value: float) -> tuple[dict[str, Any], tuple[str, ...]]:
    """A planar RR request with ``field`` set to ``value`` (a count or a number), and the path
    a refusal of it names."""
    import json

    from stack_support import EXAMPLE

    body = json.loads(EXAMPLE.read_text())
    guess = {"u": [14.98, -2.08], "v": [-11.22, 4.62], "a": 6.45}
    if field == "locations":
        base = body["locations"]
        body["locations"] = [dict(base[k % len(base)], x=base[k % len(base)]["x"] + k // len(base))
                             for k in range(int(value))]
        return body, ("locations",)
    if field == "starts":
        return dict(body, starts=int(value)), ("starts",)
    if field == "initial_guesses":
        return dict(body, initial_guesses=[guess] * int(value)), ("initial_guesses",)
    if field == "max_iterations":
        return dict(body, options={"max_iterations": int(value)}), ("options", "max_iterations")
    assert field == "characteristic_length"
    return dict(body, options={"characteristic_length": value}), ("options", "characteristic_length")


def _step(field: str, keyword: str, limit: float) -> tuple[float, float]:
    """A value at the limit and one just past it: a count steps by one, a length by a
    millionth of itself."""
    past = limit * 1e-6 if field == "characteristic_length" else 1
    return (limit, limit + past) if keyword.startswith("max") else (limit, limit - past)


@pytest.mark.parametrize("caps", [{}, SMALL_CAPS], ids=["defaults", "small-caps"])
def test_every_numeric_limit_in_the_schema_is_the_servers(caps: dict[str, Any]) -> None:
    """The probe saw ``initial_guesses`` documented at 4096 items, enforced at 1000.

    Each limit of the served schema either is the model's own (which validates the same
    request, so enforces it) or was written from the settings; each of those is probed: a
    request at it passes the server's checks on that field, one just past it is refused.
    """
    served, models = _served_schemas(caps), _model_schemas()
    written: dict[tuple[str, ...], float] = {}
    for name, model in models.items():
        ours, theirs = _limits(served[name]), _limits(model)
        # As JSON numbers (float64): FastAPI writes the seed's 2**63 - 1 as 9.223372036854776e18.
        changed = {
            path: value for path, value in ours.items()
            if path not in theirs or float(theirs[path]) != float(value)
        }
        written.update({(name, *path): value for path, value in changed.items()})
        # A model limit may go only where the service wrote a tighter one beside it
        # (characteristic_length's exclusiveMinimum 0 becomes the service's minimum).
        for path in set(theirs) - set(ours):
            assert any(other[:-1] == path[:-1] for other in changed), (name, path)
    assert written, "the settings tighten some limit of the models"
    probed = set()
    for (name, *path), limit in written.items():
        field = path[1]  # ("properties", <field>, ...)
        keyword = path[-1]
        at, past = _step(field, keyword, limit)
        body, loc = _body(field, at)
        assert loc not in _refusal_at(body, caps), (name, field, at)
        body, loc = _body(field, past)
        assert loc in _refusal_at(body, caps), (name, field, past)
        probed.add(field)
    expected = {"locations", "starts", "initial_guesses", "max_iterations", "characteristic_length"}
    assert probed <= expected and {"locations", "starts", "max_iterations"} <= probed
    if caps:  # every cap is below the model's limit: each shows in the schema
        assert probed == expected
