"""The planar slider dyads (PR, RP) against plain geometry: poses built by hand from known
sliders, brute-force nearest points, finite differences."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from scipy.optimize import minimize

from solver.algebra import planar_quaternion_from_pose
from solver.chains import CHAINS
from solver.synthesis.evaluate import evaluate
from solver.synthesis.multistart import Problem, prepare, solve
from solver.synthesis.schema import parse_evaluate, parse_synthesis
from tests.solver.chain_checks import assert_close, central_difference, check_derivatives

Array = np.ndarray


def rot(t: float) -> Array:
    return np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])


# -- known sliders, by hand ----------------------------------------------------------------------
PR = {"line_point": [1.0, 2.0], "line_direction": [np.cos(0.6), np.sin(0.6)], "moving_pivot": [0.5, -0.3]}
"""A PR dyad: its pin ``moving_pivot`` (moving frame) slides on the world line."""

RP = {"fixed_pivot": [0.4, -1.0], "line_point": [0.2, 0.9], "line_direction": [np.cos(1.1), np.sin(1.1)]}
"""An RP dyad: its moving-frame line always passes through ``fixed_pivot`` (world)."""


def pr_origin(design: dict[str, Any], slide: float, theta: float) -> Array:
    """The moving frame's origin when the pin is ``slide`` along the line and the body is at ``theta``."""
    d = np.array(design["line_direction"]) / np.linalg.norm(design["line_direction"])
    pin = np.array(design["line_point"]) + slide * d
    return pin - rot(theta) @ np.array(design["moving_pivot"])


def rp_origin(design: dict[str, Any], slide: float, theta: float) -> Array:
    """The moving frame's origin when the moving line's point ``slide`` along it sits on the pivot."""
    d = np.array(design["line_direction"]) / np.linalg.norm(design["line_direction"])
    on_line = np.array(design["line_point"]) + slide * d
    return np.array(design["fixed_pivot"]) - rot(theta) @ on_line


ORIGIN = {"planar_pr": pr_origin, "planar_rp": rp_origin}
DESIGN = {"planar_pr": PR, "planar_rp": RP}


def locations(chain: str, slides: Array, thetas: Array, noise: float = 0.0, seed: int = 0) -> list[dict[str, float]]:
    rng = np.random.default_rng(seed)
    out = []
    for s, t in zip(slides, thetas):
        o = ORIGIN[chain](DESIGN[chain], s, t) + noise * rng.normal(size=2)
        out.append({"x": float(o[0]), "y": float(o[1]),
                    "theta_deg": float(np.degrees(t) + noise * 10 * rng.normal())})
    return out


def exact_task(chain: str, n: int = 8) -> list[dict[str, float]]:
    return locations(chain, np.linspace(-2.0, 2.0, n), np.linspace(-0.8, 0.9, n))


def same_line(a: dict[str, Any], b: dict[str, Any], tol: float) -> None:
    """Two designs' lines are one line (points on each other's line, directions parallel)."""
    da, db = (np.array(d["line_direction"]) / np.linalg.norm(d["line_direction"]) for d in (a, b))
    assert abs(da[0] * db[1] - da[1] * db[0]) < tol
    gap = np.array(a["line_point"]) - np.array(b["line_point"])
    assert abs(gap[0] * db[1] - gap[1] * db[0]) < tol


@pytest.mark.parametrize("chain", ["planar_pr", "planar_rp"])
def test_an_exact_task_recovers_its_slider(chain: str) -> None:
    result = solve(parse_synthesis({"chain": chain, "locations": exact_task(chain), "starts": 12, "seed": 3}))
    best = result["best"]
    assert best["objective"] < 1e-20
    pivot = "moving_pivot" if chain == "planar_pr" else "fixed_pivot"
    np.testing.assert_allclose(best["design"][pivot], DESIGN[chain][pivot], atol=1e-10)
    same_line(best["design"], DESIGN[chain], 1e-10)
    assert best["defects"]["order"] and best["defects"]["buildable"]


@pytest.mark.parametrize("chain", ["planar_pr", "planar_rp"])
def test_a_noisy_tasks_result_is_at_least_as_good_as_its_generator(chain: str) -> None:
    locs = locations(chain, np.linspace(-1.5, 2.5, 9), np.linspace(-0.7, 0.6, 9), noise=0.05, seed=4)
    generator = evaluate(parse_evaluate({"chain": chain, "locations": locs, "design": DESIGN[chain]}))["objective"]
    assert generator > 1e-5
    result = solve(parse_synthesis({"chain": chain, "locations": locs, "starts": 12, "seed": 1}))
    assert result["best"]["objective"] <= generator * (1 + 1e-9)


