"""Pictures and motion of finished syntheses, for all six chains, from the live service and
from ``motionsynth plot``."""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from stack_support import wait_final

from service.processes import LocalService

ROOT = Path(__file__).resolve().parents[2]
CHAINS = ["planar_rr", "planar_4r", "spherical_rr", "spherical_4r", "spatial_cc", "spatial_4c"]
SVG = "{http://www.w3.org/2000/svg}"


def _example(chain: str) -> dict[str, Any]:
    body: dict[str, Any] = json.loads((ROOT / "examples" / f"{chain}.json").read_text())
    return body


@pytest.fixture(scope="module")
def finished(stack: LocalService) -> dict[str, tuple[str, dict[str, Any]]]:
    """One finished synthesis per chain (two random starts each: two distinct solutions,
    mostly; exact seeds would often give one)."""
    ids = {}
    with httpx.Client(base_url=stack.base_url, timeout=30) as client:
        for chain in CHAINS:
            body = _example(chain) | {"starts": 2}
            body["options"] = body.get("options", {}) | {"starts_from": ["random"]}
            created = client.post("/v1/syntheses", json=body)
            assert created.status_code == 202, created.text
            ids[chain] = created.json()["id"]
        out = {}
        for chain, sid in ids.items():
            view = wait_final(client, sid, timeout=300)
            assert view["status"] == "finished", view["error"]
            out[chain] = (sid, view["result"])
    return out


def markers(svg: bytes) -> dict[str, int]:
    """Count the tagged groups of a picture by kind (``desired``, ``achieved``, ``pivot``, ...)."""
    counts: dict[str, int] = {}
    for element in ET.fromstring(svg).iter():
        gid = element.get("id") or ""
        kind, _, rest = gid.partition("-")
        if rest and kind in ("desired", "achieved", "pivot", "error", "trace", "optimum"):
            counts[kind] = counts.get(kind, 0) + 1
    return counts


@pytest.mark.parametrize("chain", CHAINS)
def test_plot_svg_marks_every_desired_and_achieved_location(
    client: httpx.Client, finished: dict[str, tuple[str, dict[str, Any]]], chain: str
) -> None:
    sid, result = finished[chain]
    n = len(_example(chain)["locations"])
    answer = client.get(f"/v1/syntheses/{sid}/plot.svg")
    assert answer.status_code == 200 and answer.headers["content-type"] == "image/svg+xml"
    count = markers(answer.content)
    assert count["desired"] == n and count["achieved"] == n and count["error"] == n
    assert count["pivot"] == (4 if chain.endswith(("4r", "4c")) else 2)

    png = client.get(f"/v1/syntheses/{sid}/plot.png")
    assert png.headers["content-type"] == "image/png" and png.content[:8] == b"\x89PNG\r\n\x1a\n"

    # The same picture from the body /v1/evaluate takes, with the result's options.
    body = {"chain": chain, "locations": _example(chain)["locations"],
            "design": result["best"]["design"], "options": result["options"]}
    posted = client.post("/v1/plot", json=body)
    assert posted.status_code == 200, posted.text
    assert markers(posted.content) == count


def test_solution_k_draws_another_design_and_a_missing_one_is_a_422(
    client: httpx.Client, finished: dict[str, tuple[str, dict[str, Any]]]
) -> None:
    sid, result = finished["planar_4r"]
    assert len(result["solutions"]) >= 2
    first = client.get(f"/v1/syntheses/{sid}/plot.svg").content
    second = client.get(f"/v1/syntheses/{sid}/plot.svg", params={"solution": 2}).content
    assert first != second
    missing = client.get(f"/v1/syntheses/{sid}/plot.svg", params={"solution": 99})
    assert missing.status_code == 422
    assert missing.json()["detail"][0]["loc"] == ["query", "solution"]
    assert client.get("/v1/syntheses/nope/plot.svg").status_code == 404


def test_trace_svg_has_every_start_and_the_optima(
    client: httpx.Client, finished: dict[str, tuple[str, dict[str, Any]]]
) -> None:
    sid, result = finished["planar_rr"]
    answer = client.get(f"/v1/syntheses/{sid}/trace.svg")
    assert answer.status_code == 200
    count = markers(answer.content)
    assert count["trace"] == 2 and count["optimum"] == len(result["solutions"])


def test_plot_of_a_design_that_cannot_be_assembled_is_a_422(client: httpx.Client) -> None:
    body = {"chain": "planar_4r", "locations": _example("planar_4r")["locations"],
            "design": {"O": [0, 0], "A": [0, 0], "C": [100, 0], "B": [1, 0], "a": 1, "b": 1}}
    answer = client.post("/v1/plot", json=body)
    assert answer.status_code == 422 and answer.json()["detail"][0]["loc"] == ["body", "design"]
    assert client.post("/v1/plot", json=body | {"chain": "planar_9r"}).status_code == 422


