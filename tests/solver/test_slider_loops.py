"""The slider four-bars (planar_rrrp, planar_rrpr) against plain geometry: locations built by
hand from known linkages (a circle cut with a line), defects checked by stepping the crank."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from solver.chains import CHAINS
from solver.synthesis.evaluate import evaluate
from solver.synthesis.multistart import Problem, prepare, solve
from solver.synthesis.schema import parse_evaluate, parse_synthesis
from tests.solver.chain_checks import assert_close, central_difference, check_derivatives

Array = np.ndarray


def rot(t: float) -> Array:
    return np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])


def angle(v: Array) -> float:
    return float(np.arctan2(v[1], v[0]))


SLIDER_CRANK = {"O": [0.0, 0.0], "A": [0.3, 0.2], "a": 1.0, "line_point": [0.0, 0.4],
                "line_direction": [1.0, 0.0], "B": [2.8, -0.1]}
"""Crank 1 about the origin, the slider's line ``y = 0.4``, coupler |AB| = 2.518 (turns fully)."""

INVERTED = {"O": [0.0, 0.0], "A": [0.2, -0.1], "a": 1.0, "C": [2.5, 0.3],
            "line_point": (0.5 * np.array([-np.sin(0.3), np.cos(0.3)])).tolist(),
            "line_direction": [np.cos(0.3), np.sin(0.3)]}
"""Crank 1 about the origin, the coupler's line (moving frame) through ``C``."""


def crank_pin(d: dict[str, Any], theta: float) -> Array:
    return np.array(d["O"]) + d["a"] * np.array([np.cos(theta), np.sin(theta)])


def slider_crank_pose(d: dict[str, Any], theta: float, side: float) -> tuple[Array, float] | None:
    """The coupler's pose at crank angle ``theta``: the pin ``B`` where the circle about ``A``
    of radius |AB| cuts the line (``side``: which of the two cuts); None where it misses."""
    A_w = crank_pin(d, theta)
    A, B = np.array(d["A"]), np.array(d["B"])
    u = np.array(d["line_direction"]) / np.linalg.norm(d["line_direction"])
    w = np.array(d["line_point"]) - A_w
    b, c = w @ u, w @ w - (A - B) @ (A - B)
    if b * b - c < 0:
        return None
    B_w = np.array(d["line_point"]) + (-b + side * np.sqrt(b * b - c)) * u
    psi = angle(B_w - A_w) - angle(B - A)
    return A_w - rot(psi) @ A, psi


def inverted_pose(d: dict[str, Any], theta: float, side: float) -> tuple[Array, float] | None:
    """The coupler's pose at crank angle ``theta``: its line's world normal ``N`` makes
    ``N . (C - A_w) = l - n . A`` (the line passes through ``C``); None where it cannot."""
    A_w = crank_pin(d, theta)
    A = np.array(d["A"])
    u = np.array(d["line_direction"]) / np.linalg.norm(d["line_direction"])
    n = np.array([-u[1], u[0]])
    h = n @ np.array(d["line_point"]) - n @ A
    w = np.array(d["C"]) - A_w
    rho = np.linalg.norm(w)
    if abs(h) > rho:
        return None
    psi = angle(w) + side * np.arccos(h / rho) - angle(n)
    return A_w - rot(psi) @ A, psi


POSE = {"planar_rrrp": slider_crank_pose, "planar_rrpr": inverted_pose}
DESIGN = {"planar_rrrp": SLIDER_CRANK, "planar_rrpr": INVERTED}


def locations(chain: str, thetas_deg: Array, side: float = 1.0, design: dict[str, Any] | None = None,
              noise: float = 0.0, seed: int = 0) -> list[dict[str, float]]:
    rng = np.random.default_rng(seed)
    out = []
    for t in np.radians(thetas_deg):
        pose = POSE[chain](design or DESIGN[chain], t, side)
        assert pose is not None
        o, psi = pose
        o = o + noise * rng.normal(size=2)
        out.append({"x": float(o[0]), "y": float(o[1]),
                    "theta_deg": float(np.degrees(psi) + 10 * noise * rng.normal())})
    return out


