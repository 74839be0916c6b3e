"""Exact five-location synthesis (solver.chains.rotary.burmester) and the seeded starts built on it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pydantic
import pytest

from solver.algebra import matrix_from_quaternion, quaternion_from_axis_angle, quaternion_from_matrix
from solver.chains.rotary.burmester import (
    _dyad_conics,
    bilinear_solutions,
    bilinear_system,
    conic_system,
    planar_algebraic_dyads,
    planar_forms,
    planar_quadric_rows,
    planar_rr_dyads,
    spherical_rr_dyads,
)
from solver.chains.spherical.family import SPHERICAL_FAMILY
from solver.synthesis import starts
from solver.synthesis.multistart import prepare, solve
from solver.synthesis.schema import error_list, parse_synthesis
from solver.synthesis.task import Problem

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _rot2(t: float) -> np.ndarray:
    return np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])


def _rot3(axis: np.ndarray, angle: float) -> np.ndarray:
    return matrix_from_quaternion(quaternion_from_axis_angle(axis / np.linalg.norm(axis), angle))


def planar_task(rng: np.random.Generator, n: int = 5):
    """``n`` planar locations guided by a random RR dyad: ``(params, origins, rotations)``.

    The crank turns to ``theta_i`` about the fixed pivot ``u``, the body turns by ``phi_i``
    about the moving pivot ``m`` at the crank's tip: origin ``u + a e(theta_i) - R_i m``.
    """
    u, m, a = rng.normal(size=2) * 3, rng.normal(size=2) * 2, rng.uniform(0.5, 4)
    theta, phi = rng.uniform(0, 2 * np.pi, n), rng.uniform(-1.5, 1.5, n)
    R = np.array([_rot2(p) for p in phi])
    origin = u + a * np.stack([np.cos(theta), np.sin(theta)], 1) - np.einsum("nij,j->ni", R, m)
    return np.array([*u, *(-m), a]), origin, R


def spherical_task(rng: np.random.Generator, n: int = 5):
    """``n`` rotations ``R_i = rot(s, theta_i) R_0 rot(w, phi_i)`` of a random spherical
    RR dyad, ``s . R_0 w = cos(alpha)``: ``(s, w, alpha, rotations)``."""
    s, w = (v / np.linalg.norm(v) for v in rng.normal(size=(2, 3)))
    alpha = rng.uniform(0.2, np.pi - 0.2)
    e = np.cross(s, rng.normal(size=3))
    e /= np.linalg.norm(e)
    target = np.cos(alpha) * s + np.sin(alpha) * e
    R0 = _rot3(np.cross(w, target), np.arccos(np.clip(w @ target, -1, 1)))
    R = np.array([_rot3(s, rng.uniform(0, 2 * np.pi)) @ R0 @ _rot3(w, rng.uniform(0, 2 * np.pi))
                  for _ in range(n)])
    return s, w, alpha, R


def _spherical_error(found: tuple[np.ndarray, np.ndarray, float], s: np.ndarray, w: np.ndarray,
                     alpha: float) -> float:
    """Distance between two spherical dyads, blind to reversing an axis (which turns the
    twist into its supplement)."""
    a, b, c = found
    out = np.inf
    for sa in (1, -1):
        for sb in (1, -1):
            twist = c if sa * sb == 1 else np.pi - c
            out = min(out, max(np.abs(sa * a - s).max(), np.abs(sb * b - w).max(), abs(twist - alpha)))
    return out


def test_planar_forms_expand_the_circle_equation():
    rng = np.random.default_rng(0)
    _, origin, R = planar_task(rng, 3)
    m, u = rng.normal(size=2), rng.normal(size=2)
    B = planar_forms(origin, R)
    lhs = np.einsum("j,njk,k->n", np.r_[u, 1], B, np.r_[m, 1])
    rhs = ((origin + np.einsum("nij,j->ni", R, m) - u) ** 2).sum(1) - m @ m - u @ u
    np.testing.assert_allclose(lhs, rhs, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("seed", range(12))
def test_planar_exact_dyads_reproduce_the_generating_dyad(seed):
    params, origin, R = planar_task(np.random.default_rng(seed))
    found = planar_rr_dyads(origin, R)
    assert 1 <= len(found) <= 4
    assert min(np.abs(p - params).max() for p in found) < 1e-9
    for p in found:  # every dyad returned passes the five locations exactly
        u, m, a = p[:2], -p[2:4], p[4]
        radii = np.linalg.norm(origin + np.einsum("nij,j->ni", R, m) - u, axis=1)
        np.testing.assert_allclose(radii, a, rtol=1e-9)


@pytest.mark.parametrize("seed", range(12))
def test_spherical_exact_dyads_reproduce_the_generating_dyad(seed):
    s, w, alpha, R = spherical_task(np.random.default_rng(seed))
    found = spherical_rr_dyads(R)
    assert 1 <= len(found) <= 6
    assert min(_spherical_error(f, s, w, alpha) for f in found) < 1e-9
    for a, b, c in found:
        np.testing.assert_allclose(np.einsum("i,nij,j->n", a, R, b), np.cos(c), atol=1e-10)


def test_spherical_reaches_six_real_dyads_and_planar_four():
    """The counts of the algebra: six solutions of the bilinear system, of which the plane
    loses the two circular points; some tasks have them all real."""
    rng = np.random.default_rng(7)
    planar = {len(planar_rr_dyads(*planar_task(rng)[1:])) for _ in range(60)}
    spherical = {len(spherical_rr_dyads(spherical_task(rng)[3])) for _ in range(60)}
    assert max(planar) == 4 and max(spherical) == 6


def test_bilinear_solutions_solve_the_difference_equations():
    R = spherical_task(np.random.default_rng(3))[3]
    for x, y in bilinear_solutions(R):
        values = np.einsum("i,nij,j->n", y, R, x)
        assert np.ptp(values) < 1e-12


def _planar_request(origin: np.ndarray, R: np.ndarray, **extra) -> dict:
    theta = np.degrees(np.arctan2(R[:, 1, 0], R[:, 0, 0]))
    locations = [{"x": float(x), "y": float(y), "theta_deg": float(t)} for (x, y), t in zip(origin, theta)]
    return {"chain": "planar_rr", "locations": locations, **extra}


def test_family_seeds_through_a_request_reproduce_the_dyad():
    """Through the request, the image points and the family: the planar seeds are designs in
    the solver's parameters, the spherical ones too (from quaternion locations)."""
    params, origin, R = planar_task(np.random.default_rng(11))
    task = prepare(parse_synthesis(_planar_request(origin, R, starts=4)))
    seeds = starts.task_seeds(task)
    assert seeds.subsets == [{"source": "exact", "locations": [0, 1, 2, 3, 4], "dyads": len(seeds.starts)}]
    assert min(np.abs(p - params).max() for p, _, _ in seeds.starts) < 1e-9

    s, w, alpha, Rs = spherical_task(np.random.default_rng(12))
    quats = quaternion_from_matrix(Rs)
    body = {"chain": "spherical_rr", "locations": [{"quaternion": q.tolist()} for q in quats], "starts": 4}
    task = prepare(parse_synthesis(body))
    found = [SPHERICAL_FAMILY.dyad_axes(p) for p, _, _ in starts.task_seeds(task).starts]
    assert min(_spherical_error(f, s, w, alpha) for f in found) < 1e-9


