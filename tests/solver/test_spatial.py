"""The spatial chains: frames, the structure equation, derivatives, synthesis, formats, designs."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError

from solver.algebra import (
    DUAL_QUATERNION,
    QUATERNION,
    dual_quaternion_from_rotation_translation,
    matrix_from_quaternion,
    quaternion_from_axis_angle,
    rotation_translation_from_dual_quaternion,
)
from solver.chains import CHAINS, catalog
from solver.chains.spatial.family import (
    SPATIAL_4C,
    SPATIAL_CC,
    SPATIAL_FAMILY,
    dual_angle,
    fit_lines,
    line_from_params,
    line_params,
)
from solver.chains.spherical.family import (
    SPHERICAL_FAMILY,
    random_direction,
    rotate,
    zy_rotation,
)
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

FAM = SPATIAL_FAMILY
IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


def screw(axis: list[float], angle: float, slide: float) -> np.ndarray:
    """Rotation by ``angle`` about and translation by ``slide`` along a coordinate axis."""
    a = np.asarray(axis, dtype=float)
    translation = dual_quaternion_from_rotation_translation(IDENTITY, slide * a)
    rotation = dual_quaternion_from_rotation_translation(quaternion_from_axis_angle(a, angle), np.zeros(3))
    return DUAL_QUATERNION.mul(translation, rotation)


def random_dyad(rng: np.random.Generator) -> np.ndarray:
    """``(lam, beta, px, py, lam', beta', qx, qy, alpha, a)`` of lines within about 1 of the origin."""
    return np.concatenate([rng.uniform(-3, 3, 1), rng.uniform(0.2, 2.9, 1), rng.normal(0, 1, 2),
                           rng.uniform(-3, 3, 1), rng.uniform(0.2, 2.9, 1), rng.normal(0, 1, 2),
                           [rng.uniform(0.3, 1.3), rng.normal(0, 1)]])


def random_joints(rng: np.random.Generator, n: int, closed: bool = False) -> np.ndarray:
    cols = [rng.uniform(0, 2 * np.pi, n), rng.normal(0, 1, n)]
    if not closed:
        cols += [rng.uniform(0, 2 * np.pi, n), rng.normal(0, 1, n)]
    return np.column_stack(cols)


def random_linkage(rng: np.random.Generator) -> tuple[np.ndarray, int]:
    """A spatial 4C whose crank turns fully round, and its branch."""
    return full_turn_linkage(SPATIAL_4C, rng, random_dyad, lambda r: random_joints(r, 1)[0])


def noisy(D: np.ndarray, rng: np.random.Generator, sigma_deg: float = 2.0, sigma: float = 0.03) -> np.ndarray:
    """Each displacement turned by a small random rotation and shifted by a small translation."""
    rot, t = rotation_translation_from_dual_quaternion(D)
    turns = np.array([quaternion_from_axis_angle(random_direction(rng), np.radians(rng.normal(0, sigma_deg)))
                      for _ in D])
    return dual_quaternion_from_rotation_translation(QUATERNION.mul(turns, rot), t + rng.normal(0, sigma, t.shape))


def carried_line(D: np.ndarray, point: np.ndarray, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points (N, 3) and directions (N, 3) of a moving-frame line at displacements D."""
    rot, t = rotation_translation_from_dual_quaternion(D)
    return rotate(rot, point) + t, rotate(rot, direction)


