"""Issue 20, item 6: a planar design as DXF, read back with ezdxf and checked against plain
geometry (the crafted crank-rocker of test_defects, in the pose of location 1)."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import ezdxf
import numpy as np
import pytest

from solver.dxf import LAYERS, design_dxf
from solver.errors import NotPlanar
from solver.synthesis.evaluate import evaluate
from solver.synthesis.schema import parse_evaluate
from tests.solver.test_defects import A_M, B_M, COUPLER, CRANK_ROCKER, assemble, linkage

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def read(data: bytes) -> Any:
    return ezdxf.read(io.StringIO(data.decode("utf-8")))


def on(doc: Any, layer: str, kind: str) -> list[Any]:
    return [e for e in doc.modelspace() if e.dxf.layer == layer and e.dxftype() == kind]


def points(entities: list[Any]) -> list[tuple[float, float]]:
    return sorted((round(e.dxf.center.x, 9), round(e.dxf.center.y, 9)) for e in entities)


def test_a_planar_4r_is_drawn_at_true_scale_with_every_link_dimensioned() -> None:
    thetas = (35, 80, 130, 190, 250, 300)
    design, poses = linkage(**CRANK_ROCKER, configurations=[(t, 1) for t in thetas])
    requests = [parse_evaluate({"chain": "planar_4r", "locations": poses, "design": design | {"branch": br},
                                "options": {"frame": "centred", "characteristic_length": 2.0}}) for br in (1, -1)]
    # The branch on which the poses lie (mode +1 of the plain geometry).
    request = min(requests, key=lambda r: evaluate(r)["objective"])
    assert evaluate(request)["objective"] < 1e-20
    doc = read(design_dxf(request))
    assert {layer.dxf.name for layer in doc.layers} >= set(LAYERS)
    # The pose of location 1: the crank at 35 deg, by plain geometry.
    O, C = np.array(CRANK_ROCKER["O"]), np.array(CRANK_ROCKER["C"])
    placed = assemble(O, CRANK_ROCKER["a"], C, CRANK_ROCKER["b"], np.radians(35), 1)
    assert placed is not None
    A, B = placed
    assert points(on(doc, "GROUND_PIVOTS", "CIRCLE")) == points_of([O, C])
    assert points(on(doc, "MOVING_PIVOTS", "CIRCLE")) == points_of([A, B])
    lines = {frozenset(((round(e.dxf.start.x, 9), round(e.dxf.start.y, 9)),
                        (round(e.dxf.end.x, 9), round(e.dxf.end.y, 9)))) for e in on(doc, "LINKS", "LINE")}
    assert lines == {frozenset(points_of(pair)) for pair in ([O, C], [O, A], [C, B])}
    # The coupler: its two pivots and the moving frame's origin of location 1.
    (body,) = on(doc, "COUPLER", "LWPOLYLINE")
    corners = sorted((round(x, 9), round(y, 9)) for x, y in body.get_points("xy"))
    origin = [poses[0]["x"], poses[0]["y"]]
    assert corners == points_of([A, B, np.array(origin)])
    # One aligned dimension per link, measuring its length.
    measured = sorted(d.get_measurement() for d in on(doc, "DIMENSIONS", "DIMENSION"))
    expected = sorted([4.2, CRANK_ROCKER["a"], COUPLER, CRANK_ROCKER["b"]])
    assert measured == pytest.approx(expected, rel=1e-9)
    assert COUPLER == pytest.approx(float(np.linalg.norm(B_M - A_M)))
    labels = {e.dxf.text for e in on(doc, "LABELS", "TEXT")}
    assert labels == {"O", "A", "B", "C"}


def points_of(ps: list[np.ndarray]) -> list[tuple[float, float]]:
    return sorted((round(float(p[0]), 9), round(float(p[1]), 9)) for p in ps)


def test_a_planar_dyad_is_drawn_with_its_crank_dimensioned() -> None:
    body = json.loads((EXAMPLES / "planar_rr.json").read_text())
    design = {"u": [14.98, -2.08], "v": [-11.22, 4.62], "a": 6.45}
    doc = read(design_dxf(parse_evaluate({"chain": "planar_rr", "locations": body["locations"], "design": design})))
    (fixed,) = on(doc, "GROUND_PIVOTS", "CIRCLE")
    assert (fixed.dxf.center.x, fixed.dxf.center.y) == pytest.approx(design["u"])
    (moving,) = on(doc, "MOVING_PIVOTS", "CIRCLE")
    assert np.hypot(moving.dxf.center.x - design["u"][0], moving.dxf.center.y - design["u"][1]) \
        == pytest.approx(6.45)
    (dim,) = on(doc, "DIMENSIONS", "DIMENSION")
    assert dim.get_measurement() == pytest.approx(6.45, rel=1e-9)


def test_spherical_and_spatial_designs_are_refused_with_a_reason() -> None:
    body = json.loads((EXAMPLES / "spherical_rr.json").read_text())
    design = {"fixed_axis": [0.0, 0.0, 1.0], "moving_axis": [1.0, 0.0, 0.0], "alpha_deg": 60.0}
    request = parse_evaluate({"chain": "spherical_rr", "locations": body["locations"], "design": design})
    with pytest.raises(NotPlanar, match="planar chains; spherical_rr is spherical"):
        design_dxf(request)


# -- the slider chains: exact tasks of hand-built linkages (tests/solver/test_slider*.py, test_prrp.py) --
def rot(t: float) -> np.ndarray:
    return np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])


def unit(v: Any) -> np.ndarray:
    return np.asarray(v, float) / np.linalg.norm(v)


def slider_case(chain: str) -> tuple[dict[str, Any], list[dict[str, float]]]:
    """A known linkage of ``chain`` (its design with the branch that fits) and an exact task of it."""
    from tests.solver import test_prrp, test_slider, test_slider_loops

    if chain in ("planar_pr", "planar_rp"):
        return test_slider.DESIGN[chain], test_slider.exact_task(chain)
    if chain == "planar_prrp":
        return test_prrp.PRRP | {"branch": 1}, test_prrp.locations(np.linspace(-0.6, 0.8, 7))
    design = test_slider_loops.DESIGN[chain]
    locs = test_slider_loops.locations(chain, np.linspace(10, 300, 7))
    return test_slider_loops.best_branch(chain, locs, design)["design"] | design, locs


def expected(chain: str, design: dict[str, Any], locs: list[dict[str, float]]) -> dict[str, Any]:
    """By hand, at location 1's pose: the fixed and moving pivots, the links' lengths, and each
    slide as (a point of its line, its direction, the block's places over the task)."""
    poses = [(rot(np.radians(loc["theta_deg"])), np.array([loc["x"], loc["y"]])) for loc in locs]
    R0, t0 = poses[0]

    def world(p: Any) -> np.ndarray:  # a moving-frame point at location 1
        return t0 + R0 @ np.asarray(p, float)

    def pin_places(p: Any) -> np.ndarray:  # a moving pin at every location
        return np.array([t + R @ np.asarray(p, float) for R, t in poses])

    def carried(c: Any) -> np.ndarray:  # a fixed pivot seen from the body, at location 1's pose
        return np.array([world(R.T @ (np.asarray(c, float) - t)) for R, t in poses])

    if chain == "planar_pr":
        return {"fixed": {}, "moving": {"slider": world(design["moving_pivot"])}, "lengths": [],
                "slides": [(design["line_point"], unit(design["line_direction"]), pin_places(design["moving_pivot"]))]}
    if chain == "planar_rp":
        return {"fixed": {"fixed_pivot": design["fixed_pivot"]}, "moving": {}, "lengths": [],
                "slides": [(world(design["line_point"]), R0 @ unit(design["line_direction"]),
                            carried(design["fixed_pivot"]))]}
    if chain == "planar_prrp":
        return {"fixed": {}, "moving": {"B1": world(design["B1"]), "B2": world(design["B2"])},
                "lengths": [float(np.linalg.norm(np.subtract(design["B1"], design["B2"])))],
                "slides": [(design[f"line{i}_point"], unit(design[f"line{i}_direction"]), pin_places(design[f"B{i}"]))
                           for i in (1, 2)]}
    A = world(design["A"])
    if chain == "planar_rrrp":
        return {"fixed": {"O": design["O"]}, "moving": {"A": A, "B": world(design["B"])},
                "lengths": [design["a"], float(np.linalg.norm(np.subtract(design["A"], design["B"])))],
                "slides": [(design["line_point"], unit(design["line_direction"]), pin_places(design["B"]))]}
    return {"fixed": {"O": design["O"], "C": design["C"]}, "moving": {"A": A},
            "lengths": [design["a"], float(np.linalg.norm(np.subtract(design["O"], design["C"])))],
            "slides": [(world(design["line_point"]), R0 @ unit(design["line_direction"]), carried(design["C"]))]}


def cross(u: np.ndarray, v: np.ndarray) -> float:
    return float(u[0] * v[1] - u[1] * v[0])


@pytest.mark.parametrize("chain", ["planar_pr", "planar_rp", "planar_rrrp", "planar_rrpr", "planar_prrp"])
def test_a_slider_chain_is_drawn_with_its_slides_over_their_strokes(chain: str) -> None:
    design, locs = slider_case(chain)
    request = parse_evaluate({"chain": chain, "locations": locs, "design": design})
    assert evaluate(request)["objective"] < 1e-20  # exact: the pose drawn is location 1 itself
    want = expected(chain, design, locs)
    doc = read(design_dxf(request))
    assert {layer.dxf.name for layer in doc.layers} >= set(LAYERS)
    assert points(on(doc, "GROUND_PIVOTS", "CIRCLE")) == points_of([np.array(p) for p in want["fixed"].values()])
    assert points(on(doc, "MOVING_PIVOTS", "CIRCLE")) == points_of(list(want["moving"].values()))
    assert {e.dxf.text for e in on(doc, "LABELS", "TEXT")} == set(want["fixed"]) | set(want["moving"])
    lines, blocks = on(doc, "SLIDES", "LINE"), on(doc, "BLOCKS", "LWPOLYLINE")
    assert len(lines) == len(blocks) == len(want["slides"])
    strokes = []
    for point, d, places in want["slides"]:
        point = np.asarray(point, float)
        s = (places - point) @ d
        assert np.abs([cross(d, p - point) for p in places]).max() < 1e-9  # the places are on the line
        strokes.append(float(s.max() - s.min()))
        # The drawn line: on the hand-built line, along it, and over the whole stroke with a margin.
        (line,) = [e for e in lines if abs(cross(d, np.array(e.dxf.start.vec2) - point)) < 1e-9
                   and abs(cross(d, np.array(e.dxf.end.vec2) - point)) < 1e-9]
        ends = sorted(((np.array(line.dxf.start.vec2) - point) @ d, (np.array(line.dxf.end.vec2) - point) @ d))
        assert ends[0] < s.min() - 1e-3 and ends[1] > s.max() + 1e-3
        # The block: a rectangle centred on the block's place at location 1, square to the line.
        (block,) = [b for b in blocks if np.allclose(np.array(b.get_points("xy")).mean(0), places[0], atol=1e-9)]
        corners = np.array(block.get_points("xy"))
        sides = np.diff(np.vstack([corners, corners[:1]]), axis=0)
        assert all(min(abs(cross(d, e)), abs(e @ d)) < 1e-9 for e in sides)
    measured = sorted(dim.get_measurement() for dim in on(doc, "DIMENSIONS", "DIMENSION"))
    assert measured == pytest.approx(sorted(want["lengths"] + strokes), rel=1e-9)
    # The coupler's polyline holds the moving pivots and the moving frame's origin.
    (body,) = on(doc, "COUPLER", "LWPOLYLINE")
    held = {(round(x, 9), round(y, 9)) for x, y in body.get_points("xy")}
    assert held >= set(points_of([*want["moving"].values(), np.array([locs[0]["x"], locs[0]["y"]])]))