def best_branch(chain: str, locs: list[dict[str, float]], design: dict[str, Any]) -> dict[str, Any]:
    """``evaluate`` of ``design`` on the branch that fits: the hand-built poses name no branch."""
    out = [evaluate(parse_evaluate({"chain": chain, "locations": locs, "design": design | {"branch": b}}))
           for b in (1, -1)]
    return min(out, key=lambda r: r["objective"])


@pytest.mark.parametrize("chain", ["planar_rrrp", "planar_rrpr"])
def test_the_hand_built_linkage_passes_its_locations(chain: str) -> None:
    locs = locations(chain, np.linspace(0, 320, 8))
    assert best_branch(chain, locs, DESIGN[chain])["objective"] < 1e-24


@pytest.mark.parametrize("chain", ["planar_rrrp", "planar_rrpr"])
def test_an_exact_task_recovers_its_linkage(chain: str) -> None:
    locs = locations(chain, np.linspace(10, 300, 8))
    best = solve(parse_synthesis({"chain": chain, "locations": locs, "starts": 6, "seed": 0}))["best"]
    assert best["objective"] < 1e-20
    d, want = best["design"], DESIGN[chain]
    for key in ("O", "A", "B", "C"):
        if key in want:
            np.testing.assert_allclose(d[key], want[key], atol=1e-9)
    assert abs(d["a"]) == pytest.approx(want["a"], abs=1e-9)
    u, v = (np.array(x["line_direction"]) / np.linalg.norm(x["line_direction"]) for x in (d, want))
    gap = np.array(d["line_point"]) - np.array(want["line_point"])
    assert abs(u[0] * v[1] - u[1] * v[0]) < 1e-9 and abs(gap[0] * v[1] - gap[1] * v[0]) < 1e-9
    assert best["defects"]["buildable"]


@pytest.mark.parametrize("chain", ["planar_rrrp", "planar_rrpr"])
def test_a_noisy_tasks_result_is_at_least_as_good_as_its_generator(chain: str) -> None:
    locs = locations(chain, np.linspace(0, 250, 9), noise=0.03, seed=2)
    generator = best_branch(chain, locs, DESIGN[chain])["objective"]
    assert generator > 1e-5
    result = solve(parse_synthesis({"chain": chain, "locations": locs, "starts": 6, "seed": 1}))
    assert result["best"]["objective"] <= generator * (1 + 1e-9)


@pytest.mark.parametrize("chain", ["planar_rrrp", "planar_rrpr"])
def test_derivatives_match_central_differences(chain: str) -> None:
    fam = CHAINS[chain].family
    params, branch = fam.params_from_design(fam.design_model(True).model_validate(DESIGN[chain] | {"branch": 1}),
                                            True, 1.0)
    check_derivatives(CHAINS[chain], params, np.radians([[10.0], [100.0], [200.0], [300.0]]), branch)


@pytest.mark.parametrize("chain", ["planar_rrrp", "planar_rrpr"])
def test_the_outer_gradient_matches_central_differences(chain: str) -> None:
    locs = locations(chain, np.linspace(0, 250, 7), noise=0.05, seed=3)
    task = prepare(parse_synthesis({"chain": chain, "locations": locs, "starts": 1}))
    fam = CHAINS[chain].family
    p, _ = fam.params_from_design(fam.design_model(True).model_validate(DESIGN[chain] | {"branch": 1}), True, 1.0)
    for branch in (1, -1):
        problem = Problem(task, branch)
        _, g = problem.fun_grad(p)
        num = central_difference(lambda x, problem=problem: np.array(problem.fun(x)), p, 1e-6)
        assert_close(g, num, 1e-5, f"{chain} outer gradient")


# -- defects, by stepping the crank ---------------------------------------------------------------
STEP_DEG = 0.01


def stepped(chain: str, design: dict[str, Any]) -> tuple[Array, Array]:
    """Crank angles (degrees) in STEP_DEG steps, and where the linkage assembles there."""
    thetas = np.arange(0.0, 360.0, STEP_DEG)
    return thetas, np.array([POSE[chain](design, np.radians(t), 1.0) is not None for t in thetas])