# -- the nearest points ---------------------------------------------------------------------------
def brute_nearest(chain: str, design: dict[str, Any], q: Array) -> Array:
    """Squared distances (N,) of ``q`` (N, 4) to the dyad's poses built by hand: a grid of slide
    and angle, its best cells polished by Nelder-Mead, the sign of ``q`` free."""
    slides = np.linspace(-12.0, 12.0, 241)
    thetas = np.linspace(0.0, 2 * np.pi, 360, endpoint=False)
    S, T = np.meshgrid(slides, thetas, indexing="ij")

    def image(x: Array) -> Array:
        s, t = np.atleast_1d(x[0]), np.atleast_1d(x[1])
        o = np.array([ORIGIN[chain](design, a, b) for a, b in zip(s, t)])
        return planar_quaternion_from_pose(o[:, 0], o[:, 1], t)

    grid = image(np.stack([S.ravel(), T.ravel()]))
    out = []
    for qi in q:
        sq = np.minimum(((grid - qi) ** 2).sum(1), ((grid + qi) ** 2).sum(1))
        best = np.inf
        for cell in np.argsort(sq)[:6]:
            def f(x: Array, qi: Array = qi) -> float:
                D = image(x)[0]
                return float(min(((D - qi) ** 2).sum(), ((D + qi) ** 2).sum()))

            res = minimize(f, [S.ravel()[cell], T.ravel()[cell]], method="Nelder-Mead",
                           options={"xatol": 1e-12, "fatol": 1e-16, "maxiter": 4000})
            best = min(best, res.fun)
        out.append(best)
    return np.array(out)


def random_slider(chain: str, rng: np.random.Generator) -> dict[str, Any]:
    a = rng.uniform(0, 2 * np.pi)
    pivot = "moving_pivot" if chain == "planar_pr" else "fixed_pivot"
    return {"line_point": rng.normal(size=2).tolist(), "line_direction": [np.cos(a), np.sin(a)],
            pivot: rng.normal(size=2).tolist()}


def manifold_of(chain: str, design: dict[str, Any]) -> Any:
    fam = CHAINS[chain].family
    params, _ = fam.params_from_design(fam.design_model(False).model_validate(design), False, 1.0)
    return CHAINS[chain].manifold(params)


@pytest.mark.parametrize("chain", ["planar_pr", "planar_rp"])
def test_the_closed_form_is_never_worse_than_brute_force(chain: str) -> None:
    rng = np.random.default_rng(7)
    for _ in range(3):
        design = random_slider(chain, rng)
        q = planar_quaternion_from_pose(*rng.normal(size=(2, 5)) * 2, rng.uniform(-np.pi, np.pi, 5))
        near = CHAINS[chain].exact(manifold_of(chain, design), q)
        brute = brute_nearest(chain, design, q)
        assert np.all(near.sqdist <= brute + 1e-12), (near.sqdist, brute)
        # where Nelder-Mead converged to the global minimum, the two agree
        assert np.all(near.sqdist >= brute - 1e-6 * (1 + brute))


@pytest.mark.parametrize("chain", ["planar_pr", "planar_rp"])
def test_the_nearest_point_is_the_pose_built_by_hand(chain: str) -> None:
    """On an exact task each nearest point is at distance 0, and its joints rebuild the pose."""
    locs = exact_task(chain, 6)
    man = manifold_of(chain, DESIGN[chain])
    q = planar_quaternion_from_pose(*np.array([[loc["x"], loc["y"], np.radians(loc["theta_deg"])]
                                               for loc in locs]).T)
    near = CHAINS[chain].exact(man, q)
    assert near.sqdist.max() < 1e-24
    np.testing.assert_allclose(near.D * near.sign[:, None], q, atol=1e-12)


@pytest.mark.parametrize("chain", ["planar_pr", "planar_rp"])
def test_derivatives_match_central_differences(chain: str) -> None:
    rng = np.random.default_rng(2)
    params = rng.normal(size=4)
    check_derivatives(CHAINS[chain], params, rng.normal(size=(4, 2)))