def test_spread_subsets_are_distinct_fives_spread_over_the_motion():
    subsets = starts.spread_subsets(10, 4)
    assert len(subsets) == 4 and len({tuple(s) for s in subsets}) == 4
    assert all(len(set(s)) == 5 and s == sorted(s) for s in subsets)
    # no two chosen locations adjacent where ten leave room for gaps of two
    assert subsets[0] == [0, 2, 4, 6, 9]
    assert starts.spread_subsets(5, 4) == [[0, 1, 2, 3, 4]]


@pytest.mark.parametrize("value, field", [
    (["exact", "exact"], "options.starts_from"),
    (["bogus"], "options.starts_from.0"),
    ([], "options.starts_from"),
    ("exact", "options.starts_from"),
])
def test_bad_starts_from_names_the_field(value, field):
    body = json.loads((EXAMPLES / "planar_rr.json").read_text())
    with pytest.raises(pydantic.ValidationError) as exc:
        parse_synthesis(body | {"options": {"starts_from": value}})
    errors = error_list(exc.value)
    assert [e["field"] for e in errors] == [field]
    assert "starts_from" in errors[0]["field"]


def test_seeded_run_reaches_the_best_of_random_starts():
    body = json.loads((EXAMPLES / "planar_rr.json").read_text())
    random = solve(parse_synthesis(body | {"starts": 32, "options": {"starts_from": ["random"]}}))
    seeded = solve(parse_synthesis(body | {"starts": 20, "options": {"starts_from": ["exact", "random"]}}))
    assert seeded["best"]["objective"] <= random["best"]["objective"] * (1 + 1e-6)
    report = seeded["seeds"]
    assert report["from"] == ["exact", "random"]
    assert len(report["subsets"]) == starts.SEED_SUBSETS
    n_seeds = len(starts.task_seeds(prepare(parse_synthesis(body))).starts)
    assert 0 < n_seeds <= starts.SEED_STARTS
    assert report["seeded_starts"] == {"exact": list(range(n_seeds))}
    assert random["seeds"] == {"from": ["random"], "subsets": [], "seeded_starts": {}}


