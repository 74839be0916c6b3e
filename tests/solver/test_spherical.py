"""The spherical chains: frames, the structure equation, derivatives, synthesis, formats, designs."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError

from solver.algebra import (
    QUATERNION,
    matrix_from_quaternion,
    quaternion_from_axis_angle,
)
from solver.chains import CHAINS, catalog
from solver.chains.planar.family import grashof_class
from solver.chains.spherical.family import (
    SPHERICAL_4R,
    SPHERICAL_FAMILY,
    SPHERICAL_RR,
    angles_from_direction,
    cone_problem,
    direction_from_angles,
    random_direction,
    rotate,
    spherical_grashof_class,
    zy_rotation,
)
from solver.rotations import MATRIX_TOLERANCE, QUATERNION_NORM_TOLERANCE
from solver.synthesis.evaluate import evaluate
from solver.synthesis.multistart import Problem, solve
from solver.synthesis.schema import error_list, parse_evaluate, parse_synthesis
from tests.solver.chain_checks import (
    central_difference,
    check_derivatives,
    full_turn_linkage,
    locations_from_points,
    motion,
    objective,
    run_starts,
    task_for,
)

FAM = SPHERICAL_FAMILY
EZ = np.array([0.0, 0.0, 1.0])


def z(t: float) -> np.ndarray:
    return quaternion_from_axis_angle(EZ, t)


def x(t: float) -> np.ndarray:
    return quaternion_from_axis_angle([1.0, 0.0, 0.0], t)


def random_dyad(rng: np.random.Generator) -> np.ndarray:
    return FAM.dyad_params(random_direction(rng), random_direction(rng), rng.uniform(0.3, 1.3))


def random_linkage(rng: np.random.Generator) -> tuple[np.ndarray, int]:
    """A spherical 4R whose crank turns fully round, and its branch."""
    return full_turn_linkage(SPHERICAL_4R, rng, random_dyad, lambda r: r.uniform(0, 2 * np.pi, 2))


def noisy(D: np.ndarray, rng: np.random.Generator, sigma_deg: float = 2.0) -> np.ndarray:
    """Each rotation turned by a random small rotation (normal angle, uniform axis)."""
    turns = [quaternion_from_axis_angle(random_direction(rng), np.radians(rng.normal(0, sigma_deg)))
             for _ in D]
    return QUATERNION.mul(np.array(turns), D)


# -- frames and the structure equation --------------------------------------------------------------
def test_frame_is_z_then_y_and_maps_ez_to_the_axis() -> None:
    rng = np.random.default_rng(0)
    for lam, beta in rng.uniform(-4, 4, (5, 2)):
        q, dq = zy_rotation(lam, beta)
        product = QUATERNION.mul(z(lam), quaternion_from_axis_angle([0.0, 1.0, 0.0], beta))
        assert np.allclose(q, product, atol=1e-15)
        assert np.allclose(rotate(q, EZ), direction_from_angles(lam, beta), atol=1e-15)
        num = central_difference(lambda p: zy_rotation(*p)[0], np.array([lam, beta]), 1e-6)
        assert np.allclose(dq, num, atol=1e-9)
    s = random_direction(rng)
    assert np.allclose(direction_from_angles(*angles_from_direction(s)), s, atol=1e-15)


def test_manifold_is_the_structure_equation_and_keeps_the_twist() -> None:
    """D = f z(theta) x(alpha) z(phi) m (eq. 9), and the moving axis keeps its angle to s."""
    rng = np.random.default_rng(1)
    p = random_dyad(rng)
    joints = rng.uniform(0, 2 * np.pi, (6, 2))
    D = SPHERICAL_RR.manifold(p).evaluate(joints)[0]
    f, m = FAM.frame_fixed(p[0:2])[0], FAM.frame_moving(p[2:4])[0]
    for (theta, phi), d in zip(joints, D):
        direct = QUATERNION.mul(QUATERNION.mul(QUATERNION.mul(QUATERNION.mul(f, z(theta)), x(p[4])), z(phi)), m)
        assert np.allclose(d, direct, atol=1e-14)
    s, w, alpha = FAM.dyad_axes(p)
    assert np.allclose(rotate(D, w) @ s, np.cos(alpha), atol=1e-14)
    # The link constraint of a second dyad: e = f* D m* has e1^2 + e2^2 = sin^2(alpha/2).
    e = QUATERNION.mul(QUATERNION.mul(QUATERNION.conj(f), D), QUATERNION.conj(m))
    c, dc = FAM.link_value(p[4:])
    assert np.allclose(np.einsum("ni,ij,nj->n", e, FAM.link_P[0], e), c[0], atol=1e-14)
    num = central_difference(lambda a: FAM.link_value(a)[0], p[4:], 1e-6)
    assert np.allclose(dc, num.T, atol=1e-9)


# -- derivatives ------------------------------------------------------------------------------------
def test_cone_fit_jacobian_matches_finite_differences() -> None:
    """refine_cone's least squares takes an analytic Jacobian (not scipy's differences)."""
    rng = np.random.default_rng(4)
    q = rng.normal(size=(9, 4))
    R = matrix_from_quaternion(q / np.linalg.norm(q, axis=1, keepdims=True))
    for _ in range(5):
        s, w = (v / np.linalg.norm(v) for v in rng.normal(size=(2, 3)))
        _, residual, jacobian = cone_problem(s, w, R)
        u = rng.normal(0.0, 0.3, 5)
        h = 1e-6
        fd = np.column_stack([(residual(u + h * e) - residual(u - h * e)) / (2 * h) for e in np.eye(5)])
        assert np.abs(jacobian(u) - fd).max() < 1e-8


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rr_derivatives_match_finite_differences(seed: int) -> None:
    rng = np.random.default_rng(seed)
    check_derivatives(SPHERICAL_RR, random_dyad(rng), rng.uniform(0, 2 * np.pi, (5, 2)))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_4r_derivatives_match_finite_differences(seed: int) -> None:
    rng = np.random.default_rng(seed)
    params, branch = random_linkage(rng)
    check_derivatives(SPHERICAL_4R, params, rng.uniform(0, 2 * np.pi, (5, 1)), branch)


@pytest.mark.parametrize("chain", [SPHERICAL_RR, SPHERICAL_4R], ids=lambda c: c.name)
def test_outer_gradient_matches_finite_differences(chain: Any) -> None:
    """The envelope-theorem gradient of f against central differences of f itself."""
    rng = np.random.default_rng(5)
    if chain.closed:
        params, branch = random_linkage(rng)
        D = motion(chain, params, branch, rng.uniform(0, 2 * np.pi, (10, 1)))
    else:
        params, branch = random_dyad(rng), 1
        D = motion(chain, params, branch, rng.uniform(0, 2 * np.pi, (10, 2)))
    task = task_for(chain, locations_from_points(noisy(D, rng, 5.0)), 1)
    f, g = Problem(task, branch).fun_grad(params)
    assert f > 1e-4  # not at a minimum, so the gradient is not trivially zero
    num = central_difference(lambda p: np.array(objective(task, p, branch)), params, 1e-6)
    assert np.allclose(g, num, rtol=1e-5, atol=1e-7 * (1 + np.abs(num).max()))


# -- synthesis --------------------------------------------------------------------------------------
def same_axis(u: Any, v: np.ndarray) -> bool:
    return bool(abs(abs(float(np.dot(u, v))) - 1.0) < 1e-6)


def test_exact_recovery_of_a_random_rr_dyad() -> None:
    """Five locations of a known dyad: exact fits, and the generating dyad is among them."""
    rng = np.random.default_rng(11)
    p = random_dyad(rng)
    D = motion(SPHERICAL_RR, p, 1, rng.uniform(0, 2 * np.pi, (5, 2)))
    results = run_starts(task_for(SPHERICAL_RR, locations_from_points(D), 12))
    best = min(r["objective"] for r in results)
    assert best < 1e-10
    s, w, alpha = FAM.dyad_axes(p)
    found = [r for r in results if r["objective"] < 1e-10
             and same_axis(r["design"]["fixed_axis"], s) and same_axis(r["design"]["moving_axis"], w)]
    assert found, "the generating dyad was not found"
    # Up to the directions of the axes, the twist is the generating one.
    twist = np.radians(found[0]["design"]["link_angle_deg"])
    assert min(abs(twist - alpha), abs(np.pi - twist - alpha)) < 1e-6


def test_noisy_rr_fits_at_least_as_well_as_the_generating_dyad() -> None:
    rng = np.random.default_rng(12)
    p = random_dyad(rng)
    D = noisy(motion(SPHERICAL_RR, p, 1, rng.uniform(0, 2 * np.pi, (10, 2))), rng)
    locations = locations_from_points(D)
    result = solve(parse_synthesis({"chain": "spherical_rr", "locations": locations, "starts": 8}))
    generating = evaluate(parse_evaluate({"chain": "spherical_rr", "locations": locations,
                                          "design": FAM.design(p, False, 1, 1.0)}))
    assert generating["objective"] > 1e-4  # the noise is real
    assert result["best"]["objective"] <= generating["objective"]


@pytest.fixture(scope="module")
def fitted_4r() -> dict[str, Any]:
    """One noisy 10-location task of a known crank-rocker, its synthesis and the generator."""
    rng = np.random.default_rng(21)
    params, branch = random_linkage(rng)
    D = noisy(motion(SPHERICAL_4R, params, branch, np.sort(rng.uniform(0, 2 * np.pi, 10))[:, None]), rng)
    locations = locations_from_points(D)
    result = solve(parse_synthesis({"chain": "spherical_4r", "locations": locations, "starts": 4}))
    generating = evaluate(parse_evaluate({"chain": "spherical_4r", "locations": locations,
                                          "design": FAM.design(params, True, branch, 1.0)}))
    return {"result": result, "generating": generating, "locations": locations}


def test_noisy_4r_fits_at_least_as_well_as_the_generating_linkage(fitted_4r: dict[str, Any]) -> None:
    generating = fitted_4r["generating"]["objective"]
    assert generating > 1e-4
    assert fitted_4r["result"]["best"]["objective"] <= generating
    assert fitted_4r["generating"]["design"]["grashof"] == "crank-rocker"


def test_4r_closure_holds_along_the_fitted_motion(fitted_4r: dict[str, Any]) -> None:
    """At every fitted location the follower's moving axis keeps its link angle to its fixed
    axis: the loop closes, checked on the reported design, not the solver's quadratic forms."""
    best = fitted_4r["result"]["best"]
    design = best["design"]
    crank = FAM.dyad_params(np.array(design["fixed_axis_1"]), np.array(design["moving_axis_1"]),
                            np.radians(design["crank_alpha_deg"]))
    joints = np.radians([[row["joints"]["theta_deg"], row["joints"]["phi_deg"]] for row in best["locations"]])
    D = SPHERICAL_RR.manifold(crank).evaluate(joints)[0]
    s2, w2 = np.array(design["fixed_axis_2"]), np.array(design["moving_axis_2"])
    angles = np.arctan2(np.linalg.norm(np.cross(rotate(D, w2), s2), axis=1), rotate(D, w2) @ s2)
    assert np.abs(angles - np.radians(design["links"]["follower_deg"])).max() < 1e-9
    # ... and the fitted points are the reported distances from the task.
    q = FAM.image_points(parse_synthesis({"chain": "spherical_4r", "locations": fitted_4r["locations"]}).locations, 1.0)
    sq = np.minimum(((D - q) ** 2).sum(1), ((D + q) ** 2).sum(1))
    assert np.allclose(sq, [row["squared_distance"] for row in best["locations"]], atol=1e-12)