@pytest.mark.parametrize("chain", ["planar_pr", "planar_rp"])
def test_the_outer_gradient_matches_central_differences(chain: str) -> None:
    locs = locations(chain, np.linspace(-1.0, 2.0, 7), np.linspace(-0.5, 0.8, 7), noise=0.1, seed=9)
    task = prepare(parse_synthesis({"chain": chain, "locations": locs, "starts": 1}))
    problem = Problem(task)
    rng = np.random.default_rng(3)
    for _ in range(3):
        p = CHAINS[chain].family.sample_dyad(rng, task.q)
        _, g = problem.fun_grad(p)
        num = central_difference(lambda x: np.array(problem.fun(x)), p, 1e-6)
        assert_close(g, num, 1e-5, f"{chain} outer gradient")


@pytest.mark.parametrize("chain", ["planar_pr", "planar_rp"])
def test_starts_are_scaled_to_the_task(chain: str) -> None:
    """A start's pivot and line lie within a few spreads of a task far from the origin."""
    locs = exact_task(chain)
    for loc in locs:
        loc["x"] = loc["x"] * 100 + 5000.0
        loc["y"] = loc["y"] * 100 - 3000.0
    task = prepare(parse_synthesis({"chain": chain, "locations": locs, "starts": 1}))
    fam = CHAINS[chain].family
    rng = np.random.default_rng(0)
    centre = fam.origins(task.q).mean(0)
    for _ in range(10):
        design = fam.design(fam.sample_dyad(rng, task.q), False, 1, task.length)
        d = np.array(design["line_direction"])
        assert np.isclose(np.linalg.norm(d), 1.0)
        if chain == "planar_rp":
            assert np.linalg.norm(np.array(design["fixed_pivot"]) - centre) < 10 * task.spread
        else:  # the world line passes near the task
            gap = np.array(design["line_point"]) - centre
            assert abs(gap[0] * d[1] - gap[1] * d[0]) < 10 * task.spread


@pytest.mark.parametrize("chain", ["planar_pr", "planar_rp"])
def test_a_design_reads_back_to_itself(chain: str) -> None:
    fam = CHAINS[chain].family
    params, _ = fam.params_from_design(fam.design_model(False).model_validate(DESIGN[chain]), False, 2.0)
    design = fam.design(params, False, 1, 2.0)
    same_line(design, DESIGN[chain], 1e-12)
    again, _ = fam.params_from_design(fam.design_model(False).model_validate(design), False, 2.0)
    np.testing.assert_allclose(again, params, atol=1e-14)


@pytest.mark.parametrize("chain", ["planar_pr", "planar_rp"])
def test_a_zero_line_direction_is_refused_by_name(chain: str) -> None:
    design = dict(DESIGN[chain], line_direction=[0.0, 0.0])
    with pytest.raises(ValueError, match="line_direction"):
        parse_evaluate({"chain": chain, "locations": exact_task(chain), "design": design})


def test_a_pr_dyad_orders_its_locations_along_the_slide() -> None:
    locs = exact_task("planar_pr")
    swapped = [locs[i] for i in (0, 2, 1, 3, 4, 5, 6, 7)]
    result = solve(parse_synthesis({"chain": "planar_pr", "locations": swapped, "starts": 4, "seed": 0}))
    defects = result["best"]["defects"]
    assert result["best"]["objective"] < 1e-20
    assert not defects["order"] and defects["order_reached"] == [1, 3, 2, 4, 5, 6, 7, 8]
    assert defects["task_travel_deg"] is None
    assert defects["task_travel"] == pytest.approx(4.0, rel=1e-9)  # the slide from -2 to 2
    in_order = solve(parse_synthesis({"chain": "planar_pr", "locations": locs, "starts": 4, "seed": 0}))
    assert in_order["best"]["defects"]["order"]
    np.testing.assert_allclose(np.abs(in_order["best"]["defects"]["input_travel"]), 4.0 / 7, rtol=1e-9)


def test_bounds_hold_the_line_in_its_cone_and_through_its_region() -> None:
    """The exact task's line runs at 34 deg; bounded to within 10 deg of the x axis and
    through the disc of radius 0.5 about the origin, the fit keeps both (a worse fit)."""
    bounds = {"line_direction": {"direction": [1.0, 0.0], "half_angle_deg": 10.0},
              "line_point": {"circle": {"centre": [0.0, 0.0], "radius": 0.5}}}
    result = solve(parse_synthesis({"chain": "planar_pr", "locations": exact_task("planar_pr"), "starts": 6,
                                    "seed": 0, "options": {"bounds": bounds}}))
    best = result["best"]
    assert best["bounds"] == {"within": True, "violated": []}
    d = np.array(best["design"]["line_direction"])
    assert abs(d[0]) >= np.cos(np.radians(10.0)) - 1e-6
    p = np.array(best["design"]["line_point"])
    assert abs(p[0] * d[1] - p[1] * d[0]) <= 0.5 + 1e-6  # the origin's distance to the line
    assert best["objective"] > 1e-6