def test_exact_alone_runs_no_start_past_the_seeds():
    _, origin, R = planar_task(np.random.default_rng(5))
    result = solve(parse_synthesis(_planar_request(origin, R, starts=8, options={"starts_from": ["exact"]})))
    n_seeds = len(result["seeds"]["seeded_starts"]["exact"])
    assert 1 <= n_seeds <= 4
    assert result["starts"]["failed"] == 8 - n_seeds
    assert result["best"]["objective"] < 1e-18  # five locations: the exact dyad fits them


@pytest.mark.parametrize("seed", [0, 1, 2, 4, 5])
def test_planar_4r_seeds_pair_exact_dyads_into_a_five_location_four_bar(seed):
    """Two of Burmester's dyads of one five-location task make a 4R through all five: the
    planar_4r seeds pair them, so some seed fits those locations exactly."""
    _, origin, R = planar_task(np.random.default_rng(seed))
    body = _planar_request(origin, R, starts=4) | {"chain": "planar_4r"}
    task = prepare(parse_synthesis(body))
    seeds = starts.task_seeds(task)
    assert seeds.subsets == [{"source": "exact", "locations": [0, 1, 2, 3, 4], "dyads": 4}]
    assert all(p.shape == (10,) for p, _, _ in seeds.starts)
    objectives = np.array([Problem(task, branch).fun(p) for p, branch, _ in seeds.starts])
    # ranked by the compiled cold objective, which is Problem.fun's to rounding
    assert np.all(np.diff(objectives) >= -1e-12 * (1 + objectives[:-1]))
    assert objectives[0] < 1e-18


def test_quadric_rows_are_the_circle_equation():
    rng = np.random.default_rng(4)
    _, origin, R = planar_task(rng, 6)
    m, u, r = rng.normal(size=2), rng.normal(size=2), 1.7
    P, Q = u @ m, u[1] * m[0] - u[0] * m[1]
    w = np.array([P, Q, *m, *u, m @ m + u @ u - r * r, 1.0])
    circle = ((origin + np.einsum("nij,j->ni", R, m) - u) ** 2).sum(1) - r * r
    np.testing.assert_allclose(planar_quadric_rows(origin, R) @ w, circle, atol=1e-12)