def test_a_slider_crank_that_cannot_turn_rocks_between_its_branch_points() -> None:
    """Coupler 1.2, offset 0.4, crank 1: the pin's circle misses the line where
    ``sin(theta) < -0.8``; the crank rocks between the two places where it touches it (the
    coupler square to the slide), which stepping the crank finds."""
    design = SLIDER_CRANK | {"A": [0.0, 0.0], "B": [1.2, 0.0]}
    thetas, assembles = stepped("planar_rrrp", design)
    edges = thetas[np.flatnonzero(np.diff(assembles.astype(int)))]  # the last assembled step before a gap, ...
    assert len(edges) == 2
    locs = locations("planar_rrrp", np.array([-40.0, 0.0, 60.0, 120.0, 180.0, 215.0]), design=design)
    report = best_branch("planar_rrrp", locs, design)
    mobility = report["defects"]["mobility"]
    assert mobility["input"] == "rocker"
    lo, hi = mobility["range_deg"]
    # the arc runs from the gap's upper end round to its lower end
    np.testing.assert_allclose(sorted([lo % 360, hi % 360]), edges + np.array([0.0, STEP_DEG]), atol=2 * STEP_DEG)
    np.testing.assert_allclose([lo % 360, hi % 360], np.degrees([np.arcsin(-0.8) + 2 * np.pi, np.pi - np.arcsin(-0.8)]),
                               atol=1e-6)
    # one branch of the pin holds the task: it passes no branch point between its locations
    assert report["defects"]["branch"] and report["defects"]["circuit"]


def test_a_slider_cranks_transmission_angle_and_stroke_are_the_stepped_ones() -> None:
    locs = locations("planar_rrrp", np.linspace(10, 300, 8))
    report = best_branch("planar_rrrp", locs, SLIDER_CRANK)["defects"]
    assert report["mobility"]["input"] == "crank" and report["order"]
    thetas = np.radians(np.arange(10.0, 300.0 + STEP_DEG / 2, STEP_DEG))
    mu, slide = [], []
    for t in thetas:
        pose = slider_crank_pose(SLIDER_CRANK, t, 1.0)
        assert pose is not None
        o, psi = pose
        A_w, B_w = o + rot(psi) @ np.array(SLIDER_CRANK["A"]), o + rot(psi) @ np.array(SLIDER_CRANK["B"])
        link = (B_w - A_w) / np.linalg.norm(B_w - A_w)
        mu.append(np.degrees(np.arccos(link @ np.array([0.0, 1.0]))))  # against the line's normal
        slide.append(B_w[0])
    want_mu = sorted([min(mu), max(mu)])
    got = report["transmission_angle_deg"]
    # the line's normal may be taken either way round: mu or 180 - mu
    assert ([got["min"], got["max"]] == pytest.approx(want_mu, abs=0.05)
            or [180 - got["max"], 180 - got["min"]] == pytest.approx(want_mu, abs=0.05))
    assert report["stroke"] == pytest.approx(np.ptp(slide), abs=1e-3)
    assert report["task_travel_deg"] == pytest.approx(290.0, abs=1e-6)


def test_an_inverted_slider_cranks_stroke_is_the_stepped_one() -> None:
    locs = locations("planar_rrpr", np.linspace(0, 320, 8))
    report = best_branch("planar_rrpr", locs, INVERTED)["defects"]
    assert report["mobility"]["input"] == "crank" and report["buildable"]
    u = np.array(INVERTED["line_direction"])
    slide = []
    for t in np.radians(np.arange(0.0, 320.0 + STEP_DEG / 2, STEP_DEG)):
        pose = inverted_pose(INVERTED, t, 1.0)
        assert pose is not None
        o, psi = pose
        slide.append((rot(psi).T @ (np.array(INVERTED["C"]) - o)) @ u)  # C's place along the moving line
    assert report["stroke"] == pytest.approx(np.ptp(slide), abs=1e-3)


