"""The planar chains against the paper's tables, and their derivatives."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from solver.algebra import pose_from_planar_quaternion
from solver.chains.planar.family import PLANAR_4R, PLANAR_RR
from solver.nearest import joint_grid, nearest_points
from solver.synthesis.evaluate import evaluate
from solver.synthesis.multistart import Problem, prepare, solve
from solver.synthesis.schema import parse_evaluate, parse_synthesis


def evaluate_design(paper: dict, design: dict, chain: str = "planar_rr") -> dict:
    return evaluate(parse_evaluate({"chain": chain, "locations": paper["locations"], "design": design}))


def stated(value: float) -> tuple[float, float]:
    """The interval a number printed with three significant figures stands for."""
    half = 0.5 * 10.0 ** (np.floor(np.log10(abs(value))) - 2)
    return value - half, value + half


def objective_range_over_rounding(paper: dict, design: dict) -> tuple[float, float]:
    """Lowest and highest objective over the corners of the box of designs that print as
    ``design`` (every parameter given to two decimals, so within 0.005 of it).

    The objective is continuous, so every value between the two is the objective of some
    design in the box (the intermediate value theorem): a printed objective inside that
    range is one the printed design stands for.
    """
    names = [(k, i) for k, v in design.items() for i in (range(len(v)) if isinstance(v, list) else [None])]
    values = []
    for signs in itertools.product((-0.005, 0.005), repeat=len(names)):
        corner = {k: list(v) if isinstance(v, list) else v for k, v in design.items()}
        for (k, i), step in zip(names, signs):
            if i is None:
                corner[k] += step
            else:
                corner[k][i] += step
        values.append(evaluate_design(paper, corner)["objective"])
    return min(values), max(values)


@pytest.mark.parametrize(
    ("design", "objective"),
    [("paper_design", "paper_objective"), ("ravani_roth_design", "ravani_roth_objective")],
)
def test_the_papers_rr_objectives_are_those_of_its_printed_dyads(
    paper: dict, design: str, objective: str
) -> None:
    """Table 1's 3.62e-3 (the paper's dyad) and Ravani and Roth's 1.03e-2, from the paper's
    own numbers: each, within its three figures, is the objective of a dyad that prints as
    the paper's (within the two decimals of each parameter)."""
    low, high = objective_range_over_rounding(paper, paper["planar_rr"][design])
    printed_low, printed_high = stated(paper["planar_rr"][objective])
    assert low <= printed_high and printed_low <= high, (low, high, printed_low, printed_high)
    assert high - low < 0.05 * paper["planar_rr"][objective]  # and the rounding matters little


def test_paper_rr_dyad_reproduces_table_1(paper: dict) -> None:
    out = evaluate_design(paper, paper["planar_rr"]["paper_design"])
    table = np.array(paper["planar_rr"]["paper_table1_column"])
    got = np.array([row["squared_distance"] for row in out["locations"]])
    assert np.all(np.abs(got / table - 1) <= 0.25), got / table
    assert np.allclose([row["distance"] ** 2 for row in out["locations"]], got)


def test_grid_mode_is_the_paper_search_and_never_beats_refined(paper: dict) -> None:
    design = paper["planar_rr"]["paper_design"]
    refined = evaluate_design(paper, design)["objective"]
    grid = evaluate(parse_evaluate({"chain": "planar_rr", "locations": paper["locations"],
                                    "design": design, "options": {"inner": "grid", "grid": 720}}))
    assert grid["objective"] >= refined * (1 - 1e-12)
    assert grid["objective"] < 3 * refined  # a fine grid is close


