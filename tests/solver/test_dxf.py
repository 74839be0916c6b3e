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