def test_locations_out_of_order_along_the_crank_are_reported() -> None:
    locs = locations("planar_rrrp", np.array([10.0, 120.0, 60.0, 200.0, 280.0]))
    report = best_branch("planar_rrrp", locs, SLIDER_CRANK)["defects"]
    assert not report["order"] and report["order_reached"] == [1, 3, 2, 4, 5]


def test_a_slider_cranks_bounds_cover_its_crank_and_its_line() -> None:
    locs = locations("planar_rrrp", np.linspace(10, 300, 8))
    bounds = {"line_direction": {"direction": [0.0, 1.0], "half_angle_deg": 80.0},
              "fixed_pivot": {"box": [[-1.0, -1.0], [1.0, 1.0]]}}
    best = solve(parse_synthesis({"chain": "planar_rrrp", "locations": locs, "starts": 4, "seed": 0,
                                  "options": {"bounds": bounds}}))["best"]
    assert best["bounds"] == {"within": True, "violated": []}
    d = np.array(best["design"]["line_direction"])
    assert abs(d[1]) >= np.cos(np.radians(80.0)) - 1e-6  # not the generator's x axis
    assert np.all(np.abs(best["design"]["O"]) <= 1.0 + 1e-6)


@pytest.mark.parametrize("chain", ["planar_rrrp", "planar_rrpr"])
def test_seeds_pair_the_cranks_with_the_sliders_of_one_group(chain: str) -> None:
    """On an exact task the five-location seeds hold the linkage itself: the RR dyads through
    five of its locations include its crank, and the slider fit its slider."""
    locs = locations(chain, np.linspace(10, 300, 8))
    result = solve(parse_synthesis({"chain": chain, "locations": locs, "starts": 3, "seed": 0,
                                    "options": {"starts_from": ["exact"]}}))
    assert result["seeds"]["seeded_starts"]["exact"] == [0, 1, 2]
    best = result["best"]
    assert best["objective"] < 1e-20 and 0 in best["starts"]


# -- the all-types request ----------------------------------------------------------------------
def test_the_all_types_request_finds_a_slider_crank_at_least_as_good_as_its_generator() -> None:
    locs = locations("planar_rrrp", np.linspace(10, 300, 8), noise=0.02, seed=1)
    generator = best_branch("planar_rrrp", locs, SLIDER_CRANK)["objective"]
    result = solve(parse_synthesis({"chain": "planar_four_bar", "locations": locs, "starts": 12, "seed": 0}))
    assert result["chain"] == "planar_four_bar"
    sliders = [s for s in result["solutions"] if s["chain"] == "planar_rrrp"]
    assert sliders and sliders[0]["objective"] <= generator * (1 + 1e-9)
    # ranked across types, each solution a whole report of its own chain
    objectives = [s["objective"] for s in result["solutions"]]
    assert objectives == sorted(objectives) and [s["rank"] for s in result["solutions"]] == list(
        range(1, len(objectives) + 1))
    assert {s["chain"] for s in result["solutions"]} <= {"planar_4r", "planar_rrrp", "planar_rrpr", "planar_prrp"}
    starts = sorted(i for s in result["solutions"] for i in s["starts"])
    assert len(set(starts)) == len(starts) and set(starts) <= set(range(12))
    for sol in result["solutions"][:5]:
        assert {"defects", "degeneracy", "degenerate", "bounds"} <= set(sol)
        again = evaluate(parse_evaluate({"chain": sol["chain"], "locations": locs, "design": sol["design"],
                                         "options": result["options"]}))["objective"]
        assert again == pytest.approx(sol["objective"], rel=1e-9)
    assert result["starts"]["total"] == 12 and len(result["traces"]) == 12


def test_the_all_types_request_is_the_members_requests_run_side_by_side() -> None:
    """Start i of the group is start i // 4 of member i % 4, with that member's own request."""
    locs = locations("planar_rrrp", np.linspace(10, 300, 8), noise=0.02, seed=1)
    group = solve(parse_synthesis({"chain": "planar_four_bar", "locations": locs, "starts": 8, "seed": 2}))
    for k, chain in enumerate(["planar_4r", "planar_rrrp", "planar_rrpr", "planar_prrp"]):
        alone = solve(parse_synthesis({"chain": chain, "locations": locs, "starts": 2, "seed": 2}))
        mine = [s for s in group["solutions"] if s["chain"] == chain]
        assert [s["objective"] for s in mine] == [s["objective"] for s in alone["solutions"]]
        assert [s["starts"] for s in mine] == [[4 * j + k for j in s["starts"]] for s in alone["solutions"]]


