"""Exact seeds of spatial CC dyads and 4C linkages by the principle of transference."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from solver.chains.spatial.family import SPATIAL_4C, SPATIAL_FAMILY
from solver.synthesis import starts
from solver.synthesis.evaluate import evaluate
from solver.synthesis.multistart import solve
from solver.synthesis.schema import parse_evaluate, parse_synthesis
from solver.synthesis.task import prepare
from tests.solver.chain_checks import full_turn_linkage, locations_from_points, motion
from tests.solver.test_spatial import random_dyad, random_joints


def turn(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' rotation matrix (3, 3) about the unit ``axis`` by ``angle``."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def screw(point: np.ndarray, axis: np.ndarray, angle: float, slide: float) -> np.ndarray:
    """The 4x4 displacement turning by ``angle`` about, and sliding by ``slide`` along, the
    line through ``point`` with unit direction ``axis``."""
    R = turn(axis, angle)
    out = np.eye(4)
    out[:3, :3] = R
    out[:3, 3] = point - R @ point + slide * axis
    return out


def unit(v: list[float]) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    return a / np.linalg.norm(a)


# A CC dyad built from its two lines, with no use of the solver: the fixed line (world); the
# moving line (moving frame); and the body's pose B when both joints are at zero.
FIXED_POINT, FIXED_DIR = np.array([30.0, -12.0, 41.0]), unit([0.3, -0.5, 0.8])
MOVING_POINT, MOVING_DIR = np.array([2.0, 5.0, -3.0]), unit([0.7, 0.2, 0.4])
BODY = screw(np.array([25.0, -8.0, 38.0]), unit([0.1, 0.9, 0.2]), 1.1, 4.0)


def cc_poses(joints: np.ndarray) -> list[np.ndarray]:
    """The body's 4x4 poses at joints ``(theta, d1, phi, c1)`` (N, 4): a screw about the
    moving line where it lies at zero, then a screw about the fixed line."""
    moving_point = BODY[:3, :3] @ MOVING_POINT + BODY[:3, 3]
    moving_dir = BODY[:3, :3] @ MOVING_DIR
    return [screw(FIXED_POINT, FIXED_DIR, th, d1) @ screw(moving_point, moving_dir, ph, c1) @ BODY
            for th, d1, ph, c1 in joints]


def cc_joints(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.column_stack([np.linspace(0.0, 1.6, n), rng.uniform(-3, 3, n),
                            np.linspace(0.2, -1.2, n) + rng.uniform(-0.2, 0.2, n), rng.uniform(-3, 3, n)])


def locations(poses: list[np.ndarray]) -> list[dict[str, Any]]:
    return [{"matrix": P.tolist()} for P in poses]


def nearest_origin(point: np.ndarray, direction: np.ndarray) -> np.ndarray:
    return point - (point @ direction) * direction


def is_line(line: dict[str, list[float]], point: np.ndarray, direction: np.ndarray, tol: float) -> bool:
    d = unit(line["direction"])
    p = nearest_origin(np.asarray(line["point"]), d)
    return bool(abs(abs(d @ direction) - 1) < tol and np.allclose(p, nearest_origin(point, direction), atol=tol * 10))


def test_an_exact_cc_task_is_recovered_from_its_seeds_alone() -> None:
    """Eight locations of a hand-built CC dyad, its lines tens of units from the origin:
    ``starts_from: ["exact"]`` runs the seeds and nothing else, and they find it."""
    rng = np.random.default_rng(3)
    body = {"chain": "spatial_cc", "locations": locations(cc_poses(cc_joints(rng, 8))), "starts": starts.SEED_STARTS,
            "options": {"starts_from": ["exact"]}}
    task = prepare(parse_synthesis(body))
    seeds = starts.task_seeds(task)
    assert seeds.starts and all(source == "exact" for _, _, source in seeds.starts)
    assert all(group["dyads"] >= 1 for group in seeds.subsets)
    # The best seed is the dyad already, before any descent.
    assert starts.Problem(task).fun(seeds.starts[0][0]) < 1e-16
    result = solve(parse_synthesis(body))
    ran = result["seeds"]["seeded_starts"]["exact"]
    assert result["starts"]["total"] - result["starts"]["failed"] == len(ran) == len(seeds.starts)
    best = result["best"]
    assert best["objective"] < 1e-12
    design = best["design"]
    assert is_line(design["fixed_line"], FIXED_POINT, FIXED_DIR, 1e-6)
    moving_world = BODY[:3, :3] @ MOVING_POINT + BODY[:3, 3]
    # The moving line in the moving frame is the one that B carries onto the world line at zero.
    assert is_line(design["moving_line"], MOVING_POINT, MOVING_DIR, 1e-6)
    assert np.linalg.norm(np.cross(moving_world - FIXED_POINT, FIXED_DIR)) > 5  # not a trivial dyad


def test_the_seeds_of_a_cc_task_are_reported() -> None:
    rng = np.random.default_rng(4)
    body = {"chain": "spatial_cc", "locations": locations(cc_poses(cc_joints(rng, 7))), "starts": 2}
    result = solve(parse_synthesis(body))
    seeds = result["seeds"]
    assert seeds["from"] == ["exact", "random"] and "unavailable" not in seeds
    assert len(seeds["subsets"]) == len(starts.spread_subsets(7)) and seeds["seeded_starts"]["exact"] == [0, 1]


def far_cc_task(seed: int, n: int = 15) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """``n`` noisy locations of a random hand-built CC dyad whose fixed line passes tens of
    units from the origin (1.5 degrees and 0.3 units of noise a location), and its design."""
    rng = np.random.default_rng(seed)
    fixed_point, fixed_dir = rng.normal(0, 40, 3), unit(rng.normal(size=3))
    moving_point, moving_dir = rng.normal(0, 5, 3), unit(rng.normal(size=3))
    body = screw(fixed_point + rng.normal(0, 10, 3), unit(rng.normal(size=3)), rng.uniform(0, 3), rng.normal(0, 5))
    theta = np.linspace(0, rng.uniform(1.0, 2.0), n)
    phi = np.linspace(0, rng.uniform(-1.5, 1.5), n) + rng.normal(0, 0.1, n)
    d1, c1 = np.cumsum(rng.normal(0, 1.5, n)), np.cumsum(rng.normal(0, 1.5, n))
    moving_world, moving_world_dir = body[:3, :3] @ moving_point + body[:3, 3], body[:3, :3] @ moving_dir
    poses = [screw(fixed_point, fixed_dir, a, b) @ screw(moving_world, moving_world_dir, c, d) @ body
             for a, b, c, d in zip(theta, d1, phi, c1)]
    for P in poses:
        P[:3, :3] = turn(unit(rng.normal(size=3)), np.radians(rng.normal(0, 1.5))) @ P[:3, :3]
        P[:3, 3] += rng.normal(0, 0.3, 3)
    cross = np.cross(fixed_dir, moving_world_dir)
    design = {"fixed_line": {"point": fixed_point.tolist(), "direction": fixed_dir.tolist()},
              "moving_line": {"point": moving_point.tolist(), "direction": moving_dir.tolist()},
              "alpha_deg": float(np.degrees(np.arctan2(np.linalg.norm(cross), fixed_dir @ moving_world_dir))),
              "a": float((moving_world - fixed_point) @ cross / np.linalg.norm(cross))}
    return locations(poses), design


@pytest.mark.parametrize("seed", [2, 4])
def test_a_noisy_task_far_from_the_origin_beats_its_generator(seed: int) -> None:
    """Fifteen noisy locations of a CC dyad whose lines lie tens of units from the origin,
    under the default request: the solve scores no worse than the dyad that made them.
    Random starts alone (``starts_from: ["random"]``, the default's behaviour before the
    seeds) did not on these two: 9.655e-3 against the generator's 3.009e-3, and 4.609e-2
    against 3.980e-2 (bench/spatial_seeds_bench.py)."""
    locs, design = far_cc_task(seed)
    generator = evaluate(parse_evaluate({"chain": "spatial_cc", "locations": locs, "design": design}))
    assert generator["objective"] > 1e-3  # the noise is real
    result = solve(parse_synthesis({"chain": "spatial_cc", "locations": locs}))
    assert result["best"]["objective"] <= generator["objective"] * (1 + 1e-9)


@pytest.mark.parametrize("seed", [1, 2])
def test_an_exact_4c_task_has_a_seed_on_it(seed: int) -> None:
    """Eight locations of a 4C: a seed pairing two CC seeds of one subset is the 4C."""
    rng = np.random.default_rng(seed)
    params, branch = full_turn_linkage(SPATIAL_4C, rng, random_dyad, lambda r: random_joints(r, 1)[0])
    joints = np.column_stack([np.sort(rng.uniform(0, 2 * np.pi, 8)), rng.normal(0, 1, 8)])
    task = prepare(parse_synthesis({"chain": "spatial_4c", "starts": 4,
                                    "locations": locations_from_points(motion(SPATIAL_4C, params, branch, joints))}))
    seeds = starts.task_seeds(task).starts
    assert seeds and all(len(p) == SPATIAL_4C.n_params for p, _, _ in seeds)
    assert min(starts.Problem(task, b).fun(p) for p, b, _ in seeds) < 1e-16


def test_seeds_of_a_cc_dyad_are_the_spherical_ones_lifted() -> None:
    """Each seed's directions and twist are a spherical RR dyad's through the subset's
    rotations exactly (the real part), whatever the lines."""
    rng = np.random.default_rng(5)
    task = prepare(parse_synthesis({"chain": "spatial_cc", "locations": locations(cc_poses(cc_joints(rng, 9)))}))
    subset = starts.spread_subsets(len(task.q))[0]
    dyads = SPATIAL_FAMILY.seed_dyads("exact", task.q, subset)
    assert dyads
    from solver.algebra import matrix_from_quaternion
    from solver.chains.spatial.family import line_from_params
    R = matrix_from_quaternion(task.q[subset, :4])
    for p in dyads:
        (_, s), (_, w) = line_from_params(p[0:4]), line_from_params(p[4:8])
        assert np.allclose(np.einsum("i,nij,j->n", s, R, w), np.cos(p[8]), atol=1e-9)
