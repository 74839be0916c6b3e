"""Issue 20 over HTTP: a result carries its request (and can be posted again), its
solutions their drivings and errors, and a planar solution downloads as DXF."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import ezdxf
import httpx
import numpy as np
import pytest
from stack_support import wait_final

from service.processes import LocalService

ROOT = Path(__file__).resolve().parents[2]


def _solve(client: httpx.Client, body: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    created = client.post("/v1/syntheses", json=body)
    assert created.status_code == 202, created.text
    view = wait_final(client, created.json()["id"], timeout=300)
    assert view["status"] == "finished", view["error"]
    return view["id"], view["result"]


@pytest.fixture(scope="module")
def finished(stack: LocalService) -> dict[str, tuple[str, dict[str, Any]]]:
    out = {}
    with httpx.Client(base_url=stack.base_url, timeout=30) as client:
        for chain in ("planar_4r", "spherical_4r", "planar_rrrp"):
            body = json.loads((ROOT / "examples" / f"{chain}.json").read_text()) | {"starts": 4}
            out[chain] = _solve(client, body)
    return out


def test_the_result_carries_its_request_and_posting_it_solves_the_same_task(
        client: httpx.Client, finished: dict[str, tuple[str, dict[str, Any]]]) -> None:
    _, result = finished["planar_4r"]
    request = result["request"]
    example = json.loads((ROOT / "examples" / "planar_4r.json").read_text())
    assert request["locations"] == example["locations"] and request["starts"] == 4
    _, again = _solve(client, request)
    assert again["request"] == request
    assert again["best"]["objective"] == pytest.approx(result["best"]["objective"], rel=1e-12)


def test_solutions_carry_drivings_and_errors(finished: dict[str, tuple[str, dict[str, Any]]]) -> None:
    for chain, keys in (("planar_4r", ("position_max", "position_rms")),
                        ("spherical_4r", ("position_max_deg", "position_rms_deg"))):
        _, result = finished[chain]
        for sol in result["solutions"]:
            assert set(sol["errors"]) == {*keys, "angle_max_deg", "angle_rms_deg"}
            assert [d["driving"] for d in sol["drivings"]] == ["O", "C"]
            assert sol["driving"] in ("O", "C")
            assert isinstance(sol["why_not_buildable"], list)
            assert (sol["why_not_buildable"] == []) == sol["defects"]["buildable"]
            field = "position_error" if chain == "planar_4r" else "position_error_deg"
            assert all(field in row and "angle_error_deg" in row for row in sol["locations"])


def test_a_planar_solution_downloads_as_dxf(
        client: httpx.Client, finished: dict[str, tuple[str, dict[str, Any]]]) -> None:
    sid, result = finished["planar_4r"]
    for k in (1, len(result["solutions"])):
        response = client.get(f"/v1/syntheses/{sid}/design.dxf", params={"solution": k})
        assert response.status_code == 200, response.text
        assert response.headers["content-type"] == "application/dxf"
        assert f'filename="{sid}-{k}.dxf"' in response.headers["content-disposition"]
        doc = ezdxf.read(io.StringIO(response.text))
        measured = sorted(d.get_measurement() for d in doc.modelspace().query("DIMENSION"))
        links = result["solutions"][k - 1]["design"]["links"]
        assert measured == pytest.approx(sorted(links.values()), rel=1e-6)
    response = client.get(f"/v1/syntheses/{sid}/design.dxf", params={"solution": 999})
    assert response.status_code == 422 and response.json()["detail"][0]["loc"] == ["query", "solution"]


def test_a_slider_crank_solution_downloads_as_dxf_with_its_slide(
        client: httpx.Client, finished: dict[str, tuple[str, dict[str, Any]]]) -> None:
    sid, result = finished["planar_rrrp"]
    design = result["solutions"][0]["design"]
    response = client.get(f"/v1/syntheses/{sid}/design.dxf")
    assert response.status_code == 200, response.text
    msp = ezdxf.read(io.StringIO(response.text)).modelspace()
    (ground,) = [e for e in msp.query("CIRCLE") if e.dxf.layer == "GROUND_PIVOTS"]
    assert (ground.dxf.center.x, ground.dxf.center.y) == pytest.approx(design["O"], abs=1e-9)
    (slide,) = [e for e in msp.query("LINE") if e.dxf.layer == "SLIDES"]
    # The slide's line runs along the design's line, through its point.
    d = np.array(design["line_direction"]) / np.linalg.norm(design["line_direction"])
    for end in (slide.dxf.start, slide.dxf.end):
        off = np.array([end.x, end.y]) - np.array(design["line_point"])
        assert abs(d[0] * off[1] - d[1] * off[0]) < 1e-9
    measured = [dim.get_measurement() for dim in msp.query("DIMENSION")]
    for link in design["links"].values():
        assert min(abs(m - link) for m in measured) < 1e-6 * max(1.0, link)


def test_a_spherical_solution_has_no_dxf(
        client: httpx.Client, finished: dict[str, tuple[str, dict[str, Any]]]) -> None:
    sid, _ = finished["spherical_4r"]
    response = client.get(f"/v1/syntheses/{sid}/design.dxf")
    assert response.status_code == 422
    (error,) = response.json()["detail"]
    assert error["loc"] == ["chain"] and "planar chains" in error["msg"]