def test_the_all_types_request_takes_the_bounds_every_member_has_and_no_guesses() -> None:
    locs = locations("planar_rrrp", np.linspace(10, 300, 8))
    body = {"chain": "planar_four_bar", "locations": locs, "starts": 3}
    parse_synthesis(body | {"options": {"bounds": {"fixed_pivot": {"box": [[-1, -1], [1, 1]]}}}})
    with pytest.raises(ValueError, match="line_direction"):
        parse_synthesis(body | {"options": {"bounds": {"line_direction": {"direction": [1, 0],
                                                                          "half_angle_deg": 5}}}})
    with pytest.raises(ValueError, match="initial_guesses"):
        parse_synthesis(body | {"initial_guesses": [SLIDER_CRANK | {"branch": 1}]})


# -- everywhere a chain appears ------------------------------------------------------------------
def evaluate_body(chain: str) -> dict[str, Any]:
    locs = locations(chain, np.linspace(10, 300, 8))
    return {"chain": chain, "locations": locs, "design": DESIGN[chain] | {"branch": best_branch(
        chain, locs, DESIGN[chain])["design"]["branch"]}}


def test_the_slider_crank_moves_as_one_along_its_circuit() -> None:
    """/motion's samples: |OA| and |AB| stay the crank's and the coupler's, and the pin stays
    on the slider's line (plain geometry of the sampled points)."""
    from solver.synthesis.motion import motion

    out = motion(parse_evaluate(evaluate_body("planar_rrrp")), samples=90)
    assert out["circuit"] == "full-rotation" and len(out["samples"]) >= 90
    O, A, B = (np.array([s["points"][n] for s in out["samples"]]) for n in ("O", "A", "B"))
    np.testing.assert_allclose(np.linalg.norm(A - O, axis=1), 1.0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(B - A, axis=1), np.hypot(2.5, 0.3), atol=1e-9)
    np.testing.assert_allclose(B[:, 1], 0.4, atol=1e-9)  # the line y = 0.4
    assert [list(x) for x in out["links"]] == [["O", "A"], ["A", "B"], ["B", "line_point"]]


@pytest.mark.parametrize("chain", ["planar_rrrp", "planar_rrpr"])
def test_the_picture_draws_the_slide_as_a_line_with_its_block(chain: str) -> None:
    from solver.plot import design_picture

    svg = design_picture(parse_evaluate(evaluate_body(chain)), "svg").decode()
    assert 'id="slide-line"' in svg and 'id="slide-block"' in svg and 'id="pivot-A"' in svg


def test_the_catalogue_lists_the_slider_chains_and_the_group() -> None:
    from solver.chains import catalog

    out = catalog()
    entries = {c["name"]: c for c in out["chains"]}
    assert set(entries["planar_pr"]["design_fields"]) == {"line_point", "line_direction", "moving_pivot"}
    assert entries["planar_pr"]["joints"] == ["slide", "phi_deg"]
    assert entries["planar_rp"]["joints"] == ["theta_deg", "slide"]
    assert entries["planar_rrrp"]["kind"] == "closed" and entries["planar_rrrp"]["design_parameters"] == 9
    assert set(entries["planar_rrpr"]["design_fields"]) >= {"O", "A", "a", "C", "line_point", "line_direction"}
    (group,) = out["groups"]
    assert group["name"] == "planar_four_bar"
    assert group["chains"] == ["planar_4r", "planar_rrrp", "planar_rrpr", "planar_prrp"]
    assert group["bounds"] == ["fixed_pivot", "moving_pivot", "link_length", "min_transmission_angle_deg"]