def test_solve_planar_rr_defaults_beat_the_paper(paper: dict) -> None:
    result = solve(parse_synthesis({"chain": "planar_rr", "locations": paper["locations"]}))
    assert result["best"]["objective"] <= 3.62e-3
    assert result["starts"]["total"] == 32
    assert len(result["solutions"]) >= 2  # alternatives, ranked
    objectives = [s["objective"] for s in result["solutions"]]
    assert objectives == sorted(objectives)
    assert len(result["best"]["locations"]) == 10
    for row in result["best"]["locations"]:
        assert set(row) == {"squared_distance", "distance", "joints", "position_error", "angle_error_deg"}
        assert set(row["joints"]) == {"theta_deg", "phi_deg"}


def circuit_of(man, near) -> bool:
    """True when every nearest point lies on one assembly circuit of the linkage."""
    grid, _ = joint_grid(man.chain, 3600)
    theta = grid[:3600]
    _, valid = man.evaluate(theta, 0, np.ones(3600))
    if valid.all():  # the crank turns fully: the circuit is the design's branch
        return bool(np.all(near.branch == man.branch))
    # An arc of crank angles: all points inside one connected run of valid angles.
    idx = np.rint((near.joints[:, 0] % (2 * np.pi)) / (2 * np.pi / 3600)).astype(int) % 3600
    start = int(np.flatnonzero(~valid)[0])
    rolled = np.roll(valid, -start)
    runs = np.cumsum(rolled & ~np.roll(rolled, 1))
    labels = np.roll(runs, start)
    return len(set(labels[idx])) == 1 and bool(valid[idx].all())


def test_solve_planar_4r_beats_the_paper_on_one_circuit(paper: dict) -> None:
    request = parse_synthesis({"chain": "planar_4r", "locations": paper["locations"], "starts": 8})
    result = solve(request)
    best = result["best"]
    # Below Table 2's 0.1532, and the README's 2.975e-2 (eight starts, the exact seeds first,
    # find the same optimum as the sixteen it quotes), within its four figures.
    assert best["objective"] <= paper["planar_4r"]["paper_objective"]
    assert 2.9745e-2 <= best["objective"] <= 2.9755e-2, best["objective"]
    design = best["design"]
    assert design["grashof"] in {"crank-rocker", "double-crank", "rocker-crank", "double-rocker",
                                 "triple-rocker", "change-point"}
    assert {"O", "A", "C", "B", "a", "b", "branch", "links"} <= set(design)
    assert all("theta_deg" in row["joints"] for row in best["locations"])
    task = prepare(request)
    params, branch = PLANAR_4R.family.params_from_design(
        parse_evaluate({"chain": "planar_4r", "locations": paper["locations"], "design": design}).design,
        True, 1.0)
    man = PLANAR_4R.manifold(params, branch)
    near = nearest_points(man, task.q)
    assert near.objective == pytest.approx(best["objective"], rel=1e-9)
    assert circuit_of(man, near)
    # Plain geometry, independent of image space: at every nearest pose both links keep
    # their lengths, so the linkage really reaches it.
    x, y, t = pose_from_planar_quaternion(near.D)
    for xi, yi, ti in zip(x, y, t):
        R = np.array([[np.cos(ti), -np.sin(ti)], [np.sin(ti), np.cos(ti)]])
        A = np.array([xi, yi]) + R @ design["A"]
        B = np.array([xi, yi]) + R @ design["B"]
        assert np.linalg.norm(A - design["O"]) == pytest.approx(abs(design["a"]), abs=1e-9)
        assert np.linalg.norm(B - design["C"]) == pytest.approx(abs(design["b"]), abs=1e-9)


def test_same_request_and_seed_give_the_same_result(paper: dict) -> None:
    body = {"chain": "planar_rr", "locations": paper["locations"], "starts": 4, "seed": 11}
    a, b = solve(parse_synthesis(body)), solve(parse_synthesis(body))
    for r in (a, b):
        r.pop("elapsed_s")
        r["starts"].pop("median_time_s")
    assert a == b


def locations_on(chain, params: np.ndarray, joints: np.ndarray, branch: int = 1) -> list[dict]:
    D, valid = chain.manifold(params, branch).evaluate(joints)
    assert valid.all()
    x, y, t = pose_from_planar_quaternion(D)
    return [{"x": float(a), "y": float(b), "theta_deg": float(np.degrees(c))} for a, b, c in zip(x, y, t)]


