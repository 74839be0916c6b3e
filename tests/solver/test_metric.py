"""``options.metric``: the image metric and the approximately bi-invariant one."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError

from solver.algebra import QUATERNION, matrix_from_quaternion, planar_quaternion_from_pose
from solver.chains.projected.family import (
    moving_frame_bound,
    near_pole,
    planar_displacements,
    planar_params,
    sphere_params,
    tangent_rotations,
)
from solver.chains.spherical.family import direction_from_angles
from solver.synthesis.evaluate import evaluate
from solver.synthesis.multistart import solve
from solver.synthesis.schema import error_list, parse_evaluate, parse_synthesis
from solver.synthesis.task import prepare

ROOT = Path(__file__).resolve().parents[2]
EVALUATE_OPTIONS = ("inner", "grid", "characteristic_length", "frame", "max_iterations", "metric")


def example(name: str) -> dict[str, Any]:
    return json.loads((ROOT / "examples" / f"{name}.json").read_text())


def same_quaternions(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.minimum(np.abs(a - b).max(1), np.abs(a + b).max(1)).max())


# -- the projection -----------------------------------------------------------------------------
def test_the_projection_and_its_inverse() -> None:
    rng = np.random.default_rng(0)
    t, theta = rng.normal(0, 0.5, (20, 2)), rng.uniform(-np.pi, np.pi, 20)
    t[0] = 0.0  # the identity's roll
    Q = tangent_rotations(t, theta)
    assert np.allclose(np.linalg.norm(Q, axis=1), 1.0)
    back_t, back_theta = planar_displacements(Q)
    assert np.allclose(back_t, t, atol=1e-12)
    assert np.allclose(np.angle(np.exp(1j * (back_theta - theta))), 0.0, atol=1e-12)
    # To first order the projection is the planar quaternion turned a quarter about z.
    small = tangent_rotations(1e-6 * t, theta)
    planar = planar_quaternion_from_pose(1e-6 * t[:, 0], 1e-6 * t[:, 1], theta)
    assert np.allclose(small[:, :2], np.column_stack([-planar[:, 1], planar[:, 0]]), atol=1e-12)


def test_a_world_rotation_is_a_left_product() -> None:
    """``P(R(psi) t, theta + psi) = z(psi) P(t, theta)`` exactly: the metric ignores it."""
    rng = np.random.default_rng(1)
    t, theta, psi = rng.normal(0, 0.5, (10, 2)), rng.uniform(-3, 3, 10), 0.7
    c, s = np.cos(psi), np.sin(psi)
    turned = tangent_rotations(t @ np.array([[c, s], [-s, c]]), theta + psi)
    z = np.array([0.0, 0.0, np.sin(psi / 2), np.cos(psi / 2)])
    assert same_quaternions(turned, QUATERNION.mul(z, tangent_rotations(t, theta))) < 1e-15


def test_dyad_parameters_map_both_ways() -> None:
    rng = np.random.default_rng(2)
    planar = rng.normal(0, 0.3, 10)
    assert np.allclose(planar_params(sphere_params(planar)), planar, atol=1e-15)
    sphere = sphere_params(planar)
    sphere[1] = -sphere[1]  # a negative polar angle: the same axis, one planar pivot
    again = sphere_params(planar_params(sphere))
    assert np.allclose(direction_from_angles(*again[:2]), direction_from_angles(*sphere[:2]), atol=1e-15)


# -- requests -----------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["planar_rr", "planar_4r", "spherical_rr", "spherical_4r"])
def test_every_reported_objective_is_evaluate_s(name: str) -> None:
    body = example(name)
    options = body.get("options", {}) | {"metric": "bi_invariant"}
    result = solve(parse_synthesis(body | {"starts": 6, "options": options}))
    assert result["options"]["metric"] == "bi_invariant" and result["options"]["characteristic_length"] > 0
    options = {k: v for k, v in result["options"].items() if k in EVALUATE_OPTIONS}
    assert result["solutions"]
    for sol in result["solutions"]:
        ev = evaluate(parse_evaluate({"chain": name, "locations": body["locations"], "design": sol["design"],
                                      "options": options}))
        assert ev["objective"] == pytest.approx(sol["objective"], rel=1e-9, abs=1e-15)


def test_spherical_bi_invariant_is_its_image_metric() -> None:
    body = example("spherical_rr") | {"starts": 4}
    image = solve(parse_synthesis(body))
    bi = solve(parse_synthesis(body | {"options": {"metric": "bi_invariant"}}))
    assert bi["best"]["objective"] == image["best"]["objective"]


@pytest.mark.parametrize("name", ["spatial_cc", "spatial_4c"])
def test_chains_without_the_metric_refuse_it_by_name(name: str) -> None:
    body = example(name) | {"options": {"metric": "bi_invariant"}}
    for parse in (parse_synthesis, parse_evaluate):
        request = body if parse is parse_synthesis else body | {"design": {}}
        with pytest.raises(ValidationError) as err:
            parse(request)
        errors = [e for e in error_list(err.value) if e["field"] == "options.metric"]
        assert errors and "only the metric(s) image" in errors[0]["message"]


def test_bounds_are_refused_under_the_projected_metric() -> None:
    body = example("planar_rr") | {"options": {"metric": "bi_invariant",
                                               "bounds": {"link_length": [1.0, 50.0]}}}
    with pytest.raises(ValidationError) as err:
        parse_synthesis(body)
    assert "takes no bounds" in str(err.value)


def _moved_world(locations: list[dict[str, float]], psi_deg: float,
                 shift: tuple[float, float]) -> list[dict[str, float]]:
    c, s = np.cos(np.radians(psi_deg)), np.sin(np.radians(psi_deg))
    return [{"x": c * p["x"] - s * p["y"] + shift[0], "y": s * p["x"] + c * p["y"] + shift[1],
             "theta_deg": p["theta_deg"] + psi_deg} for p in locations]


def _moved_body(locations: list[dict[str, float]], b: tuple[float, float]) -> list[dict[str, float]]:
    out = []
    for p in locations:
        c, s = np.cos(np.radians(p["theta_deg"])), np.sin(np.radians(p["theta_deg"]))
        out.append({"x": p["x"] + c * b[0] - s * b[1], "y": p["y"] + s * b[0] + c * b[1], "theta_deg": p["theta_deg"]})
    return out


def test_moving_and_turning_the_world_changes_neither_design_nor_objective() -> None:
    """The paper's RR task with its world turned by 35 degrees and moved by (40, -25): the
    best design is the same mechanism in the user's frame, with the same objective."""
    body = example("planar_rr") | {"starts": 12, "options": {"metric": "bi_invariant"}}
    base = solve(parse_synthesis(body))["best"]
    moved = solve(parse_synthesis(body | {"locations": _moved_world(body["locations"], 35.0, (40.0, -25.0))}))["best"]
    assert moved["objective"] == pytest.approx(base["objective"], rel=1e-8)
    c, s = np.cos(np.radians(35.0)), np.sin(np.radians(35.0))
    u = np.array([[c, -s], [s, c]]) @ np.array(base["design"]["u"]) + [40.0, -25.0]
    assert np.allclose(moved["design"]["u"], u, atol=1e-6)
    assert np.allclose(moved["design"]["v"], base["design"]["v"], atol=1e-6)
    assert moved["design"]["crank_length"] == pytest.approx(base["design"]["crank_length"], rel=1e-8)