@pytest.mark.parametrize("seed", range(8))
def test_algebraic_fit_of_five_locations_is_burmester(seed):
    """Five locations leave an exact pencil: its dyads are Burmester's."""
    _, origin, R = planar_task(np.random.default_rng(seed))
    exact, fitted = planar_rr_dyads(origin, R), planar_algebraic_dyads(origin, R)
    assert len(fitted) == len(exact)
    for p in exact:
        assert min(np.abs(p - q).max() for q in fitted) < 1e-9


@pytest.mark.parametrize("seed", range(4))
def test_algebraic_fit_recovers_a_dyad_from_many_locations(seed):
    params, origin, R = planar_task(np.random.default_rng(seed), 12)
    assert min(np.abs(p - params).max() for p in planar_algebraic_dyads(origin, R)) < 1e-9
    noisy = origin + np.random.default_rng(seed).normal(0.0, 1e-3, origin.shape)
    assert min(np.abs(p - params).max() for p in planar_algebraic_dyads(noisy, R)) < 0.05


def test_algebraic_and_task_seeds_come_in_the_order_named():
    body = json.loads((EXAMPLES / "planar_rr.json").read_text())
    task = prepare(parse_synthesis(body | {"options": {"starts_from": ["algebraic", "exact", "random"]}}))
    sources = [source for _, _, source in starts.task_seeds(task).starts]
    n_alg = sources.count("algebraic")
    assert 1 <= n_alg <= 4 and sources == ["algebraic"] * n_alg + ["exact"] * (len(sources) - n_alg)
    groups = starts.task_seeds(task).subsets
    assert groups[0] == {"source": "algebraic", "locations": list(range(10)), "dyads": groups[0]["dyads"]}
    assert [g["source"] for g in groups[1:]] == ["exact"] * starts.SEED_SUBSETS


def test_sources_a_chain_lacks_are_named_and_without_random_nothing_runs():
    body = json.loads((EXAMPLES / "spherical_rr.json").read_text()) | {"starts": 3}
    result = solve(parse_synthesis(body | {"options": {"starts_from": ["algebraic"], "max_iterations": 5}}))
    assert result["seeds"]["unavailable"] == ["algebraic"]
    assert result["starts"]["failed"] == 3 and result["best"] is None
    spatial = json.loads((EXAMPLES / "spatial_cc.json").read_text())
    task = prepare(parse_synthesis(spatial | {"starts": 1, "options": {"starts_from": ["algebraic", "exact"]}}))
    assert starts.seeds_report(task, [])["unavailable"] == ["algebraic"]


def test_closed_chain_without_random_runs_no_pool_pairs():
    body = json.loads((EXAMPLES / "planar_4r.json").read_text())
    task = prepare(parse_synthesis(body | {"starts": 12, "options": {"starts_from": ["exact"]}}))
    n_seeds = len(starts.task_seeds(task).starts)
    assert 0 < n_seeds <= starts.FOUR_R_SEED_STARTS
    with pytest.raises(starts.NoSeedLeft):
        starts.start_with_source(task, n_seeds, lambda t, i: pytest.fail("the pool must not run"))


@pytest.mark.parametrize("seed", [1, 5, 7])
def test_spherical_4r_seeds_pair_exact_dyads_too(seed):
    """The pairing is the families' one protocol: spherical dyads through five rotations
    pair into a spherical 4R through them."""
    R = spherical_task(np.random.default_rng(seed))[3]
    body = {"chain": "spherical_4r", "starts": 4,
            "locations": [{"quaternion": q.tolist()} for q in quaternion_from_matrix(R)]}
    task = prepare(parse_synthesis(body))
    seeds = starts.task_seeds(task)
    assert seeds.subsets[0]["locations"] == [0, 1, 2, 3, 4]
    assert min(Problem(task, branch).fun(p) for p, branch, _ in seeds.starts) < 1e-18