# -- frames and the structure equation --------------------------------------------------------------
def test_frames_place_the_lines_and_have_exact_derivatives() -> None:
    rng = np.random.default_rng(0)
    for _ in range(4):
        p = random_dyad(rng)[:4]
        g, dg = FAM.frame_fixed(p)
        R = zy_rotation(p[0], p[1])[0]
        T = dual_quaternion_from_rotation_translation(IDENTITY, [p[2], p[3], 0.0])
        assert np.allclose(g, DUAL_QUATERNION.mul(np.concatenate([R, np.zeros(4)]), T), atol=1e-15)
        # The link frame's z axis is the line: direction R e_z through R (px, py, 0).
        rot, origin = rotation_translation_from_dual_quaternion(g)
        point, direction = line_from_params(p)
        assert np.allclose(origin, point) and np.allclose(rotate(rot, [0, 0, 1.0]), direction)
        assert abs(point @ direction) < 1e-14  # the point nearest the origin
        assert np.allclose(line_params(point + 3.0 * direction, direction)[2:], p[2:])
        assert np.allclose(dg, central_difference(lambda v: FAM.frame_fixed(v)[0], p, 1e-6), atol=1e-9)
        h, dh = FAM.frame_moving(p)
        assert np.allclose(DUAL_QUATERNION.mul(g, h), [0, 0, 0, 1, 0, 0, 0, 0], atol=1e-15)
        assert np.allclose(dh, central_difference(lambda v: FAM.frame_moving(v)[0], p, 1e-6), atol=1e-9)


def test_manifold_is_the_structure_equation_and_keeps_the_dual_angle() -> None:
    """D = f z(theta, d1) x(alpha, a) z(phi, c1) m (eq. 5): the moving line keeps its twist
    and distance to the fixed line, and the link constraint's quadratic forms hold."""
    rng = np.random.default_rng(1)
    p = random_dyad(rng)
    joints = random_joints(rng, 6)
    D = SPATIAL_CC.manifold(p).evaluate(joints)[0]
    f, m = FAM.frame_fixed(p[0:4])[0], FAM.frame_moving(p[4:8])[0]
    mul = DUAL_QUATERNION.mul
    for (theta, d1, phi, c1), d in zip(joints, D):
        chain = [f, screw([0, 0, 1], theta, d1), screw([1, 0, 0], p[8], p[9]), screw([0, 0, 1], phi, c1), m]
        direct = chain[0]
        for link in chain[1:]:
            direct = mul(direct, link)
        assert np.allclose(d, direct, atol=1e-14)
    (pf, s), (pm, w) = line_from_params(p[:4]), line_from_params(p[4:8])
    points, dirs = carried_line(D, pm, w)
    for x, v in zip(points, dirs):
        twist, dist = dual_angle(pf, s, x, v)
        assert twist == pytest.approx(np.degrees(p[8]), abs=1e-10)
        assert dist == pytest.approx(abs(p[9]), abs=1e-12)
    e = mul(mul(DUAL_QUATERNION.conj(f), D), DUAL_QUATERNION.conj(m))
    c, dc = FAM.link_value(p[8:])
    assert np.allclose(np.einsum("ni,eij,nj->ne", e, FAM.link_P, e), c, atol=1e-14)
    assert np.allclose(dc, central_difference(lambda v: FAM.link_value(v)[0], p[8:], 1e-6).T, atol=1e-9)


def test_fit_lines_recovers_the_lines_of_a_dyad() -> None:
    rng = np.random.default_rng(2)
    p = random_dyad(rng)
    D = motion(SPATIAL_CC, p, 1, random_joints(rng, 6))
    rot, t = rotation_translation_from_dual_quaternion(D)
    (pf, s), (pm, w) = line_from_params(p[:4]), line_from_params(p[4:8])
    fitted = fit_lines(s, w, matrix_from_quaternion(rot), t)
    assert fitted is not None
    assert np.allclose(fitted[0], pf, atol=1e-10) and np.allclose(fitted[1], pm, atol=1e-10)
    assert fitted[2] == pytest.approx(p[9], abs=1e-10)


# -- derivatives ------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cc_derivatives_match_finite_differences(seed: int) -> None:
    rng = np.random.default_rng(seed)
    check_derivatives(SPATIAL_CC, random_dyad(rng), random_joints(rng, 4))


@pytest.mark.parametrize("seed", [0, 1])
def test_4c_derivatives_match_finite_differences(seed: int) -> None:
    rng = np.random.default_rng(seed)
    params, branch = random_linkage(rng)
    check_derivatives(SPATIAL_4C, params, random_joints(rng, 4, closed=True), branch)