def test_motion_of_a_planar_4r_keeps_its_links_and_passes_by_every_location(
    client: httpx.Client, finished: dict[str, tuple[str, dict[str, Any]]]
) -> None:
    sid, result = finished["planar_4r"]
    answer = client.get(f"/v1/syntheses/{sid}/motion", params={"samples": 200})
    assert answer.status_code == 200, answer.text
    motion = answer.json()
    design = result["best"]["design"]
    O, C = np.array(design["O"]), np.array(design["C"])
    samples = motion["samples"]
    assert len(samples) >= 200
    A = np.array([s["points"]["A"] for s in samples])
    B = np.array([s["points"]["B"] for s in samples])
    assert np.abs(np.linalg.norm(A - O, axis=1) - abs(design["a"])).max() < 1e-9
    assert np.abs(np.linalg.norm(B - C, axis=1) - abs(design["b"])).max() < 1e-9
    coupler = np.linalg.norm(A - B, axis=1)
    assert np.ptp(coupler) < 1e-9

    # Each desired location's nearest point is on the motion, at the reported distance.
    poses = np.array([[s["pose"]["x"], s["pose"]["y"], np.radians(s["pose"]["theta_deg"])]
                      for s in samples])
    q_samples = _planar_quaternions(poses)
    reported = result["best"]["locations"]
    assert len(motion["locations"]) == len(reported)
    for i, loc in enumerate(_example("planar_4r")["locations"]):
        q = _planar_quaternions(np.array([[loc["x"], loc["y"], np.radians(loc["theta_deg"])]]))
        dist = np.minimum(np.linalg.norm(q_samples - q, axis=1), np.linalg.norm(q_samples + q, axis=1))
        assert dist.min() <= reported[i]["distance"] * (1 + 1e-6) + 1e-12
        assert motion["locations"][i]["index"] == i
        assert dist[motion["locations"][i]["sample"]] == pytest.approx(dist.min(), abs=1e-9)


def _planar_quaternions(x: np.ndarray) -> np.ndarray:
    c, s = np.cos(x[:, 2] / 2), np.sin(x[:, 2] / 2)
    return np.stack([x[:, 0] / 2 * c + x[:, 1] / 2 * s, -x[:, 0] / 2 * s + x[:, 1] / 2 * c, s, c], -1)


@pytest.mark.parametrize("chain", ["spherical_4r", "spatial_cc"])
def test_post_motion_gives_the_joints_of_every_sample(
    client: httpx.Client, finished: dict[str, tuple[str, dict[str, Any]]], chain: str
) -> None:
    _, result = finished[chain]
    body = {"chain": chain, "locations": _example(chain)["locations"],
            "design": result["best"]["design"], "options": result["options"]}
    motion = client.post("/v1/motion", json=body, params={"samples": 50}).raise_for_status().json()
    n = len(body["locations"])
    assert len(motion["samples"]) >= 50 and len(motion["locations"]) == n
    names = {name for pair in motion["links"] for name in pair}
    for sample in motion["samples"]:
        assert set(sample["points"]) == names
        assert set(sample["pose"]) >= {"quaternion"}
    if chain.startswith("spherical"):  # axis points on the unit sphere
        assert all(abs(np.linalg.norm(p) - 1) < 1e-9
                   for s in motion["samples"] for p in s["points"].values())


def test_motion_is_in_the_openapi_schema_with_an_example(client: httpx.Client) -> None:
    spec = client.get("/openapi.json").raise_for_status().json()
    post = spec["paths"]["/v1/motion"]["post"]
    assert post["requestBody"]["content"]["application/json"]["examples"]
    view = spec["components"]["schemas"]["MotionView"]
    assert view["examples"] and {"samples", "locations", "links"} <= set(view["properties"])
    for path in ("/v1/syntheses/{synthesis_id}/plot.svg", "/v1/syntheses/{synthesis_id}/plot.png",
                 "/v1/syntheses/{synthesis_id}/trace.svg", "/v1/plot",
                 "/v1/syntheses/{synthesis_id}/motion"):
        assert path in spec["paths"]


@pytest.mark.parametrize("chain", CHAINS)
def test_motionsynth_plot_draws_a_result_file(
    tmp_path: Path, finished: dict[str, tuple[str, dict[str, Any]]], chain: str
) -> None:
    _, result = finished[chain]
    # A result from the API carries no locations: --request gives them.
    (tmp_path / "result.json").write_text(json.dumps(result))
    (tmp_path / "request.json").write_text(json.dumps(_example(chain)))
    out = tmp_path / "picture.svg"
    done = subprocess.run(
        [sys.executable, "-m", "service.cli", "plot", str(tmp_path / "result.json"),
         "--request", str(tmp_path / "request.json"), "-o", str(out)],
        capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert done.returncode == 0, done.stderr
    n = len(_example(chain)["locations"])
    count = markers(out.read_bytes())
    assert count["desired"] == n and count["achieved"] == n