def test_five_exact_locations_recover_the_dyad() -> None:
    rng = np.random.default_rng(3)
    true = np.array([2.0, -1.0, -3.0, 1.5, 4.0])  # u, v, a
    joints = np.column_stack([np.linspace(0.2, 2.4, 5), rng.uniform(-1, 1, 5)])
    locations = locations_on(PLANAR_RR, true, joints)
    result = solve(parse_synthesis({"chain": "planar_rr", "locations": locations, "starts": 16}))
    assert result["best"]["objective"] < 1e-12
    found = False
    for sol in result["solutions"]:
        d = sol["design"]
        found |= (np.allclose(d["fixed_pivot"], true[:2], atol=1e-5)
                  and np.allclose(d["moving_pivot"], -true[2:4], atol=1e-5)
                  and abs(d["crank_length"] - abs(true[4])) < 1e-5)
    assert found, [s["design"] for s in result["solutions"]]


def central_difference(fun, x: np.ndarray, h: float = 1e-6) -> np.ndarray:
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h * max(1.0, abs(x[i]))
        cols.append((fun(x + e) - fun(x - e)) / (2 * e[i]))
    return np.stack(cols, -1)


@pytest.mark.parametrize("chain_name", ["planar_rr", "planar_4r"])
def test_outer_gradient_matches_finite_differences(paper: dict, chain_name: str) -> None:
    task = prepare(parse_synthesis({"chain": chain_name, "locations": paper["locations"]}))
    from solver.synthesis.multistart import start_design

    for index in range(3):
        params, branch = start_design(task, index)
        f, g = Problem(task, branch).fun_grad(params)
        fd = central_difference(lambda p, branch=branch: Problem(task, branch).fun(p), params)
        assert np.isfinite(f)
        assert np.allclose(g, fd, rtol=1e-5, atol=1e-7 * np.abs(fd).max()), (g, fd)


@pytest.mark.parametrize("chain", [PLANAR_RR, PLANAR_4R])
def test_joint_and_parameter_derivatives_match_finite_differences(paper: dict, chain) -> None:
    task = prepare(parse_synthesis({"chain": chain.name, "locations": paper["locations"]}))
    from solver.synthesis.multistart import start_design

    params, branch = start_design(task, 0)
    man = chain.manifold(params, branch)
    near = nearest_points(man, task.q)
    joints = near.joints + 0.01  # off the optimum: derivatives in general position
    D, valid, D_j, D_jj = man.evaluate(joints, 2, near.branch)
    # A nearest point may lie within 0.01 rad of a dead point (start 0's pair of pool dyads
    # has two); past it the crank angle leaves the circuit.  The rest are checked.
    assert valid.sum() >= len(valid) - 2
    keep = np.flatnonzero(valid)
    joints, D, D_j, D_jj = joints[keep], D[keep], D_j[keep], D_jj[keep]
    near.branch = None if near.branch is None else near.branch[keep]
    for n in range(len(joints)):
        row_branch = None if near.branch is None else near.branch[[n]]

        def at(j, n=n, b=row_branch):
            return man.evaluate(j[None], 0, b)[0][0]

        def jac(j, n=n, b=row_branch):
            return man.evaluate(j[None], 1, b)[2][0]

        assert np.allclose(D_j[n].T, central_difference(at, joints[n]), atol=1e-7)
        assert np.allclose(D_jj[n], central_difference(jac, joints[n]).transpose(2, 0, 1), atol=1e-6)
    D_p = man.param_jacobian(joints, near.branch)
    fd = central_difference(lambda p: chain.manifold(p, branch).evaluate(joints, 0, near.branch)[0], params)
    assert np.allclose(D_p, fd.transpose(0, 2, 1), atol=1e-6)