@pytest.mark.parametrize("chain", [SPATIAL_CC, SPATIAL_4C], ids=lambda c: c.name)
def test_outer_gradient_matches_finite_differences(chain: Any) -> None:
    rng = np.random.default_rng(5)
    if chain.closed:
        params, branch = random_linkage(rng)
    else:
        params, branch = random_dyad(rng), 1
    D = motion(chain, params, branch, random_joints(rng, 10, chain.closed))
    task = task_for(chain, locations_from_points(noisy(D, rng, 3.0, 0.05)), 1)
    f, g = Problem(task, branch).fun_grad(params)
    assert f > 1e-4
    num = central_difference(lambda p: np.array(objective(task, p, branch)), params, 1e-6)
    assert np.allclose(g, num, rtol=1e-5, atol=1e-6 * (1 + np.abs(num).max()))


# -- synthesis --------------------------------------------------------------------------------------
def same_line(line: dict[str, list[float]], point: np.ndarray, direction: np.ndarray) -> bool:
    d = np.array(line["direction"])
    return bool(abs(abs(d @ direction) - 1) < 1e-6 and np.allclose(line["point"], point, atol=1e-5))


def test_exact_recovery_of_a_random_cc_dyad() -> None:
    rng = np.random.default_rng(11)
    p = random_dyad(rng)
    D = motion(SPATIAL_CC, p, 1, random_joints(rng, 5))
    results = run_starts(task_for(SPATIAL_CC, locations_from_points(D), 4))
    assert min(r["objective"] for r in results) < 1e-10
    (pf, s), (pm, w) = line_from_params(p[:4]), line_from_params(p[4:8])
    found = [r for r in results if r["objective"] < 1e-10
             and same_line(r["design"]["fixed_line"], pf, s) and same_line(r["design"]["moving_line"], pm, w)]
    assert found, "the generating dyad was not found"
    design = found[0]["design"]
    assert abs(design["a"]) == pytest.approx(abs(p[9]), abs=1e-6)
    twist = np.radians(abs(design["alpha_deg"]))
    assert min(abs(twist - p[8]), abs(np.pi - twist - p[8])) < 1e-6


def test_noisy_cc_fits_at_least_as_well_as_the_generating_dyad() -> None:
    rng = np.random.default_rng(12)
    p = random_dyad(rng)
    locations = locations_from_points(noisy(motion(SPATIAL_CC, p, 1, random_joints(rng, 10)), rng))
    result = solve(parse_synthesis({"chain": "spatial_cc", "locations": locations, "starts": 4}))
    generating = evaluate(parse_evaluate({"chain": "spatial_cc", "locations": locations,
                                          "design": FAM.design(p, False, 1, 1.0)}))
    assert generating["objective"] > 1e-4
    assert result["best"]["objective"] <= generating["objective"]


FOUR_C_SEED = 1
"""The known 4C of the noisy test."""


@pytest.fixture(scope="module")
def fitted_4c() -> dict[str, Any]:
    """A noisy 10-location task of a known 4C, synthesised by the solver.

    The 4C's rotations are those of its spherical indicatrix, so the run is seeded with one
    initial guess made without the generating linkage: a spherical 4R fitted to the task's
    rotations, its lines placed by least squares (``SpatialFamily.from_spherical``).  Random
    4C starts alone reach the generating objective in roughly one start in four
    (bench/chains_bench.py), too few for a test of this size.
    """
    rng = np.random.default_rng(FOUR_C_SEED)
    params, branch = random_linkage(rng)
    joints = np.column_stack([np.sort(rng.uniform(0, 2 * np.pi, 10)), rng.normal(0, 1, 10)])
    locations = locations_from_points(noisy(motion(SPATIAL_4C, params, branch, joints), rng))
    q = FAM.image_points(parse_synthesis({"chain": "spatial_4c", "locations": locations}).locations, 1.0)
    spherical = solve(parse_synthesis({"chain": "spherical_4r", "starts": 4,
                                       "locations": [{"quaternion": r.tolist()} for r in q[:, :4]]}))
    model = SPHERICAL_FAMILY.design_model(True).model_validate(spherical["best"]["design"])
    sph_params, sph_branch = SPHERICAL_FAMILY.params_from_design(model, True, 1.0)
    guess = FAM.from_spherical(sph_params, q)
    assert guess is not None
    result = solve(parse_synthesis({"chain": "spatial_4c", "locations": locations, "starts": 1,
                                    "initial_guesses": [FAM.design(guess, True, sph_branch, 1.0)]}))
    generating = evaluate(parse_evaluate({"chain": "spatial_4c", "locations": locations,
                                          "design": FAM.design(params, True, branch, 1.0)}))
    return {"result": result, "generating": generating, "locations": locations}


