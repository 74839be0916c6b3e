"""planar_prrp (two PR dyads on one coupler, driven by a slide) against plain geometry:
locations built by hand from known linkages (a circle about the first pin cut with the
second line), defects checked by stepping the input slide in small steps."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from solver.chains import CHAINS, GROUPS, catalog
from solver.synthesis import defects
from solver.synthesis.evaluate import evaluate
from solver.synthesis.multistart import Problem, prepare, solve
from solver.synthesis.schema import parse_evaluate, parse_synthesis
from solver.synthesis.task import from_user
from tests.solver.chain_checks import assert_close, central_difference, check_derivatives

Array = np.ndarray
CHAIN = CHAINS["planar_prrp"]

PRRP = {"line1_point": [0.0, 0.3], "line1_direction": [1.0, 0.0], "B1": [0.5, -0.2],
        "line2_point": [0.2, 0.0], "line2_direction": [float(np.cos(1.4)), float(np.sin(1.4))],
        "B2": [-0.9, 0.6]}
"""The first slide ``y = 0.3``, the second through (0.2, 0) at 80.2 degrees, coupler |B1 B2| = 1.612."""

PARALLEL = {"line1_point": [0.0, 0.0], "line1_direction": [1.0, 0.0], "B1": [0.0, 0.0],
            "line2_point": [0.0, 1.0], "line2_direction": [2.0, 0.0], "B2": [0.4, 1.0]}
"""Two parallel slides: the coupler cannot turn, and slides without end."""


def rot(t: float) -> Array:
    return np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])


def unit(v: list[float]) -> Array:
    return np.asarray(v, float) / np.linalg.norm(v)


def pins_at(d: dict[str, Any], t: float, side: float) -> tuple[Array, Array] | None:
    """The pins' world places where the first slide is at ``t`` (along its direction from its
    point): ``B2`` where the circle of radius |B1 B2| about ``B1`` cuts the second line
    (``side``: which cut); None where it misses."""
    B1w = np.array(d["line1_point"]) + t * unit(d["line1_direction"])
    u2 = unit(d["line2_direction"])
    L2 = float(np.sum((np.array(d["B1"]) - np.array(d["B2"])) ** 2))
    w = np.array(d["line2_point"]) - B1w
    b, c = w @ u2, w @ w - L2
    if b * b - c < 0:
        return None
    return B1w, np.array(d["line2_point"]) + (-b + side * np.sqrt(b * b - c)) * u2


def pose(d: dict[str, Any], t: float, side: float) -> tuple[Array, float] | None:
    """The coupler's pose (origin, angle) at input slide ``t``."""
    pins = pins_at(d, t, side)
    if pins is None:
        return None
    B1w, B2w = pins
    rel = np.array(d["B2"]) - np.array(d["B1"])
    psi = float(np.arctan2(*(B2w - B1w)[::-1]) - np.arctan2(rel[1], rel[0]))
    return B1w - rot(psi) @ np.array(d["B1"]), psi


def locations(ts: Array, sides: Array | float = 1.0, design: dict[str, Any] = PRRP, noise: float = 0.0,
              seed: int = 0) -> list[dict[str, float]]:
    rng = np.random.default_rng(seed)
    out = []
    for t, side in zip(ts, np.broadcast_to(sides, np.shape(ts))):
        p = pose(design, t, side)
        assert p is not None
        o, psi = p
        o = o + noise * rng.normal(size=2)
        out.append({"x": float(o[0]), "y": float(o[1]),
                    "theta_deg": float(np.degrees(psi) + 10 * noise * rng.normal())})
    return out


def evaluated(locs: list[dict[str, float]], design: dict[str, Any] = PRRP, branch: int = 1) -> dict[str, Any]:
    return evaluate(parse_evaluate({"chain": "planar_prrp", "locations": locs, "design": design | {"branch": branch}}))


def params(design: dict[str, Any] = PRRP, branch: int = 1) -> tuple[Array, int]:
    fam = CHAIN.family
    return fam.params_from_design(fam.design_model(True).model_validate(design | {"branch": branch}), True, 1.0)


