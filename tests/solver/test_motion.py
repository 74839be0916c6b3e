"""The motion of a given design: circuits, joint places and frames (solver.synthesis.motion, pure)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from solver.synthesis.evaluate import evaluate
from solver.synthesis.motion import motion
from solver.synthesis.schema import parse_evaluate

ROOT = Path(__file__).resolve().parents[2]
LOCATIONS = json.loads((ROOT / "examples" / "planar_rr.json").read_text())["locations"]
DYAD = {"u": [15.28, -12.30], "v": [-10.05, -6.46], "a": 26.40}


@pytest.mark.parametrize("frame", ["as_given", "centred"])
def test_a_dyads_motion_keeps_its_crank_and_passes_through_its_nearest_points(frame: str) -> None:
    request = parse_evaluate({"chain": "planar_rr", "locations": LOCATIONS, "design": DYAD,
                              "options": {"frame": frame}})
    out = motion(request, 60)
    assert out["circuit"] == "path" and len(out["samples"]) >= 60
    u = np.array(DYAD["u"])
    for s in out["samples"]:  # world places in the user's frame, whatever the solver's
        assert np.linalg.norm(np.array(s["points"]["moving_pivot"]) - u) == pytest.approx(26.40, abs=1e-9)
        assert s["points"]["fixed_pivot"] == pytest.approx(DYAD["u"], abs=1e-12)
    rows = evaluate(request)["locations"]
    for loc, row in zip(out["locations"], rows):
        assert loc["distance"] == row["distance"]
        assert out["samples"][loc["sample"]]["pose"] == pytest.approx(loc["achieved"], abs=1e-9)
        # The pose's moving pivot (-v in the moving frame) is the sample's moving pivot.
        pose = loc["achieved"]
        t = np.radians(pose["theta_deg"])
        R = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
        pivot = np.array([pose["x"], pose["y"]]) - R @ np.array(DYAD["v"])
        assert out["samples"][loc["sample"]]["points"]["moving_pivot"] == pytest.approx(pivot, abs=1e-9)


def test_a_four_bar_that_cannot_turn_round_rocks_on_both_branches() -> None:
    # A triple rocker (4 + 2 > 3 + 2.5): its crank rocks between two dead points.
    design = {"O": [0, 0], "A": [0, 0], "C": [4, 0], "B": [2.5, 0], "a": 3.0, "b": 2.0}
    locations = [{"x": x, "y": 1.0, "theta_deg": 0.0} for x in (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)]
    out = motion(parse_evaluate({"chain": "planar_4r", "locations": locations, "design": design}), 100)
    assert out["circuit"] == "rocking"
    assert {s["branch"] for s in out["samples"]} == {1, -1}
    A = np.array([s["points"]["A"] for s in out["samples"]])
    B = np.array([s["points"]["B"] for s in out["samples"]])
    assert np.abs(np.linalg.norm(A, axis=1) - 3.0).max() < 1e-9
    assert np.abs(np.linalg.norm(B - [4, 0], axis=1) - 2.0).max() < 1e-9
    # The coupler |AB| is rigid; the rocking crank turns less than a full turn.
    assert np.ptp(np.linalg.norm(A - B, axis=1)) < 1e-9
    theta = np.unwrap(np.radians([s["joints"]["theta_deg"] for s in out["samples"]]))
    assert np.ptp(theta) < 2 * np.pi - 0.1