# -- driven from the slider dyad ----------------------------------------------------------------
ROCKING = SLIDER_CRANK | {"A": [0.0, 0.0], "B": [1.2, 0.0]}
"""Coupler 1.2, offset 0.4, crank 1: the crank rocks; the slide runs between the places where
``O``, ``A`` and ``B`` are in line, ``|OB| = 2.2``."""


def design_manifold(chain: str, design: dict[str, Any], branch: int) -> Any:
    fam = CHAINS[chain].family
    params, b = fam.params_from_design(fam.design_model(True).model_validate(design | {"branch": branch}),
                                       True, 1.0)
    return CHAINS[chain].manifold(params, b)


def test_a_slider_driven_slider_cranks_dead_points_are_where_crank_and_coupler_are_in_line() -> None:
    """Step the slide ``x`` (the pin at ``(x, 0.4)``) by hand: the crank's pin is where the
    circles of radius 1 about ``O`` and 1.2 about ``B`` cut, which they do while
    ``0.2 <= |OB| <= 2.2``; the slide turns back at the ends of that range, where the circles
    touch (``O``, ``A``, ``B`` in line).  The simulation's dead points of the ``slider``
    input are there."""
    from solver.synthesis.defects import input_dead_points

    xs = np.arange(-3.0, 3.0, 1e-4)
    ob = np.hypot(xs, 0.4)
    closes = (ob <= 2.2) & (ob >= 0.2)
    ends = xs[closes][[0, -1]]
    man = design_manifold("planar_rrrp", ROCKING, 1)
    (loop,) = CHAINS["planar_rrrp"].loops(man)
    dead, values, _, _ = input_dead_points(man, loop, "slider", 1.0)
    np.testing.assert_allclose(np.sort(values), ends, atol=2e-4)
    theta, branch = loop.place(dead)
    chain = CHAINS["planar_rrrp"]
    A, B, _, _, _, valid = chain.slide_state(man, theta[:, None], branch)
    assert valid.all()
    cross = A[:, 0] * B[:, 1] - A[:, 1] * B[:, 0]  # O at the origin
    np.testing.assert_allclose(cross, 0.0, atol=1e-5)


def inverted_dead_points(driving: str) -> tuple[Array, Array, Array, Array]:
    """The inverted slider-crank's dead points of input ``driving``, simulated: there ``O``
    (world), ``A`` and ``C`` (world, (P, 2)) and the line's normal (P, 2)."""
    from solver.synthesis.defects import input_dead_points

    chain = CHAINS["planar_rrpr"]
    man = design_manifold("planar_rrpr", INVERTED, 1)
    loop = chain.loops(man)[0]
    dead, _, _, _ = input_dead_points(man, loop, driving, 1.0)
    assert dead.size == 2
    theta, branch = loop.place(dead)
    A, C, n, _, _, valid = chain.slide_state(man, theta[:, None], branch)
    assert valid.all()
    return man.params[0:2], A, C, n


def test_an_inverted_slider_cranks_guide_stops_where_the_crank_is_square_to_it() -> None:
    """Driving the coupler's line by its turn about ``C``: the turn stops where the coupler
    translates, so that ``A`` moves along the line, the crank square to it."""
    O, A, _, n = inverted_dead_points("C")
    along = np.array([n[:, 1], -n[:, 0]]).T  # the line's direction
    np.testing.assert_allclose(np.einsum("ni,ni->n", A - O, along), 0.0, atol=1e-5)


def test_an_inverted_slider_cranks_slide_stops_where_crank_and_pivot_are_in_line() -> None:
    """Driving the slide of the coupler's line through ``C``: the slide stops where the
    coupler turns about ``C``, so that ``A`` moves square to ``CA`` and to ``OA``: ``O``,
    ``A`` and ``C`` in line."""
    O, A, C, _ = inverted_dead_points("slider")
    oa, oc = A - O, C - O
    np.testing.assert_allclose(oa[:, 0] * oc[:, 1] - oa[:, 1] * oc[:, 0], 0.0, atol=1e-5)