# -- location formats and validation ----------------------------------------------------------------
def formats_of(D: np.ndarray) -> dict[str, list[dict[str, Any]]]:
    """One set of rotations written in each of the three formats (and a sign-flipped one)."""
    R = matrix_from_quaternion(D)
    half = np.arccos(np.clip(D[:, 3], -1, 1))
    axes = D[:, :3] / np.sin(half)[:, None]
    return {
        "axis_angle": [{"axis": (3 * a).tolist(), "angle_deg": float(np.degrees(2 * t))}
                       for a, t in zip(axes, half)],
        "quaternion": [{"quaternion": d.tolist()} for d in D],
        "negated_quaternion": [{"quaternion": (-d).tolist()} for d in D],
        "matrix": [{"matrix": r.tolist()} for r in R],
    }


def test_formats_give_the_same_objective() -> None:
    rng = np.random.default_rng(31)
    p = random_dyad(rng)
    D = noisy(motion(SPHERICAL_RR, p, 1, rng.uniform(0, 2 * np.pi, (10, 2))), rng)
    design = FAM.design(p, False, 1, 1.0)
    evaluated, solved = {}, {}
    for name, locations in formats_of(D).items():
        evaluated[name] = evaluate(parse_evaluate({"chain": "spherical_rr", "locations": locations,
                                                   "design": design}))["objective"]
        request = parse_synthesis({"chain": "spherical_rr", "locations": locations, "starts": 2})
        solved[name] = solve(request)["best"]["objective"]
    assert np.ptp(list(evaluated.values())) < 1e-13
    assert np.ptp(list(solved.values())) < 1e-9 * (1 + max(solved.values()))