def test_an_rp_dyads_bounds_are_its_pivot_and_its_moving_line() -> None:
    locs = exact_task("planar_rp")
    body = {"chain": "planar_rp", "locations": locs, "starts": 4, "seed": 0,
            "options": {"bounds": {"fixed_pivot": {"box": [[1.0, 0.0], [2.0, 1.0]]}}}}
    best = solve(parse_synthesis(body))["best"]
    assert best["bounds"]["within"]
    u = np.array(best["design"]["fixed_pivot"])
    assert np.all(u >= [1.0 - 1e-6, -1e-6]) and np.all(u <= [2.0 + 1e-6, 1.0 + 1e-6])
    with pytest.raises(ValueError, match="moving_pivot"):
        parse_synthesis(body | {"options": {"bounds": {"moving_pivot": {"box": [[0, 0], [1, 1]]}}}})


@pytest.mark.parametrize("chain", ["planar_pr", "planar_rp"])
@pytest.mark.parametrize("n", [4, 5, 8])
def test_the_best_seed_of_an_exact_task_is_its_slider(chain: str, n: int) -> None:
    """Four locations fix a slider (Burmester's slider point); five and more are fitted, and
    an exact task's fit is exact."""
    fam = CHAINS[chain].family
    locs = exact_task(chain, n)
    q = planar_quaternion_from_pose(*np.array([[loc["x"], loc["y"], np.radians(loc["theta_deg"])]
                                               for loc in locs]).T)
    seeds = fam.seed_dyads("exact" if n == 5 else "algebraic", q, list(range(n)))
    design = fam.design(seeds[0], False, 1, 1.0)
    same_line(design, DESIGN[chain], 1e-9)
    pivot = "moving_pivot" if chain == "planar_pr" else "fixed_pivot"
    np.testing.assert_allclose(design[pivot], DESIGN[chain][pivot], atol=1e-9)
    assert CHAINS[chain].exact(CHAINS[chain].manifold(seeds[0]), q).sqdist.max() < 1e-20


@pytest.mark.parametrize("chain", ["planar_pr", "planar_rp"])
def test_seeded_starts_come_first(chain: str) -> None:
    locs = locations(chain, np.linspace(-1.5, 2.5, 9), np.linspace(-0.7, 0.6, 9), noise=0.05, seed=4)
    result = solve(parse_synthesis({"chain": chain, "locations": locs, "starts": 8, "seed": 0,
                                    "options": {"starts_from": ["algebraic", "exact", "random"]}}))
    seeded = result["seeds"]["seeded_starts"]
    assert seeded["algebraic"] == [0, 1] and seeded["exact"][0] == 2
    assert result["starts"]["reached_best"] >= 4


@pytest.mark.parametrize("chain", ["planar_pr", "planar_rp"])
def test_the_dyads_picture_and_motion_keep_the_pin_on_its_line(chain: str) -> None:
    from solver.plot import design_picture
    from solver.synthesis.motion import motion

    body = {"chain": chain, "locations": exact_task(chain), "design": DESIGN[chain]}
    svg = design_picture(parse_evaluate(body), "svg").decode()
    assert 'id="slide-line"' in svg and 'id="slide-block"' in svg
    out = motion(parse_evaluate(body), samples=40)
    for s in out["samples"]:
        d = np.array(DESIGN[chain]["line_direction"])
        on_line = np.array(s["points"]["slider" if chain == "planar_pr" else "fixed_pivot"])
        point = np.array(s["points"]["line_point"])  # the line's point, where it is at this sample
        if chain == "planar_rp":  # the moving line turns with the body
            t = np.radians(s["pose"]["theta_deg"])
            d = rot(t) @ np.array(DESIGN[chain]["line_direction"])
        gap = on_line - point
        assert abs(gap[0] * d[1] - gap[1] * d[0]) < 1e-9
    if chain == "planar_rp":  # the pivot stays put
        assert np.ptp([s["points"]["fixed_pivot"] for s in out["samples"]], axis=0).max() < 1e-12