# -- the fit -------------------------------------------------------------------------------------
def test_the_hand_built_linkage_passes_its_locations() -> None:
    out = evaluated(locations(np.linspace(-0.6, 0.8, 7)))
    assert out["objective"] < 1e-24
    assert out["design"]["links"]["coupler"] == pytest.approx(np.hypot(1.4, 0.8), abs=1e-12)


def test_an_exact_task_is_recovered() -> None:
    """Every point of the Cardan circle of a PRRP's motion runs on a line, so the task is met
    by other PRRPs too: the objective is recovered, and the design passes its locations."""
    locs = locations(np.linspace(-0.6, 0.8, 7))
    best = solve(parse_synthesis({"chain": "planar_prrp", "locations": locs, "starts": 6, "seed": 0}))["best"]
    assert best["objective"] < 1e-10
    assert evaluated(locs, best["design"], best["design"]["branch"])["objective"] < 1e-10
    assert best["defects"]["buildable"]


def test_a_noisy_tasks_result_is_at_least_as_good_as_its_generator() -> None:
    locs = locations(np.linspace(-0.6, 0.9, 8), noise=0.03, seed=2)
    generator = evaluated(locs)["objective"]
    assert generator > 1e-5
    result = solve(parse_synthesis({"chain": "planar_prrp", "locations": locs, "starts": 6, "seed": 1}))
    assert result["best"]["objective"] <= generator * (1 + 1e-9)


def test_derivatives_match_central_differences() -> None:
    p, branch = params()
    for b in (branch, -branch):
        check_derivatives(CHAIN, p, np.array([[-0.5], [0.0], [0.4], [1.2]]), b)


def test_the_outer_gradient_matches_central_differences() -> None:
    locs = locations(np.linspace(-0.6, 0.8, 7), noise=0.05, seed=3)
    task = prepare(parse_synthesis({"chain": "planar_prrp", "locations": locs, "starts": 1}))
    p = params()[0]
    for branch in (1, -1):
        problem = Problem(task, branch)
        f, g = problem.fun_grad(p)
        assert np.isfinite(f)
        num = central_difference(lambda x, problem=problem: np.array(problem.fun(x)), p, 1e-6)
        assert_close(g, num, 1e-5, f"planar_prrp outer gradient, branch {branch}")


# -- circuits and defects, by stepping the input slide ------------------------------------------------
STEP = 1e-4


def stepped_interval(design: dict[str, Any] = PRRP) -> tuple[float, float]:
    """The input slides (from line1_point) between which the hand-built linkage closes, to STEP."""
    ts = np.arange(-5.0, 5.0, STEP)
    closes = np.array([pins_at(design, t, 1.0) is not None for t in ts])
    assert closes.any() and not closes[0] and not closes[-1]
    return float(ts[closes][0]), float(ts[closes][-1])


def test_the_circuit_is_the_interval_where_the_second_pin_reaches_its_line() -> None:
    man = CHAIN.manifold(*params())
    loops = CHAIN.loops(man)
    assert len(loops) == 1 and loops[0].branch is None and loops[0].bounded
    lo, hi = stepped_interval()
    # the loop's coordinate is the PR dyad's slide, from the line's point nearest the origin
    offset = np.array(PRRP["line1_point"]) @ unit(PRRP["line1_direction"])
    assert loops[0].lo + offset == pytest.approx(lo, abs=2 * STEP)
    assert loops[0].lo + loops[0].width + offset == pytest.approx(hi, abs=2 * STEP)
    # off the interval nothing closes, inside both branches do
    theta = np.array([[loops[0].lo - 1e-3], [loops[0].lo + 1e-3], [loops[0].lo + loops[0].width + 1e-3]])
    for b in (1.0, -1.0):
        assert man.evaluate(theta, 0, np.full(3, b))[1].tolist() == [False, True, False]