def test_moving_the_body_frame_stays_within_the_stated_bound() -> None:
    """The paper's RR task measured from a point (3, -2) of the workpiece instead of its
    origin.  Under ``bi_invariant`` the optimum's square root moves by less than
    :func:`moving_frame_bound` (the projection's failure to be a homomorphism, a turn of
    order ``|t| |b| / R^2`` a location), which is stated before any synthesis; the paper's
    image metric (its defaults: the user's frame, length 1) has no such bound, and its
    optimum moves by 29%.  The bound is loose and this task fits so closely that the
    bi-invariant optimum moves by more (6.44e-6 to 1.19e-5): docs/metric.md."""
    body = example("planar_rr") | {"starts": 24}
    b = (3.0, -2.0)
    moved = _moved_body(body["locations"], b)
    out = {}
    for metric in ("bi_invariant", "image"):
        runs = [solve(parse_synthesis(body | {"locations": locs, "options": {"metric": metric}}))["best"]["objective"]
                for locs in (body["locations"], moved)]
        out[metric] = runs
    task = prepare(parse_synthesis(body | {"options": {"metric": "bi_invariant"}}))
    planar = parse_synthesis(body | {"options": {"frame": "centred", "characteristic_length": task.length}})
    bound = moving_frame_bound(prepare(planar).q, np.array(b) / task.length)
    f0, f1 = out["bi_invariant"]
    assert abs(np.sqrt(f1) - np.sqrt(f0)) <= bound
    g0, g1 = out["image"]
    assert abs(g1 - g0) > 0.2 * g0


def test_a_dyad_is_reported_in_its_representation_near_the_task() -> None:
    """Flipped axes and twists are one spherical dyad: :func:`near_pole` keeps its constraint
    and puts both axes in the pole's hemisphere."""
    rng = np.random.default_rng(3)
    R = matrix_from_quaternion(tangent_rotations(rng.normal(0, 0.3, (6, 2)), rng.uniform(-3, 3, 6)))
    for _ in range(5):
        p = np.array([rng.uniform(-3, 3), rng.uniform(2.0, 3.1), rng.uniform(-3, 3), rng.uniform(0, 3.1),
                      rng.uniform(-3, 3)])
        q = near_pole(p)
        s, w = direction_from_angles(p[0], p[1]), direction_from_angles(p[2], p[3])
        s2, w2 = direction_from_angles(q[0], q[1]), direction_from_angles(q[2], q[3])
        assert s2[2] >= 0 and w2[2] >= 0 and 0 <= q[4] <= np.pi
        # the same constraint, its residual negated by an odd number of flips
        assert np.allclose(np.abs(np.einsum("i,nij,j->n", s, R, w) - np.cos(p[4])),
                           np.abs(np.einsum("i,nij,j->n", s2, R, w2) - np.cos(q[4])), atol=1e-12)