BAD_LOCATIONS = [
    ({"axis": [0, 0, 0], "angle_deg": 10}, "axis is zero"),
    ({"axis": [1, 0, 0]}, "axis and angle_deg go together"),
    ({"angle_deg": 10}, "axis and angle_deg go together"),
    ({"quaternion": [0, 0, 0, 1.5]}, "not a unit quaternion"),
    ({"quaternion": [0, 0, 1]}, "at least 4 items"),
    ({"matrix": [[1, 0, 0], [0, 1, 0], [0, 0, -1]]}, "reflection"),
    ({"matrix": [[1, 0.1, 0], [0, 1, 0], [0, 0, 1]]}, "not a rotation"),
    ({"matrix": [[2, 0, 0], [0, 2, 0], [0, 0, 2]]}, "not a rotation"),
    ({"matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}, "must be 3x3"),
    ({"matrix": [[1, 0, 0], [0, 1, 0], [0, 0]]}, "at least 3 items"),
    ({"matrix": [[1, 0, 0], [0, 1, 0]]}, "at least 3 items"),
    ({"quaternion": [0, 0, 0, 1], "matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}, "exactly one"),
    ({}, "exactly one"),
    ({"quaternion": [0, 0, 0, 1], "translation": [1, 2, 3]}, "Extra inputs"),
    ({"axis": [1, 0, float("nan")], "angle_deg": 10}, "finite number"),
    ({"quaternion": [0, 0, 0, float("inf")]}, "finite number"),
]


@pytest.mark.parametrize("bad, reason", BAD_LOCATIONS, ids=[r for _, r in BAD_LOCATIONS])
def test_bad_locations_name_the_location_and_the_reason(bad: dict[str, Any], reason: str) -> None:
    locations = [{"quaternion": [0, 0, 0, 1]}] * 6
    locations = locations[:3] + [bad] + locations[4:]
    with pytest.raises(ValidationError) as exc:
        parse_synthesis({"chain": "spherical_rr", "locations": locations})
    errors = error_list(exc.value)
    assert len(errors) == 1, errors
    assert errors[0]["field"].startswith("locations.3"), errors
    assert reason in errors[0]["message"], errors


def test_nearly_unit_rotations_are_normalised() -> None:
    q = np.array([0.1, -0.2, 0.3, 0.9])
    q /= np.linalg.norm(q)
    off = q * (1 + 0.9 * QUATERNION_NORM_TOLERANCE)
    R = matrix_from_quaternion(q)
    R_off = R + 0.5 * MATRIX_TOLERANCE * np.array([[1, 0, 0], [0, 0, 0], [0, 0, 0]])
    request = parse_synthesis({"chain": "spherical_rr", "locations": [
        {"quaternion": off.tolist()}, {"matrix": R_off.tolist()}, {"matrix": R.tolist()},
        {"axis": [0, 0, 5], "angle_deg": 90}, {"quaternion": q.tolist()}]})
    pts = FAM.image_points(request.locations, 1.0)
    assert np.allclose(np.linalg.norm(pts, axis=1), 1.0, atol=1e-15)
    assert np.allclose(pts[0], q, atol=1e-15)
    assert min(np.abs(pts[1] - q).max(), np.abs(pts[1] + q).max()) < MATRIX_TOLERANCE
    assert min(np.abs(pts[2] - q).max(), np.abs(pts[2] + q).max()) < 1e-15
    assert np.allclose(pts[3], [0, 0, np.sqrt(0.5), np.sqrt(0.5)], atol=1e-15)


# -- designs ----------------------------------------------------------------------------------------
def test_rr_design_round_trips_in_both_forms() -> None:
    rng = np.random.default_rng(41)
    p = random_dyad(rng)
    D = motion(SPHERICAL_RR, p, 1, rng.uniform(0, 2 * np.pi, (5, 2)))
    reported = FAM.design(p, False, 1, 1.0)
    axes_only = {k: reported[k] for k in ("fixed_axis", "moving_axis", "alpha_deg")}
    paper_only = {k: reported[k] for k in ("f", "m", "alpha")}
    scaled = dict(axes_only, fixed_axis=(7 * np.array(axes_only["fixed_axis"])).tolist())
    for design in (reported, axes_only, paper_only, scaled):
        out = evaluate(parse_evaluate({"chain": "spherical_rr", "locations": locations_from_points(D),
                                       "design": design}))
        assert out["objective"] < 1e-20
        assert np.allclose(out["design"]["fixed_axis"], reported["fixed_axis"], atol=1e-12)
    # The paper's f is any rotation taking e_z to the fixed axis: a turn about the axis is free.
    turned = QUATERNION.mul(np.array(reported["f"]), z(0.7))
    out = evaluate(parse_evaluate({"chain": "spherical_rr", "locations": locations_from_points(D),
                                   "design": dict(paper_only, f=turned.tolist())}))
    assert out["objective"] < 1e-20


@pytest.mark.parametrize("design, reason", [
    ({"fixed_axis": [0, 0, 0], "moving_axis": [0, 0, 1], "alpha_deg": 30}, "fixed_axis is zero"),
    ({"fixed_axis": [0, 0, 1], "alpha_deg": 30}, "give fixed_axis, moving_axis and alpha_deg"),
    ({"f": [0, 0, 0, 1], "m": [0, 0, 0, 3], "alpha": 0.5}, "m is not a unit quaternion"),
    ({"fixed_axis": [0, 0, 1], "moving_axis": [0, 0, 1], "alpha_deg": 30,
      "f": [0, 0, 0, 1], "m": [0, 0, 0, 1], "alpha": 0.2}, "different dyads"),
])
def test_bad_rr_designs_are_rejected(design: dict[str, Any], reason: str) -> None:
    with pytest.raises(ValidationError) as exc:
        parse_evaluate({"chain": "spherical_rr", "locations": [{"quaternion": [0, 0, 0, 1]}],
                        "design": design})
    assert reason in str(exc.value)


def test_4r_design_reports_link_angles_and_round_trips() -> None:
    rng = np.random.default_rng(42)
    params, branch = random_linkage(rng)
    reported = FAM.design(params, True, branch, 1.0)
    assert reported["branch"] == branch
    model = FAM.design_model(True).model_validate(reported)
    again, b = FAM.params_from_design(model, True, 1.0)
    assert b == branch
    assert np.allclose(FAM.design(again, True, b, 1.0)["fixed_axis_1"], reported["fixed_axis_1"])
    D = motion(SPHERICAL_4R, params, branch, rng.uniform(0, 2 * np.pi, (5, 1)))
    out = evaluate(parse_evaluate({"chain": "spherical_4r", "locations": locations_from_points(D),
                                   "design": reported}))
    assert out["objective"] < 1e-18
    links = reported["links"]
    s1, s2 = np.array(reported["fixed_axis_1"]), np.array(reported["fixed_axis_2"])
    assert links["ground_deg"] == pytest.approx(np.degrees(np.arccos(s1 @ s2)))
    assert links["crank_deg"] == pytest.approx(abs(reported["crank_alpha_deg"]))
    assert reported["grashof"] == spherical_grashof_class(*np.radians(list(links.values())))


# -- the spherical Grashof class --------------------------------------------------------------------
def test_grashof_equals_planar_rule_when_all_links_map_into_a_quarter_circle() -> None:
    """Reversing an axis supplements its two links; with an even number of obtuse links all
    four map into (0, pi/2], and there the planar inequalities are the spherical ones."""
    rng = np.random.default_rng(51)
    checked = 0
    for links in rng.uniform(0.05, np.pi - 0.05, (4000, 4)):
        obtuse = links > np.pi / 2
        if obtuse.sum() % 2:
            continue
        mapped = np.where(obtuse, np.pi - links, links)
        assert spherical_grashof_class(*links) == grashof_class(*mapped)
        checked += 1
    assert checked > 1000


def test_grashof_is_blind_to_axis_directions_and_planar_when_small() -> None:
    rng = np.random.default_rng(52)
    seen = set()
    for links in rng.uniform(0.05, np.pi - 0.05, (2000, 4)):
        cls = spherical_grashof_class(*links)
        seen.add(cls)
        for axis in range(4):  # reverse joint axis `axis`: its two adjacent links supplemented
            flipped = links.copy()
            for k in (axis, (axis - 1) % 4):
                flipped[k] = np.pi - flipped[k]
            assert spherical_grashof_class(*flipped) == cls
    assert seen == {"crank-rocker", "double-crank", "rocker-crank", "double-rocker", "triple-rocker"}
    # A small spherical linkage is nearly planar: the classes agree.
    for lengths in rng.uniform(0.2, 1.0, (500, 4)):
        assert spherical_grashof_class(*(1e-3 * lengths)) == grashof_class(*lengths)
    assert spherical_grashof_class(*np.radians([60, 30, 60, 30])) == "change-point"
    assert spherical_grashof_class(*np.radians([60, 20, 70, 60])) == "crank-rocker"


# -- registry, catalogue, examples ------------------------------------------------------------------
def test_registered_with_the_catalogue_and_the_examples_parse(examples: Any) -> None:
    assert CHAINS["spherical_rr"] is SPHERICAL_RR and CHAINS["spherical_4r"] is SPHERICAL_4R
    entries = {c["name"]: c for c in catalog()["chains"]}
    assert entries["spherical_rr"]["design_parameters"] == 5
    assert entries["spherical_4r"]["joints"] == ["theta_deg"]
    assert set(entries["spherical_rr"]["location_formats"]) == {"axis_angle", "quaternion", "matrix"}
    for name in ("spherical_rr", "spherical_4r"):
        body = json.loads((examples / f"{name}.json").read_text())
        request = parse_synthesis(body)
        assert request.chain == name and len(request.locations) == 10


def test_sampled_starts_are_valid_designs() -> None:
    rng = np.random.default_rng(61)
    q = motion(SPHERICAL_RR, random_dyad(rng), 1, rng.uniform(0, 2 * np.pi, (10, 2)))
    for p in (FAM.sample_dyad(rng, q) for _ in range(50)):
        assert p.shape == (5,) and np.all(np.isfinite(p))
        s, w, alpha = FAM.dyad_axes(p)
        assert np.isclose(np.linalg.norm(s), 1) and np.isclose(np.linalg.norm(w), 1)
        assert 0 <= alpha <= np.pi


def test_determinism_of_a_run() -> None:
    rng = np.random.default_rng(71)
    D = noisy(motion(SPHERICAL_RR, random_dyad(rng), 1, rng.uniform(0, 2 * np.pi, (10, 2))), rng)
    body = {"chain": "spherical_rr", "locations": locations_from_points(D), "starts": 3, "seed": 9}
    a, b = (solve(parse_synthesis(body)) for _ in range(2))
    assert a["best"]["objective"] == b["best"]["objective"]
    assert a["best"]["design"] == b["best"]["design"]