def test_the_mobility_is_the_stepped_stroke_and_the_transmission_angle_the_stepped_one() -> None:
    ts = np.linspace(-0.6, 0.8, 7)
    report = evaluated(locations(ts))["defects"]
    lo, hi = stepped_interval()
    assert report["mobility"]["input"] == "slider"
    assert report["mobility"]["range"] == pytest.approx([lo - ts[0], hi - ts[0]], abs=2 * STEP)
    assert report["order"] and report["branch"] and report["buildable"] and report["direction"] == 1
    assert report["input_travel"] == pytest.approx(np.diff(ts).tolist(), abs=1e-9)
    assert report["task_travel"] == pytest.approx(1.4, abs=1e-9) and report["task_travel_deg"] is None
    mu, s2 = [], []
    n2 = np.array([-unit(PRRP["line2_direction"])[1], unit(PRRP["line2_direction"])[0]])
    for t in np.arange(ts[0], ts[-1] + STEP / 2, STEP):
        pins = pins_at(PRRP, t, 1.0)
        assert pins is not None
        link = unit(list(pins[1] - pins[0]))
        mu.append(np.degrees(np.arccos(link @ n2)))
        s2.append(pins[1] @ unit(PRRP["line2_direction"]))
    got = report["transmission_angle_deg"]
    want = sorted([min(mu), max(mu)])
    assert ([got["min"], got["max"]] == pytest.approx(want, abs=0.05)
            or [180 - got["max"], 180 - got["min"]] == pytest.approx(want, abs=0.05))
    assert report["stroke"] == pytest.approx(1.4, abs=1e-6)
    assert report["output_stroke"] == pytest.approx(np.ptp(s2), abs=1e-3)


def test_a_task_past_the_dead_point_says_where_it_passed_it() -> None:
    """Out to the interval's end on one cut of the circle and back on the other: the coupler
    is square to the second slide at the stepped end."""
    _, hi = stepped_interval()
    assert hi == pytest.approx(exact_end(), abs=2 * STEP)
    ts = np.array([0.2, 0.9, hi - 0.3, hi - 0.3, 0.9])
    out = evaluated(locations(ts, np.array([1.0, 1.0, 1.0, -1.0, -1.0])))
    report = out["defects"]
    assert out["objective"] < 1e-20
    assert report["order"] and not report["branch"] and not report["buildable"]
    assert report["dead_points_passed"] == pytest.approx([hi - ts[0]], abs=2 * STEP)
    assert report["dead_points_passed_deg"] is None
    assert any("dead point of the slide" in why for why in out["why_not_buildable"])
    B1w, B2w = pins_at(PRRP, hi, 1.0)  # type: ignore[misc]
    assert abs(unit(list(B2w - B1w)) @ unit(PRRP["line2_direction"])) < 0.02  # square to the slide


def test_locations_out_of_order_along_the_slide_are_reported() -> None:
    """Neither way round the circuit meets 0.3 before 0.0 and 0.6 after both."""
    out = evaluated(locations(np.array([-0.5, 0.3, 0.0, 0.6])))
    report = out["defects"]
    assert not report["order"] and not report["buildable"]
    assert report["order_reached"] in ([1, 3, 2, 4], [1, 4, 2, 3])
    assert any(why.startswith("order:") for why in out["why_not_buildable"])


def exact_end() -> float:
    """The interval's upper end in closed form: the first pin at the coupler's length from
    the second line, ``n2 . (B1(t) - P2) = +-L``."""
    u1, u2 = unit(PRRP["line1_direction"]), unit(PRRP["line2_direction"])
    n2 = np.array([-u2[1], u2[0]])
    L = float(np.linalg.norm(np.subtract(PRRP["B1"], PRRP["B2"])))
    gap = n2 @ (np.array(PRRP["line1_point"]) - np.array(PRRP["line2_point"]))
    return max((sign * L - gap) / (n2 @ u1) for sign in (1.0, -1.0))


