"""Issue 20, item 4: a string or a boolean where a number goes is a 422 naming the field, in
locations, designs, guesses, bounds and options alike (and, through the same models, exit 2
in the CLI: tests/cli/test_designer_cli.py)."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import httpx
import pytest
from pydantic import ValidationError

from solver.synthesis.schema import error_list, parse_evaluate, parse_synthesis

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
DESIGN_4R = {"O": [0.0, 0.0], "A": [-1.0, -0.6], "C": [4.2, 0.0], "B": [2.5, 0.4], "a": 1.5, "b": 3.8}


def example(name: str) -> dict[str, Any]:
    body: dict[str, Any] = json.loads((EXAMPLES / f"{name}.json").read_text())
    body.pop("initial_guesses", None)
    return body


def _set(body: dict[str, Any], path: list[Any], value: Any) -> dict[str, Any]:
    body = copy.deepcopy(body)
    node = body
    for key in path[:-1]:
        node = node.setdefault(key, {}) if isinstance(key, str) else node[key]
    node[path[-1]] = value
    return body


# (request kind, example, path to a number, the field the error names)
PLACES: list[tuple[str, str, list[Any], str]] = [
    ("synthesis", "planar_rr", ["locations", 0, "y"], "locations.0.y"),
    ("synthesis", "spherical_4r", ["locations", 2, "matrix", 1, 0], "locations.2.matrix.1.0"),
    ("synthesis", "spatial_cc", ["locations", 1, "translation", 2], "locations.1.translation.2"),
    ("synthesis", "spherical_rr", ["locations", 0, "angle_deg"], "locations.0.angle_deg"),
    ("synthesis", "planar_4r", ["initial_guesses", 0, "a"], "initial_guesses.0.a"),
    ("synthesis", "planar_4r", ["initial_guesses", 0, "B", 1], "initial_guesses.0.B.1"),
    ("synthesis", "planar_4r", ["initial_guesses", 0, "branch"], "initial_guesses.0.branch"),
    ("synthesis", "planar_4r", ["options", "bounds", "link_length"], "options.bounds.link_length.1"),
    ("synthesis", "planar_4r", ["options", "bounds", "min_transmission_angle_deg"],
     "options.bounds.min_transmission_angle_deg"),
    ("synthesis", "planar_4r", ["options", "bounds", "fixed_pivot"], "options.bounds.fixed_pivot.circle.radius"),
    ("synthesis", "planar_4r", ["options", "degenerate", "max_size"], "options.degenerate.max_size"),
    ("synthesis", "planar_4r", ["options", "characteristic_length"], "options.characteristic_length"),
    ("synthesis", "planar_4r", ["options", "max_iterations"], "options.max_iterations"),
    ("synthesis", "planar_4r", ["starts"], "starts"),
    ("evaluate", "planar_4r", ["design", "b"], "design.b"),
    ("evaluate", "planar_4r", ["design", "C", 0], "design.C.0"),
]


def bad_body(kind: str, name: str, path: list[Any], bad: Any) -> dict[str, Any]:
    """The example with the number at ``path`` replaced by ``bad`` (a string of a number or
    a boolean); a container the example lacks is filled with valid numbers first."""
    body = example(name)
    if kind == "evaluate":
        body = {"chain": body["chain"], "locations": body["locations"], "design": dict(DESIGN_4R, branch=1)}
    if path[0] == "initial_guesses":
        body["initial_guesses"] = [dict(DESIGN_4R, branch=1)]
    if path[-1] == "link_length":
        return _set(body, path, [0.5, bad])
    if path[-1] == "fixed_pivot":
        return _set(body, path, {"circle": {"centre": [0.0, 0.0], "radius": bad}})
    if path[-1] == "branch" and isinstance(bad, str):
        bad = "1"
    return _set(body, path, bad)


def _good_value(kind: str, name: str, path: list[Any]) -> dict[str, Any]:
    """The same body with a valid number there (the example's own, where it has one): the
    one change is what is refused."""
    number: Any = 1 if path[-1] in ("branch", "max_iterations", "starts") else 2.0
    body = bad_body(kind, name, path, number)
    original: Any = example(name)
    try:
        for key in path:
            original = original[key]
    except (KeyError, IndexError, TypeError):
        return body
    return _set(body, path, original)


@pytest.mark.parametrize("bad", ["4.0", True, False])
@pytest.mark.parametrize(("kind", "name", "path", "field"), PLACES)
def test_the_models_refuse_a_string_or_a_boolean_for_a_number(
        kind: str, name: str, path: list[Any], field: str, bad: Any) -> None:
    parse = parse_synthesis if kind == "synthesis" else parse_evaluate
    parse(_good_value(kind, name, path))
    with pytest.raises(ValidationError) as err:
        parse(bad_body(kind, name, path, bad))
    assert [e["field"] for e in error_list(err.value)] == [field]


@pytest.mark.parametrize(("kind", "name", "path", "field"), PLACES)
def test_the_api_answers_422_naming_the_field(
        client: httpx.Client, kind: str, name: str, path: list[Any], field: str) -> None:
    route = "/v1/syntheses" if kind == "synthesis" else "/v1/evaluate"
    for bad in ("4.0", True):
        response = client.post(route, json=bad_body(kind, name, path, bad))
        assert response.status_code == 422, response.text
        locs = [".".join(map(str, e["loc"][1:])) for e in response.json()["detail"]]
        assert field in locs, (bad, locs)