def test_noisy_4c_fits_at_least_as_well_as_the_generating_linkage(fitted_4c: dict[str, Any]) -> None:
    generating = fitted_4c["generating"]["objective"]
    assert generating > 1e-4
    assert fitted_4c["result"]["best"]["objective"] <= generating


def test_4c_closure_holds_along_the_fitted_motion(fitted_4c: dict[str, Any]) -> None:
    """At every fitted location the follower's moving line keeps its dual angle to its fixed
    line, checked on the reported design."""
    best = fitted_4c["result"]["best"]
    design = best["design"]
    crank = FAM.params_from_design(FAM.design_model(False).model_validate({
        "fixed_line": design["fixed_line_1"], "moving_line": design["moving_line_1"],
        "alpha_deg": design["crank_alpha_deg"], "a": design["crank_a"]}), False, 1.0)[0]
    rows = [row["joints"] for row in best["locations"]]
    joints = np.array([[np.radians(r["theta_deg"]), r["d1"], np.radians(r["phi_deg"]), r["c1"]] for r in rows])
    D = SPATIAL_CC.manifold(crank).evaluate(joints)[0]
    f2, m2 = design["fixed_line_2"], design["moving_line_2"]
    points, dirs = carried_line(D, np.array(m2["point"]), np.array(m2["direction"]))
    for x, v in zip(points, dirs):
        twist, dist = dual_angle(np.array(f2["point"]), np.array(f2["direction"]), x, v)
        assert np.radians(twist) == pytest.approx(np.radians(design["links"]["follower"]["alpha_deg"]), abs=1e-9)
        assert dist == pytest.approx(design["links"]["follower"]["a"], abs=1e-9)
    q = FAM.image_points(parse_synthesis({"chain": "spatial_4c", "locations": fitted_4c["locations"]}).locations, 1.0)
    sq = np.minimum(((D - q) ** 2).sum(1), ((D + q) ** 2).sum(1))
    assert np.allclose(sq, [row["squared_distance"] for row in best["locations"]], atol=1e-12)


# -- formats, lengths, validation -------------------------------------------------------------------
def formats_of(D: np.ndarray) -> dict[str, list[dict[str, Any]]]:
    rot, t = rotation_translation_from_dual_quaternion(D)
    R = matrix_from_quaternion(rot)
    half = np.arccos(np.clip(rot[:, 3], -1, 1))
    axes = rot[:, :3] / np.sin(half)[:, None]
    homogeneous = np.tile(np.eye(4), (len(D), 1, 1))
    homogeneous[:, :3, :3], homogeneous[:, :3, 3] = R, t
    return {
        "axis_angle": [{"axis": a.tolist(), "angle_deg": float(np.degrees(2 * h)), "translation": d.tolist()}
                       for a, h, d in zip(axes, half, t)],
        "quaternion": [{"quaternion": r.tolist(), "translation": d.tolist()} for r, d in zip(rot, t)],
        "matrix": [{"matrix": r.tolist(), "translation": d.tolist()} for r, d in zip(R, t)],
        "homogeneous": [{"matrix": h.tolist()} for h in homogeneous],
    }