def test_a_slide_that_hardly_moves_is_degenerate() -> None:
    """By the dead point the coupler swings a long way for a short slide: the first slide
    travels 9e-7 while the coupler's origin moves about 1e-4 (the pin on the second
    slide moves as the square root of the distance to the dead point)."""
    ts = exact_end() - np.array([1e-6, 7e-7, 4e-7, 1e-7])
    out = evaluated(locations(ts))
    assert out["objective"] < 1e-12 and out["driving"] == "B1"
    assert out["degenerate"] and out["degeneracy"]["input_travel"] == pytest.approx(9e-7, rel=1e-3)
    assert any("slides only" in r for r in out["degeneracy"]["reasons"])
    assert not evaluated(locations(np.linspace(-0.6, 0.8, 7)))["degenerate"]


def test_the_second_slide_drives_it_too() -> None:
    out = evaluated(locations(np.linspace(-0.6, 0.8, 7)))
    drivings = {d["driving"]: d for d in out["drivings"]}
    assert set(drivings) == {"B1", "B2"} and out["driving"] == "B1"
    second = drivings["B2"]["defects"]
    assert second["mobility"]["input"] == "slider" and second["task_travel"] > 0


def test_parallel_slides_slide_without_end() -> None:
    ts = np.linspace(-1.0, 2.0, 6)
    locs = [{"x": float(t), "y": 0.0, "theta_deg": 0.0} for t in ts]
    man = CHAIN.manifold(*params(PARALLEL))
    ends, assembles = CHAIN.circuit_arcs(man)
    assert ends.size == 0 and assembles.tolist() == [True]
    loops = CHAIN.loops(man)
    assert len(loops) == 2 and not any(loop.bounded for loop in loops)
    # each branch is a circuit of its own: the coupler at +-its angle to the slides
    out = min((evaluated(locs, PARALLEL, b) for b in (1, -1)), key=lambda r: r["objective"])
    assert out["objective"] < 1e-20 and out["design"]["branch"] == -1
    report = out["defects"]
    assert report["mobility"] == {"input": "slider", "range": None, "grashof": "triple-rocker"}
    assert report["order"] and report["task_travel"] == pytest.approx(3.0, abs=1e-9)


# -- degeneracy of the other chains' slide inputs --------------------------------------------------
def test_the_slide_travel_is_checked_against_the_task_spread() -> None:
    q = np.zeros((3, 4))
    low = defects.degeneracy(CHAIN, q, params()[0], 2.0, {}, None, None, task_travel=0.05, length=1.0)
    high = defects.degeneracy(CHAIN, q, params()[0], 2.0, {}, None, None, task_travel=0.5, length=1.0)
    assert low["degenerate"] and not high["degenerate"] and high["input_travel"] == 0.5


# -- the group, the catalogue, pictures and motion -----------------------------------------------------
def test_the_all_types_request_finds_a_prrp_at_least_as_good_as_its_generator() -> None:
    assert CHAIN in GROUPS["planar_four_bar"].members
    locs = locations(np.linspace(-0.6, 0.9, 8), noise=0.02, seed=1)
    generator = evaluated(locs)["objective"]
    result = solve(parse_synthesis({"chain": "planar_four_bar", "locations": locs, "starts": 12, "seed": 0}))
    mine = [s for s in result["solutions"] if s["chain"] == "planar_prrp"]
    assert mine and mine[0]["objective"] <= generator * (1 + 1e-9)


def test_the_catalogue_lists_it() -> None:
    entry = {c["name"]: c for c in catalog()["chains"]}["planar_prrp"]
    assert entry["kind"] == "closed" and entry["design_parameters"] == 8 and entry["joints"] == ["slide"]
    assert {"line1_point", "line1_direction", "B1", "line2_point", "line2_direction", "B2", "branch"} == set(
        entry["design_fields"])


