"""Issue 20, build items 1 and 2: defects per driving, and errors in lengths and degrees.

Ground truth is plain planar geometry (the crafted linkages of test_defects) and rigid
motions built by hand.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from solver.algebra import dual_quaternion_from_rotation_translation, quaternion_from_axis_angle
from solver.chains import CHAINS
from solver.synthesis.errors import error_summary, location_errors
from solver.synthesis.multistart import prepare, run_start, summarize
from solver.synthesis.schema import parse_synthesis
from tests.solver.test_defects import CRANK_ROCKER, configuration, evaluated, linkage, pose, rot

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def swapped(design: dict[str, Any]) -> dict[str, Any]:
    """The same planar 4R with its dyads swapped: the crank at ``C``."""
    return {"O": design["C"], "A": design["B"], "C": design["O"], "B": design["A"],
            "a": design["b"], "b": design["a"]}


def by_driving(solution: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {d["driving"]: d for d in solution["drivings"]}


def solve(body: dict[str, Any]) -> dict[str, Any]:
    task = prepare(parse_synthesis(body))
    return summarize(task, [run_start(task, i) for i in range(task.total_starts)], 0.0)


def test_a_crank_rocker_given_from_its_rocker_is_reported_from_its_crank() -> None:
    design, poses = linkage(**CRANK_ROCKER, configurations=[(t, 1) for t in (10, 60, 120, 170, 230, 290)])
    out = evaluated(swapped(design), poses)  # dyad 1 is now the rocker
    assert out["objective"] < 1e-20
    drivings = by_driving(out)
    assert set(drivings) == {"O", "C"}
    # From the rocker the motion rocks through both dead points; from the crank it is clean.
    rocker, crank = drivings["O"], drivings["C"]
    assert not rocker["buildable"] and not rocker["defects"]["branch"]
    assert rocker["defects"]["mobility"]["input"] == "rocker"
    assert any(w.startswith("branch: dead point passed at") for w in rocker["why_not_buildable"])
    assert crank["buildable"] and crank["why_not_buildable"] == []
    assert crank["defects"]["mobility"] == {"input": "crank", "range_deg": [0.0, 360.0],
                                            "grashof": "crank-rocker"}
    assert out["driving"] == "C" and out["defects"] == crank["defects"] and out["why_not_buildable"] == []
    # The crank's travel is the plain geometry's: the poses were made 50, 60, 50, 60, 60 apart.
    assert np.abs(crank["defects"]["input_travel_deg"]) == pytest.approx([50, 60, 50, 60, 60], abs=1e-6)
    # Given from its crank, the same linkage keeps the fit's driving.
    same = evaluated(design, poses)
    assert same["driving"] == "O" and same["defects"]["buildable"]
    assert not by_driving(same)["C"]["buildable"]


def test_eight_exact_locations_of_a_crank_rocker_come_back_buildable_from_the_crank() -> None:
    thetas = (0, 40, 85, 130, 180, 225, 270, 315)
    _, poses = linkage(**CRANK_ROCKER, configurations=[(t, 1) for t in thetas])
    result = solve({"chain": "planar_4r", "locations": poses, "seed": 0})
    best = result["best"]
    assert best["objective"] < 1e-18
    assert best["defects"]["buildable"] and best["why_not_buildable"] == []
    assert best["defects"]["mobility"]["input"] == "crank"
    assert best["defects"]["order_reached"] == list(range(1, 9))
    # The motor sits at the crank's ground pivot (0, 0), whichever dyad the fit called 1.
    pivot = best["design"]["O"] if best["driving"] == "O" else best["design"]["C"]
    assert pivot == pytest.approx(CRANK_ROCKER["O"], abs=1e-6)
    assert best["errors"]["position_max"] < 1e-8 and best["errors"]["angle_max_deg"] < 1e-6


def test_the_papers_best_is_reported_in_its_buildable_crank_rocker_driving() -> None:
    result = solve(json.loads((EXAMPLES / "planar_4r.json").read_text()))
    best = result["best"]
    assert best["objective"] == pytest.approx(2.9754e-2, rel=1e-4)
    assert best["design"]["grashof"] == "rocker-crank"  # as parameterised: crank at O rocks
    drivings = by_driving(best)
    assert not drivings["O"]["buildable"] and drivings["O"]["why_not_buildable"]
    assert best["driving"] == "C" and drivings["C"]["buildable"]
    assert best["defects"]["mobility"]["grashof"] == "crank-rocker"
    assert best["defects"]["mobility"]["input"] == "crank"


def test_require_asks_whether_some_driving_meets_it() -> None:
    design, poses = linkage(**CRANK_ROCKER, configurations=[(t, 1) for t in (10, 60, 120, 170, 230, 290)])
    body = {"chain": "planar_4r", "locations": poses, "starts": 1,
            "initial_guesses": [swapped(design) | {"branch": 1}, swapped(design) | {"branch": -1}]}
    for require in ([], ["crank", "branch"]):
        result = solve(body | {"options": {"require": require}})
        exact = [s for s in result["solutions"] if s["objective"] < 1e-20]
        assert len(exact) == 1, result["warnings"]
        (sol,) = exact
        # Reported from the crank, whichever dyad the design calls 1; the rocker drive fails.
        crank = sol["design"]["O"] if sol["driving"] == "O" else sol["design"]["C"]
        assert crank == pytest.approx(CRANK_ROCKER["O"], abs=1e-9)
        assert sol["defects"]["mobility"]["input"] == "crank" and sol["defects"]["branch"]
        other = by_driving(sol)["C" if sol["driving"] == "O" else "O"]
        assert other["defects"]["mobility"]["input"] == "rocker" and not other["defects"]["branch"]
        assert all("crank" == s["defects"]["mobility"]["input"] for s in result["solutions"]) or not require


# -- errors ------------------------------------------------------------------------------------
def achieved_pose(design: dict[str, Any], row: dict[str, Any]) -> dict[str, float]:
    """The coupler's pose at a reported location's joints, by plain geometry."""
    theta, _ = configuration(design, row)
    O = np.array(design["O"])
    A = O + design["a"] * np.array([np.cos(theta), np.sin(theta)])
    psi = theta + np.radians(row["joints"]["phi_deg"])
    B = A + rot(psi) @ (np.array(design["B"]) - np.array(design["A"]))
    return pose(A, B)


def test_planar_errors_are_the_distance_and_angle_to_the_achieved_pose() -> None:
    design, poses = linkage(**CRANK_ROCKER, configurations=[(t, 1) for t in (10, 60, 120, 170, 230, 290)])
    rng = np.random.default_rng(5)
    desired = [{"x": p["x"] + dx, "y": p["y"] + dy, "theta_deg": p["theta_deg"] + dt}
               for p, (dx, dy, dt) in zip(poses, rng.normal(0, [0.05, 0.05, 2.0], (6, 3)))]
    for frame in ("as_given", "centred"):
        out = evaluated(design | {"branch": 1}, desired) if frame == "as_given" else \
            evaluated_with(design, desired, {"frame": "centred", "characteristic_length": 3.0})
        position, angle = [], []
        for want, row in zip(desired, out["locations"]):
            got = achieved_pose(design, row)
            d = np.hypot(want["x"] - got["x"], want["y"] - got["y"])
            a = abs((want["theta_deg"] - got["theta_deg"] + 180) % 360 - 180)
            assert row["position_error"] == pytest.approx(d, rel=1e-9, abs=1e-12), frame
            assert row["angle_error_deg"] == pytest.approx(a, rel=1e-9, abs=1e-9), frame
            position.append(d)
            angle.append(a)
        assert min(position) > 1e-3 and min(angle) > 1e-2  # the test can fail
        assert out["errors"] == pytest.approx({
            "position_max": max(position), "position_rms": float(np.sqrt(np.mean(np.square(position)))),
            "angle_max_deg": max(angle), "angle_rms_deg": float(np.sqrt(np.mean(np.square(angle))))})


def evaluated_with(design: dict[str, Any], poses: list[dict[str, float]], options: dict[str, Any]) -> dict[str, Any]:
    from solver.synthesis.evaluate import evaluate
    from solver.synthesis.schema import parse_evaluate

    outs = [evaluate(parse_evaluate({"chain": "planar_4r", "locations": poses, "options": options,
                                     "design": design | {"branch": br}})) for br in (1, -1)]
    return min(outs, key=lambda out: out["objective"])


def _axis(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def test_spatial_and_spherical_errors_of_a_known_rigid_offset() -> None:
    """Achieved poses offset from the desired ones by a known rotation and translation."""
    rng = np.random.default_rng(2)
    n = 5
    axes = np.array([_axis(rng) for _ in range(n)])
    angles = rng.uniform(0, np.pi, n)
    q = quaternion_from_axis_angle(axes, angles)
    turn = rng.uniform(1.0, 30.0, n)
    # The offset turns about the moving frame's pole (0, 0, 1) by `turn`: its place stays.
    about_pole = quaternion_from_axis_angle(np.tile([0.0, 0.0, 1.0], (n, 1)), np.radians(turn))
    fam = CHAINS["spherical_4r"].family
    alg = fam.algebra
    achieved = alg.mul(q, about_pole)
    rows = location_errors(fam, q, achieved, 1.0)
    assert [r["angle_error_deg"] for r in rows] == pytest.approx(turn, rel=1e-9)
    assert [r["position_error_deg"] for r in rows] == pytest.approx(np.zeros(n), abs=1e-6)
    # About an axis at right angles to the pole the pole moves through the whole turn.
    tilt = quaternion_from_axis_angle(np.tile([1.0, 0.0, 0.0], (n, 1)), np.radians(turn))
    rows = location_errors(fam, q, alg.mul(q, tilt), 1.0)
    assert [r["position_error_deg"] for r in rows] == pytest.approx(turn, rel=1e-9)
    assert error_summary(rows)["position_max_deg"] == pytest.approx(turn.max())
    # Spatial: translations in the task's length unit, with a characteristic length of 4.
    fam = CHAINS["spatial_4c"].family
    t = rng.normal(size=(n, 3))
    shift = rng.normal(size=(n, 3))
    length = 4.0
    want = dual_quaternion_from_rotation_translation(q, t / length)
    got = dual_quaternion_from_rotation_translation(alg_mul_rot(q, tilt), (t + shift) / length)
    rows = location_errors(fam, want, -got, length)  # an image point's sign is no pose
    assert [r["position_error"] for r in rows] == pytest.approx(np.linalg.norm(shift, axis=1), rel=1e-9)
    assert [r["angle_error_deg"] for r in rows] == pytest.approx(turn, rel=1e-9)


def alg_mul_rot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return CHAINS["spherical_4r"].family.algebra.mul(a, b)
