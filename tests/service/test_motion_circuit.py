"""/motion's circuit label: a slide without end (a PRRP with parallel slides) moves along a
``line``, not a ``full-rotation``, and the response model takes the label."""

from __future__ import annotations

import numpy as np

from service.schemas import MotionView
from solver.synthesis.motion import motion
from solver.synthesis.schema import parse_evaluate
from tests.solver.test_prrp import PARALLEL, PRRP, locations


def test_parallel_slides_move_along_a_line() -> None:
    # The coupler keeps its angle and runs along x: the hand-built task of test_prrp.
    locs = [{"x": float(t), "y": 0.0, "theta_deg": 0.0} for t in np.linspace(-1.0, 2.0, 6)]
    body = {"chain": "planar_prrp", "locations": locs, "design": PARALLEL | {"branch": -1}}
    out = motion(parse_evaluate(body), samples=40)
    assert out["circuit"] == "line"
    assert MotionView.model_validate(out).circuit == "line"
    # The window holds every location, each passed at its own nearest point.
    B1 = np.array([s["points"]["B1"] for s in out["samples"]])
    np.testing.assert_allclose(B1[:, 1], 0.0, atol=1e-12)
    assert B1[:, 0].min() <= -1.0 + 1e-9 and B1[:, 0].max() >= 2.0 - 1e-9


def test_crossed_slides_still_rock() -> None:
    body = {"chain": "planar_prrp", "locations": locations(np.linspace(-0.6, 0.8, 7)), "design": PRRP | {"branch": 1}}
    assert MotionView.model_validate(motion(parse_evaluate(body), samples=40)).circuit == "rocking"