def test_the_picture_draws_both_slides_as_lines_with_blocks() -> None:
    from solver.plot import design_picture

    body = {"chain": "planar_prrp", "locations": locations(np.linspace(-0.6, 0.8, 7)), "design": PRRP | {"branch": 1}}
    svg = design_picture(parse_evaluate(body), "svg").decode()
    assert svg.count('id="slide-line"') == 2 and svg.count('id="slide-block"') == 2
    assert 'id="pivot-B1"' in svg and 'id="pivot-B2"' in svg


def test_it_moves_as_one_along_its_circuit() -> None:
    """/motion's samples: each pin stays on its line and |B1 B2| stays the coupler's."""
    from solver.synthesis.motion import motion

    body = {"chain": "planar_prrp", "locations": locations(np.linspace(-0.6, 0.8, 7)), "design": PRRP | {"branch": 1}}
    out = motion(parse_evaluate(body), samples=90)
    assert out["circuit"] == "rocking" and len(out["samples"]) >= 90
    B1, B2 = (np.array([s["points"][n] for s in out["samples"]]) for n in ("B1", "B2"))
    np.testing.assert_allclose(np.linalg.norm(B2 - B1, axis=1), np.hypot(1.4, 0.8), atol=1e-9)
    np.testing.assert_allclose(B1[:, 1], 0.3, atol=1e-9)
    u2 = unit(PRRP["line2_direction"])
    off = B2 - np.array(PRRP["line2_point"])
    np.testing.assert_allclose(off[:, 0] * u2[1] - off[:, 1] * u2[0], 0.0, atol=1e-9)


def test_the_bounds_hold_both_slides_and_both_pins() -> None:
    locs = locations(np.linspace(-0.6, 0.8, 7))

    def violated(bounds: dict[str, Any]) -> list[str]:
        task = prepare(parse_synthesis({"chain": "planar_prrp", "locations": locs, "options": {"bounds": bounds}}))
        fam = CHAIN.family
        p, _ = from_user(task, *fam.params_from_design(
            fam.design_model(True).model_validate(PRRP | {"branch": 1}), True, task.length))
        assert task.constraints is not None
        return sorted(set(task.constraints.outside(p)))

    box = {"box": [[-1.0, -1.0], [1.0, 1.0]]}
    assert violated({"fixed_pivot": box, "line_point": box, "moving_pivot": box}) == []
    # the second slide (80 degrees) is within 20 degrees of the y axis, the first is not
    assert violated({"line_direction": {"direction": [0.0, 1.0], "half_angle_deg": 20.0}}) == ["line_direction"]
    assert violated({"line_direction": {"direction": [1.0, 0.2], "half_angle_deg": 85.0}}) == []
    # the first line y = 0.3 misses a box below it, the second passes through it: one is enough to fail
    below = {"box": [[-0.5, -1.0], [0.5, -0.5]]}
    assert violated({"fixed_pivot": below}) == ["fixed_pivot"]
    assert violated({"line_point": below}) == ["line_point"]
    # B2 = (-0.9, 0.6) lies outside a box that holds B1 = (0.5, -0.2)
    assert violated({"moving_pivot": {"box": [[0.0, -0.5], [1.0, 0.0]]}}) == ["moving_pivot"]


# -- the link and transmission bounds ------------------------------------------------------------
def coupler_by_hand(d: dict[str, Any]) -> float:
    return float(np.linalg.norm(np.subtract(d["B1"], d["B2"])))


def transmission_by_hand(d: dict[str, Any], t: float) -> float | None:
    """The angle (deg) at ``B2`` between ``B2 - B1`` and the second slide's normal with the
    first slide at ``t``; the same on both cuts of the circle (``B1`` is where it is, and
    ``B2`` on the line either way)."""
    pins = pins_at(d, t, 1.0)
    if pins is None:
        return None
    u2 = unit(d["line2_direction"])
    return float(np.degrees(np.arccos(np.clip(unit(list(pins[1] - pins[0])) @ np.array([-u2[1], u2[0]]), -1, 1))))