def test_formats_give_the_same_objective() -> None:
    rng = np.random.default_rng(31)
    p = random_dyad(rng)
    D = noisy(motion(SPATIAL_CC, p, 1, random_joints(rng, 10)), rng)
    design = FAM.design(p, False, 1, 1.0)
    evaluated, solved = {}, {}
    for name, locations in formats_of(D).items():
        evaluated[name] = evaluate(parse_evaluate({"chain": "spatial_cc", "locations": locations,
                                                   "design": design}))["objective"]
        request = parse_synthesis({"chain": "spatial_cc", "locations": locations, "starts": 1,
                                   "options": {"max_iterations": 30}})
        solved[name] = solve(request)["best"]["objective"]
    assert np.ptp(list(evaluated.values())) < 1e-13
    assert np.ptp(list(solved.values())) < 1e-8 * (1 + max(solved.values()))


def test_characteristic_length_scales_translations_and_is_reported() -> None:
    """Scaling a task's translations by k and the length by k changes nothing but the units."""
    rng = np.random.default_rng(32)
    p = random_dyad(rng)
    D = noisy(motion(SPATIAL_CC, p, 1, random_joints(rng, 10)), rng)
    base = locations_from_points(D)
    k = 25.0
    scaled = [dict(loc, translation=(k * np.array(loc["translation"])).tolist()) for loc in base]
    design = FAM.design(p, False, 1, 1.0)
    out1 = evaluate(parse_evaluate({"chain": "spatial_cc", "locations": base, "design": design}))
    design_k = FAM.design(p, False, 1, k)
    out_k = evaluate(parse_evaluate({"chain": "spatial_cc", "locations": scaled, "design": design_k,
                                     "options": {"characteristic_length": k}}))
    assert out_k["objective"] == pytest.approx(out1["objective"], rel=1e-10)
    assert out_k["characteristic_length"] == k
    assert design_k["a"] == pytest.approx(k * design["a"])
    assert np.allclose(design_k["fixed_line"]["point"], k * np.array(design["fixed_line"]["point"]))
    # The reported slides are lengths too.
    d1 = [row["joints"]["d1"] for row in out1["locations"]]
    assert np.allclose([row["joints"]["d1"] for row in out_k["locations"]], k * np.array(d1), rtol=1e-6, atol=1e-9)
    # "auto" is the RMS spread of the translations, and the result says so.
    request = parse_synthesis({"chain": "spatial_cc", "locations": scaled, "starts": 1,
                               "options": {"characteristic_length": "auto", "max_iterations": 5}})
    t = rotation_translation_from_dual_quaternion(D)[1] * k
    rms = np.sqrt(((t - t.mean(0)) ** 2).sum(1).mean())
    assert solve(request)["options"]["characteristic_length"] == pytest.approx(rms)


def test_auto_length_of_coincident_translations_is_one() -> None:
    q = dual_quaternion_from_rotation_translation(np.tile(IDENTITY, (5, 1)), np.ones((5, 3)))
    assert FAM.auto_length(q) == 1.0