def _finite_difference(fun, z: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Central differences of ``fun`` (m,) at ``z`` (k,): shape (m, k)."""
    cols = [(fun(z + h * e) - fun(z - h * e)) / (2 * h) for e in np.eye(len(z))]
    return np.stack(cols, -1)


def test_newton_jacobians_match_finite_differences():
    rng = np.random.default_rng(9)
    D = rng.normal(size=(4, 3, 3))
    ex, ey = rng.normal(size=(2, 1, 3))
    z = rng.normal(size=6)

    def bilinear(v):
        return bilinear_system(D, v[None, :3], v[None, 3:], ex, ey)[0][0]

    J = bilinear_system(D, z[None, :3], z[None, 3:], ex, ey)[1][0]
    np.testing.assert_allclose(J, _finite_difference(bilinear, z), atol=1e-8)

    V = np.linalg.qr(rng.normal(size=(8, 3)))[0]
    S1, S2 = _dyad_conics()
    M1, M2 = V.T @ S1 @ V, V.T @ S2 @ V
    lam = rng.normal(size=3)
    J = conic_system(M1, M2, lam[None], ex)[1][0]
    np.testing.assert_allclose(J, _finite_difference(lambda v: conic_system(M1, M2, v[None], ex)[0][0], lam),
                               atol=1e-8)


def test_dyad_conics_vanish_exactly_on_dyad_coefficients():
    rng = np.random.default_rng(10)
    m, u = rng.normal(size=(2, 2))
    w = np.array([u @ m, u[1] * m[0] - u[0] * m[1], *m, *u, rng.normal(), 1.0])
    S1, S2 = _dyad_conics()
    assert abs(w @ S1 @ w) < 1e-14 and abs(w @ S2 @ w) < 1e-14
    w[0] += 0.1
    assert abs(w @ S1 @ w) > 1e-3


@pytest.mark.filterwarnings("error")
def test_degenerate_locations_give_no_seeds_and_no_warnings():
    """Pure translations, rotations about one point or one axis: a continuum of dyads (or
    none), no isolated solution to seed from; the algebra says so quietly."""
    rng = np.random.default_rng(0)
    still = np.repeat(np.eye(2)[None], 6, 0)
    assert planar_rr_dyads(rng.normal(size=(5, 2)), still[:5]) == []
    assert planar_algebraic_dyads(rng.normal(size=(6, 2)), still) == []
    turns = np.array([_rot2(t) for t in rng.uniform(0, 3, 5)])
    assert planar_rr_dyads(np.zeros((5, 2)), turns) == []
    about_z = np.array([_rot3(np.array([0.0, 0.0, 1.0]), t) for t in rng.uniform(0, 3, 5)])
    assert spherical_rr_dyads(about_z) == []
    assert spherical_rr_dyads(np.repeat(np.eye(3)[None], 5, 0)) == []


def test_the_dyad_pool_keeps_no_near_slider(monkeypatch: pytest.MonkeyPatch):
    """The paper's planar_4r task has near-slider dyad optima (pivots over 100 spreads away):
    the pool drops them, and keeps every other optimum in the same order."""
    from solver.synthesis import defects
    from solver.synthesis.multistart import run_start

    body = json.loads((EXAMPLES / "planar_4r.json").read_text())
    task = prepare(parse_synthesis(body | {"starts": 4}))
    monkeypatch.setattr(starts, "_POOLS", type(starts._POOLS)())
    pool = starts.dyad_pool(task, run_start)
    monkeypatch.setattr(starts, "_POOLS", type(starts._POOLS)())
    monkeypatch.setattr(starts, "POOL_REACH", float("inf"))
    every = starts.dyad_pool(task, run_start)
    limit = starts.SEED_SIZE * task.spread
    far = [(f, p) for f, p in every if defects.reach(task.chain, task.centroid, p) > limit]
    assert far, "the task has no near-slider optimum: the filter went untested"
    assert [f for f, _ in pool] == [f for f, p in every if all(p is not q for _, q in far)]