def slides_at_locations(d: dict[str, Any], locs: list[dict[str, float]]) -> Array:
    """The first slide's place nearest each location's pose of ``B1`` (along it from its point)."""
    out = []
    for loc in locs:
        B1w = np.array([loc["x"], loc["y"]]) + rot(np.radians(loc["theta_deg"])) @ np.array(d["B1"])
        out.append((B1w - np.array(d["line1_point"])) @ unit(d["line1_direction"]))
    return np.array(out)


def bounded_task(locs: list[dict[str, float]], given: dict[str, Any], frame: str = "as_given") -> Any:
    return prepare(parse_synthesis({"chain": "planar_prrp", "locations": locs, "starts": 1,
                                    "options": {"bounds": given, "frame": frame}}))


def design_params(task: Any, d: dict[str, Any], branch: int = 1) -> Array:
    fam = CHAIN.family
    return from_user(task, *fam.params_from_design(fam.design_model(True).model_validate(d | {"branch": branch}),
                                                   True, task.length))[0]


@pytest.mark.parametrize("frame", ["as_given", "centred"])
def test_the_link_and_transmission_gradients_match_central_differences(frame: str) -> None:
    from solver.synthesis import bounds
    from tests.solver.test_bounds import assert_derivatives, random_design

    given = {"link_length": [1.5, 2.0], "min_transmission_angle_deg": 80.0,
             "line_direction": {"direction": [0.0, 1.0], "half_angle_deg": 20.0}}
    task = bounded_task(locations(np.linspace(-0.6, 0.8, 7), noise=0.05, seed=4), given, frame)
    cons = bounds.constraints(task)
    assert cons is not None and {name for name, _ in cons.terms} == set(given)
    active = set()
    for seed in range(4):
        x = random_design(task, seed)
        assert_derivatives(cons, x, 3.0)
        active |= {name for name, v in cons.values(x).items() if v.max() > 0}
    assert {"link_length", "min_transmission_angle_deg"} <= active  # the checks had work to do


@pytest.mark.parametrize("frame", ["as_given", "centred"])
def test_the_link_length_bound_is_the_coupler_measured_by_hand(frame: str) -> None:
    """Ranges whose ends sit just inside or outside |B1 B2| = 1.612, for the design's own
    coupler and a shorter one: only those about the coupler hold it (the slides' places,
    1 and more from the pins, are not links)."""
    locs = locations(np.linspace(-0.6, 0.8, 7))
    for B2 in (PRRP["B2"], [0.2, 0.1]):
        d = PRRP | {"B2": B2}
        c = coupler_by_hand(d)
        for lo, hi, holds in ((c - 0.01, c + 0.01, True), (c + 0.01, c + 0.5, False),
                              (c / 2, c - 0.01, False), (0.01, c + 1.0, True)):
            task = bounded_task(locs, {"link_length": [lo, hi]}, frame)
            assert task.constraints is not None
            assert (task.constraints.outside(design_params(task, d)) == []) == holds, (c, lo, hi)


def test_the_transmission_term_is_the_angle_at_the_locations_slides() -> None:
    """On an exact task the term's samples are the locations' own places on the first slide:
    ``cos^2`` there is that of the hand-built pose's transmission angle, on either cut."""
    ts = np.linspace(-0.6, 0.8, 7)
    sides = np.array([1.0, 1.0, 1.0, 1.0, -1.0, -1.0, -1.0])
    mu_min = 40.0
    for design in (PRRP, PRRP | {"line2_direction": [1.0, 1.0], "line2_point": [-0.4, -0.5]}):
        locs = locations(ts, sides, design=design)
        task = bounded_task(locs, {"min_transmission_angle_deg": mu_min}, "centred")
        assert task.constraints is not None
        g = task.constraints.values(design_params(task, design))["min_transmission_angle_deg"]
        mu = np.array([transmission_by_hand(design, t) for t in ts])
        assert g.shape == (len(ts),)
        np.testing.assert_allclose(g + np.cos(np.radians(mu_min + 1.0)) ** 2, np.cos(np.radians(mu)) ** 2,
                                   atol=1e-12)