GOOD_ROTATION = {"quaternion": [0, 0, 0, 1]}
BAD_LOCATIONS = [
    (dict(GOOD_ROTATION), "needs a translation"),
    (dict(GOOD_ROTATION, translation=[1, 2]), "at least 3 items"),
    (dict(GOOD_ROTATION, translation=[1, 2, float("nan")]), "finite number"),
    ({"axis": [0, 0, 0], "angle_deg": 5, "translation": [0, 0, 0]}, "axis is zero"),
    ({"quaternion": [1, 1, 0, 1], "translation": [0, 0, 0]}, "not a unit quaternion"),
    ({"matrix": [[1, 0, 0, 1], [0, 1, 0, 2], [0, 0, 1, 3], [0, 0, 0, 1]], "translation": [1, 2, 3]},
     "already holds the translation"),
    ({"matrix": [[1, 0, 0, 1], [0, 1, 0, 2], [0, 0, 1, 3], [0, 0, 1, 1]]}, "end with the row [0, 0, 0, 1]"),
    ({"matrix": [[1, 0, 0, 1], [0, 1, 0, 2], [0, 0, -1, 3], [0, 0, 0, 1]]}, "reflection"),
    ({"matrix": [[1, 0, 0, 1], [0, 1, 0, 2], [0, 0, 1, 3]]}, "must be 3x3 (or 4x4 homogeneous), got 3x4"),
    ({"matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, 0]], "translation": [0, 0, 0]}, "got 4x3"),
]


@pytest.mark.parametrize("bad, reason", BAD_LOCATIONS, ids=[r for _, r in BAD_LOCATIONS])
def test_bad_locations_name_the_location_and_the_reason(bad: dict[str, Any], reason: str) -> None:
    good = dict(GOOD_ROTATION, translation=[0.0, 0.0, 0.0])
    locations = [good] * 3 + [bad] + [good] * 2
    with pytest.raises(ValidationError) as exc:
        parse_synthesis({"chain": "spatial_cc", "locations": locations})
    errors = error_list(exc.value)
    assert len(errors) == 1, errors
    assert errors[0]["field"].startswith("locations.3"), errors
    assert reason in errors[0]["message"], errors


# -- designs ----------------------------------------------------------------------------------------
def test_cc_design_accepts_any_point_and_direction_and_reports_the_nearest_point() -> None:
    rng = np.random.default_rng(41)
    p = random_dyad(rng)
    D = motion(SPATIAL_CC, p, 1, random_joints(rng, 5))
    reported = FAM.design(p, False, 1, 1.0)
    fixed = reported["fixed_line"]
    for point in (fixed["point"], (np.array(fixed["point"]) - 4.0 * np.array(fixed["direction"])).tolist()):
        # A direction of any length; its sense matters (it goes with the twist's).
        design = dict(reported, fixed_line={"point": point, "direction": (3 * np.array(fixed["direction"])).tolist()})
        out = evaluate(parse_evaluate({"chain": "spatial_cc", "locations": locations_from_points(D),
                                       "design": design}))
        assert out["objective"] < 1e-20
        line = out["design"]["fixed_line"]
        assert np.allclose(line["point"], fixed["point"], atol=1e-12)
        assert abs(np.dot(line["point"], line["direction"])) < 1e-12
    with pytest.raises(ValidationError) as exc:
        parse_evaluate({"chain": "spatial_cc", "locations": locations_from_points(D),
                        "design": dict(reported, moving_line={"point": [0, 0, 0], "direction": [0, 0, 0]})})
    assert "moving_line" in str(exc.value) and "direction is zero" in str(exc.value)


def test_4c_design_round_trips_and_reports_its_links() -> None:
    rng = np.random.default_rng(42)
    params, branch = random_linkage(rng)
    k = 3.0
    reported = FAM.design(params, True, branch, k)
    model = FAM.design_model(True).model_validate(reported)
    again, b = FAM.params_from_design(model, True, k)
    assert b == branch
    line = FAM.design(again, True, b, k)["fixed_line_2"]
    for key in ("point", "direction"):
        assert np.allclose(line[key], reported["fixed_line_2"][key], atol=1e-12)
    D = motion(SPATIAL_4C, params, branch, random_joints(rng, 5, closed=True))
    rot, t = rotation_translation_from_dual_quaternion(D)
    locations = [{"quaternion": r.tolist(), "translation": (k * d).tolist()} for r, d in zip(rot, t)]
    out = evaluate(parse_evaluate({"chain": "spatial_4c", "locations": locations, "design": reported,
                                   "options": {"characteristic_length": k}}))
    assert out["objective"] < 1e-18
    links = reported["links"]
    assert links["crank"]["a"] == pytest.approx(abs(reported["crank_a"]))
    f1, f2 = reported["fixed_line_1"], reported["fixed_line_2"]
    assert dual_angle(*(np.array(v) for v in (f1["point"], f1["direction"], f2["point"], f2["direction"]))) \
        == pytest.approx((links["ground"]["alpha_deg"], links["ground"]["a"]))
    # The crank turns fully round, so its spherical indicatrix is a Grashof linkage that lets it.
    assert reported["spherical_grashof"] in {"crank-rocker", "double-crank"}


# -- where the loop does not close --------------------------------------------------------------
def test_4c_rows_that_do_not_close_come_back_invalid_with_finite_derivatives() -> None:
    """A 4C whose crank does not turn fully round, over the whole crank circle with
    derivatives.  By transference the dual closure's slope in c1 is the real closure's slope
    in phi, so both vanish where the loop does not close: those rows must be invalid and
    finite, not raise (``np.linalg.solve`` raised ``LinAlgError`` before 8c39506)."""
    rng = np.random.default_rng(0)
    grid = np.zeros((360, 2))
    grid[:, 0] = np.linspace(0, 2 * np.pi, 360, endpoint=False)
    for _ in range(50):
        p1 = random_dyad(rng)
        params = np.concatenate([p1, p1 + rng.normal(0, 1, 10)])
        valid = SPATIAL_4C.manifold(params).evaluate(grid)[1]
        if 0.2 < valid.mean() < 0.8:
            break
    D, valid2, D_j, D_jj = SPATIAL_4C.manifold(params).evaluate(grid, 2)
    assert np.array_equal(valid2, valid)
    assert all(np.isfinite(a).all() for a in (D, D_j, D_jj))
    assert np.isfinite(SPATIAL_4C.manifold(params).param_jacobian(grid)).all()
    x, closes = SPATIAL_4C.open_joints(SPATIAL_4C.manifold(params), grid)
    assert np.array_equal(closes, valid) and np.all(x[~closes, 3] == 0.0)


# -- registry, catalogue, examples ------------------------------------------------------------------
def test_registered_with_the_catalogue_and_the_examples_parse(examples: Any) -> None:
    assert CHAINS["spatial_cc"] is SPATIAL_CC and CHAINS["spatial_4c"] is SPATIAL_4C
    entries = {c["name"]: c for c in catalog()["chains"]}
    assert entries["spatial_cc"]["design_parameters"] == 10
    assert entries["spatial_4c"]["design_parameters"] == 20
    assert entries["spatial_4c"]["joints"] == ["theta_deg", "d1"]
    assert set(entries["spatial_cc"]["location_formats"]) == {"axis_angle", "quaternion", "matrix", "homogeneous"}
    for name in ("spatial_cc", "spatial_4c"):
        request = parse_synthesis(json.loads((examples / f"{name}.json").read_text()))
        assert request.chain == name and len(request.locations) == 10


def test_sampled_starts_are_valid_designs_near_the_task() -> None:
    rng = np.random.default_rng(61)
    q = motion(SPATIAL_CC, random_dyad(rng), 1, random_joints(rng, 10))
    t = rotation_translation_from_dual_quaternion(q)[1]
    spread = np.sqrt(((t - t.mean(0)) ** 2).sum(1).mean())
    for p in (FAM.sample_dyad(rng, q) for _ in range(50)):
        assert p.shape == (10,) and np.all(np.isfinite(p))
        point, _ = line_from_params(p[:4])
        assert np.linalg.norm(point - t.mean(0)) < 25 * spread + np.linalg.norm(t.mean(0))


def test_from_spherical_places_the_lines_of_an_exact_4c() -> None:
    """The indicatrix of a 4C (its directions and twists) and the task fix its lines."""
    rng = np.random.default_rng(62)
    params, branch = random_linkage(rng)
    q = motion(SPATIAL_4C, params, branch, random_joints(rng, 10, closed=True))
    indicatrix = np.concatenate([np.r_[params[k:k + 2], params[k + 4:k + 6], params[k + 8]] for k in (0, 10)])
    placed = FAM.from_spherical(indicatrix, q)
    assert placed is not None
    assert np.allclose(placed, params, atol=1e-8)