def test_a_task_past_the_cranks_dead_point_is_built_driven_at_the_slider() -> None:
    """Eight exact locations on one stroke of the slide (decreasing), on both sides of the
    crank's dead point (the coupler square to the slide at ``theta = -53.13`` deg): driven
    at the crank it passes that dead point, driven at the slider it does not."""
    locs = (locations("planar_rrrp", np.array([0.0, -20.0, -40.0, -50.0]), 1.0, ROCKING)
            + locations("planar_rrrp", np.array([-50.0, -35.0, -15.0, 0.0]), -1.0, ROCKING))
    best = solve(parse_synthesis({"chain": "planar_rrrp", "locations": locs, "starts": 6, "seed": 0}))["best"]
    assert best["objective"] < 1e-20
    drivings = {d["driving"]: d for d in best["drivings"]}
    assert set(drivings) == {"O", "slider"}
    crank, slider = drivings["O"]["defects"], drivings["slider"]["defects"]
    assert not crank["branch"] and not drivings["O"]["buildable"]
    assert crank["dead_points_passed_deg"] == pytest.approx([np.degrees(np.arcsin(-0.8)) + 360], abs=0.01)
    assert best["driving"] == "slider" and best["defects"]["buildable"] and best["why_not_buildable"] == []
    assert slider["mobility"]["input"] == "slider" and slider["order"] and slider["branch"]
    # The slide runs along the fitted line's direction, from the pin's place at location 1 to
    # that at location 8: at theta = 0, A = (1, 0) and the circle of radius 1.2 about it cuts
    # the line y = 0.4 at x = 1 +- sqrt(1.2^2 - 0.4^2).
    along = np.sign(best["design"]["line_direction"][0])
    end = np.sqrt(2.2**2 - 0.16)
    pin1, pin8 = 1 + np.sqrt(1.2**2 - 0.16), 1 - np.sqrt(1.2**2 - 0.16)
    assert slider["mobility"]["range"] == pytest.approx(sorted(along * (np.array([-end, end]) - pin1)), abs=1e-3)
    assert slider["direction"] == -along and np.all(np.array(slider["input_travel"]) > 0)
    assert sum(slider["input_travel"]) == pytest.approx(pin1 - pin8, abs=1e-9)
    assert slider["task_travel"] == pytest.approx(pin1 - pin8, abs=1e-9)


def test_a_slider_driving_that_passes_its_dead_point_says_so() -> None:
    """The rocking slider-crank's locations from the crank's side: its slide turns back at
    ``x = 2.163`` (``O``, ``A``, ``B`` in line), between the first two locations."""
    locs = locations("planar_rrrp", np.array([-40.0, 0.0, 60.0, 120.0, 180.0, 215.0]), design=ROCKING)
    report = best_branch("planar_rrrp", locs, ROCKING)
    slider = next(d for d in report["drivings"] if d["driving"] == "slider")
    assert report["driving"] == "O" and not slider["buildable"]
    pin1 = slider_crank_pose(ROCKING, np.radians(-40.0), 1.0)
    assert pin1 is not None
    o, psi = pin1
    x1 = (o + rot(psi) @ np.array(ROCKING["B"]))[0]
    along = np.sign(report["design"]["line_direction"][0])
    passed = along * (np.sqrt(2.2**2 - 0.16) - x1)
    assert slider["defects"]["dead_points_passed"] == pytest.approx([passed], abs=1e-4)
    assert slider["why_not_buildable"] == [f"branch: dead point of the slide passed at {passed:.4g}"]
    mu = slider["defects"]["transmission_angle_deg"]
    assert mu["max"] == pytest.approx(180.0, abs=0.5)  # the crank and coupler in line on the way


def test_an_inverted_slider_crank_reports_three_drivings() -> None:
    report = best_branch("planar_rrpr", locations("planar_rrpr", np.linspace(0, 320, 8)), INVERTED)
    assert [d["driving"] for d in report["drivings"]] == ["O", "C", "slider"]
    guide = next(d for d in report["drivings"] if d["driving"] == "C")["defects"]
    assert guide["mobility"]["input"] == "rocker" and not guide["branch"]
    assert len(guide["dead_points_passed_deg"]) == 2