def test_a_link_length_bound_binds() -> None:
    """Every point of the Cardan circle (diameter c / sin(80.2 deg) = 1.636) runs on a line,
    and the exact task is met by any two of them: a coupler of at least 1.7 meets it by no
    PRRP.  The unbounded best is exact, with a coupler inside the circle; the bounded result
    keeps to the bound, measured by hand, and fits worse."""
    locs = locations(np.linspace(-0.6, 0.8, 7))
    given = [1.7, 3.0]
    free = solve(parse_synthesis({"chain": "planar_prrp", "locations": locs, "starts": 6, "seed": 0}))["best"]
    assert free["objective"] < 1e-10 and coupler_by_hand(free["design"]) < given[0]
    best = solve(parse_synthesis({"chain": "planar_prrp", "locations": locs, "starts": 6, "seed": 0,
                                  "options": {"bounds": {"link_length": given}}}))["best"]
    assert best is not None and best["bounds"] == {"within": True, "violated": []}
    assert given[0] - 1e-9 <= coupler_by_hand(best["design"]) <= given[1] + 1e-9
    assert best["objective"] > 1e-8


def test_a_transmission_angle_bound_binds() -> None:
    """The unbounded best's transmission angle over the task dips below the bound; the
    bounded result keeps to it over its simulated motion and over its first slide stepped by
    hand between its locations' places.  Any two points of the best motion's Cardan circle
    make a PRRP of that motion, so the bound may choose among them at no cost in the fit."""
    locs = locations(np.linspace(-0.6, 0.8, 7), noise=0.01, seed=5)
    free = solve(parse_synthesis({"chain": "planar_prrp", "locations": locs, "starts": 6, "seed": 0}))["best"]
    mu = free["defects"]["transmission_angle_deg"]
    mu_min = min(mu["min"], 180.0 - mu["max"]) + 8.0
    best = solve(parse_synthesis({"chain": "planar_prrp", "locations": locs, "starts": 8, "seed": 0,
                                  "options": {"bounds": {"min_transmission_angle_deg": mu_min}}}))["best"]
    assert best is not None and best["bounds"]["within"]
    assert best["objective"] >= free["objective"] * (1 - 1e-9)
    got = best["defects"]["transmission_angle_deg"]
    assert mu_min - 1e-9 <= got["min"] and got["max"] <= 180 - mu_min + 1e-9
    at = slides_at_locations(best["design"], locs)
    stepped = [transmission_by_hand(best["design"], t) for t in np.arange(at.min(), at.max(), 1e-3)]
    assert all(m is not None and mu_min - 0.25 <= m <= 180 - mu_min + 0.25 for m in stepped)


# -- the mobility class ---------------------------------------------------------------------------
def coupler_angles(d: dict[str, Any], ts: Array) -> Array:
    """The coupler's world angles (deg) wherever it closes at slides ``ts``, both cuts."""
    out = []
    for t in ts:
        for side in (1.0, -1.0):
            pins = pins_at(d, t, side)
            if pins is not None:
                out.append(np.degrees(np.arctan2(*(pins[1] - pins[0])[::-1])) % 360.0)
    return np.array(out)


def turns_fully(angles: Array, step_deg: float = 10.0) -> bool:
    """Whether ``angles`` (deg) leave no gap of ``step_deg`` round the circle (a 2e-3 step of
    the slide moves the coupler by up to ``sqrt(4e-3 / c)`` rad by a dead point)."""
    a = np.sort(angles)
    return bool(a.size and np.diff(np.concatenate([a, [a[0] + 360.0]])).max() < step_deg)


def test_the_mobility_class_is_what_stepping_the_slide_finds() -> None:
    """Random PRRPs: where the slides cross, the first slide's stroke is bounded and the
    coupler takes every angle over it (``double-rocker``); parallel slides hold the coupler
    at one angle (two, one per branch) and slide without end (``triple-rocker``), or, a
    coupler apart, at the one angle square to them (``change-point``)."""
    rng = np.random.default_rng(7)
    fam = CHAIN.family
    ts = np.arange(-12.0, 12.0, 2e-3)
    for k in range(12):
        a1 = rng.uniform(-np.pi, np.pi)
        parallel = k % 3 == 0  # else crossing at 17 to 163 degrees: strokes within the steps
        a2 = a1 + (np.pi * (k % 2) if parallel else rng.uniform(0.3, np.pi - 0.3))
        d = {"line1_point": rng.uniform(-1, 1, 2).tolist(), "line1_direction": [np.cos(a1), np.sin(a1)],
             "B1": rng.uniform(-1, 1, 2).tolist(), "line2_point": rng.uniform(-1, 1, 2).tolist(),
             "line2_direction": [np.cos(a2), np.sin(a2)], "B2": rng.uniform(-1, 1, 2).tolist()}
        if parallel:  # the second line a distance 0.8 of the coupler from the first
            n1 = np.array([-np.sin(a1), np.cos(a1)])
            d["line2_point"] = (np.array(d["line1_point"]) + 0.8 * coupler_by_hand(d) * n1).tolist()
        p, b = fam.params_from_design(fam.design_model(True).model_validate(d | {"branch": 1}), True, 1.0)
        cls = fam.design(p, True, b, 1.0)["grashof"]
        angles = coupler_angles(d, ts)
        closes = [pins_at(d, t, 1.0) is not None for t in (ts[0], ts[-1])]
        if parallel:
            assert cls == "triple-rocker" and all(closes)  # without end
            assert np.ptp(np.sort(angles)[: len(angles) // 2]) < 1e-9 and not turns_fully(angles)
            square = d | {"line2_point": (np.array(d["line1_point"]) + coupler_by_hand(d) * n1).tolist()}
            sp, sb = fam.params_from_design(fam.design_model(True).model_validate(square | {"branch": 1}), True, 1.0)
            assert fam.design(sp, True, sb, 1.0)["grashof"] == "change-point"
        else:
            assert cls == "double-rocker" and not any(closes)  # a bounded stroke
            assert turns_fully(angles), d


def test_require_grashof_keeps_crossed_slides_and_crank_keeps_no_prrp() -> None:
    """A slide does not turn: ``crank`` fails every PRRP (its input is a slider); ``grashof``
    (the coupler turns fully) keeps crossed slides and drops parallel ones, reported where
    the other chains report the class."""
    report = evaluated(locations(np.linspace(-0.6, 0.8, 7)))
    assert report["design"]["grashof"] == report["defects"]["mobility"]["grashof"] == "double-rocker"
    assert defects.unmet(["grashof"], report["defects"], False) == []
    assert defects.unmet(["crank"], report["defects"], False) == ["crank"]
    locs = [{"x": float(t), "y": 0.0, "theta_deg": 0.0} for t in np.linspace(-1.0, 2.0, 6)]
    parallel = evaluated(locs, PARALLEL, -1)
    assert parallel["objective"] < 1e-20
    assert parallel["defects"]["mobility"]["grashof"] == "triple-rocker"
    assert defects.unmet(["grashof", "crank"], parallel["defects"], False) == ["grashof", "crank"]
    # driven from the second slide too
    second = {d["driving"]: d for d in report["drivings"]}["B2"]["defects"]
    assert second["mobility"]["grashof"] == "double-rocker"
    result = solve(parse_synthesis({"chain": "planar_prrp", "locations": locations(np.linspace(-0.6, 0.8, 7)),
                                    "starts": 4, "seed": 0, "options": {"require": ["grashof"]}}))
    assert result["best"] is not None and result["best"]["objective"] < 1e-10
    assert result["best"]["defects"]["mobility"]["grashof"] == "double-rocker"
    cranked = solve(parse_synthesis({"chain": "planar_prrp", "locations": locations(np.linspace(-0.6, 0.8, 7)),
                                     "starts": 2, "seed": 0, "options": {"require": ["crank"]}}))
    assert cranked["best"] is None
