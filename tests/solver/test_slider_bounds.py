"""The slider four-bars' link-length and transmission-angle bounds, and their mobility class
(the Grashof analogue), checked against plain geometry: hand-built linkages, their links
measured by hand, and the crank stepped round in small steps."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from solver.chains import CHAINS
from solver.synthesis import bounds
from solver.synthesis.evaluate import evaluate
from solver.synthesis.multistart import prepare, solve
from solver.synthesis.schema import parse_evaluate, parse_synthesis
from solver.synthesis.task import from_user
from tests.solver.test_bounds import assert_derivatives, random_design
from tests.solver.test_slider_loops import DESIGN, POSE, crank_pin, locations, rot

Array = np.ndarray
CHAIN_NAMES = ["planar_rrrp", "planar_rrpr"]


def links_by_hand(chain: str, d: dict[str, Any]) -> tuple[float, float, float]:
    """Crank, coupler (RRRP) or ground (RRPR), and the unsigned offset, from the design's points."""
    u = np.array(d["line_direction"]) / np.linalg.norm(d["line_direction"])
    n = np.array([-u[1], u[0]])
    if chain == "planar_rrrp":  # O's distance from the world line
        return abs(d["a"]), float(np.linalg.norm(np.subtract(d["A"], d["B"]))), \
            abs(float(n @ (np.subtract(d["O"], d["line_point"]))))
    # A's distance from the coupler's line, both moving frame
    return abs(d["a"]), float(np.linalg.norm(np.subtract(d["O"], d["C"]))), \
        abs(float(n @ (np.subtract(d["A"], d["line_point"]))))


def params_of(task: Any, d: dict[str, Any], branch: int = 1) -> Array:
    fam = task.chain.family
    p, b = fam.params_from_design(fam.design_model(True).model_validate(d | {"branch": branch}), True, task.length)
    return from_user(task, p, b)[0]


def transmission_by_hand(chain: str, d: dict[str, Any], theta: float, side: float) -> float | None:
    """The angle (deg) at the driven joint between the coupler's link from ``A`` and the
    slide's normal, at crank angle ``theta`` on assembly ``side``, from the hand-built pose."""
    pose = POSE[chain](d, theta, side)
    if pose is None:
        return None
    o, psi = pose
    A_w = o + rot(psi) @ np.array(d["A"])
    u = np.array(d["line_direction"]) / np.linalg.norm(d["line_direction"])
    if chain == "planar_rrrp":
        joint, n = o + rot(psi) @ np.array(d["B"]), np.array([-u[1], u[0]])
    else:
        joint, n = np.array(d["C"]), rot(psi) @ np.array([-u[1], u[0]])
    link = (joint - A_w) / np.linalg.norm(joint - A_w)
    return float(np.degrees(np.arccos(np.clip(link @ n, -1.0, 1.0))))


GRADIENT_CASES = {
    "planar_rrrp": {"link_length": [1.5, 2.0], "min_transmission_angle_deg": 80.0,
                    "fixed_pivot": {"box": [[-0.5, -0.5], [0.5, 0.5]]},
                    "line_direction": {"direction": [0.0, 1.0], "half_angle_deg": 20.0}},
    "planar_rrpr": {"link_length": [1.5, 2.0], "min_transmission_angle_deg": 80.0,
                    "moving_pivot": {"circle": {"centre": [0.0, 0.0], "radius": 0.5}},
                    "line_point": {"circle": {"centre": [2.0, 2.0], "radius": 0.3}}},
}


@pytest.mark.parametrize("frame", ["as_given", "centred"])
@pytest.mark.parametrize("chain", CHAIN_NAMES)
def test_the_slider_bounds_gradients_match_central_differences(chain: str, frame: str) -> None:
    locs = locations(chain, np.linspace(10, 300, 8), noise=0.05, seed=4)
    task = prepare(parse_synthesis({"chain": chain, "locations": locs, "starts": 1,
                                    "options": {"bounds": GRADIENT_CASES[chain], "frame": frame}}))
    cons = bounds.constraints(task)
    assert cons is not None
    assert {name for name, _ in cons.terms} == set(GRADIENT_CASES[chain])
    active = set()
    for seed in range(4):
        x = random_design(task, seed)
        assert_derivatives(cons, x, 3.0)
        active |= {name for name, v in cons.values(x).items() if v.max() > 0}
    assert {"link_length", "min_transmission_angle_deg"} <= active  # the checks had work to do


@pytest.mark.parametrize("frame", ["as_given", "centred"])
@pytest.mark.parametrize("chain", CHAIN_NAMES)
def test_the_link_length_bound_measures_the_links_by_hand(chain: str, frame: str) -> None:
    """Each of the three links, measured on the design's points, decides the bound at its
    own length: ranges whose ends sit just inside or outside each link's length."""
    locs = locations(chain, np.linspace(10, 300, 8))
    for a in (DESIGN[chain]["a"], 3.0, 0.2):  # the crank the middle, the longest, the shortest link
        d = DESIGN[chain] | {"a": a}
        links = links_by_hand(chain, d)
        assert min(links) > 0.1  # all three links count
        ends = sorted({v + s for v in links for s in (-0.01, 0.01)})
        checked = 0
        for lo in ends:
            for hi in ends:
                if hi <= lo:
                    continue
                task = prepare(parse_synthesis({"chain": chain, "locations": locs, "starts": 1, "options": {
                    "bounds": {"link_length": [lo, hi]}, "frame": frame}}))
                cons = bounds.constraints(task)
                assert cons is not None
                want = all(lo <= v <= hi for v in links)
                assert (cons.outside(params_of(task, d)) == []) == want, (a, lo, hi)
                checked += want
        assert checked == 1  # only the range just around all three holds them


@pytest.mark.parametrize("chain", CHAIN_NAMES)
def test_the_transmission_term_is_the_angle_at_the_locations_crank_angles(chain: str) -> None:
    """On an exact task the surrogate's first samples sit at the locations' own crank angles:
    ``cos^2`` of the term there is that of the hand-built pose's transmission angle."""
    thetas = np.radians(np.linspace(10, 300, 8))
    d = DESIGN[chain]
    locs = locations(chain, np.degrees(thetas))
    mu_min = 40.0
    task = prepare(parse_synthesis({"chain": chain, "locations": locs, "starts": 1,
                                    "options": {"bounds": {"min_transmission_angle_deg": mu_min}}}))
    cons = bounds.constraints(task)
    assert cons is not None
    g = cons.values(params_of(task, d))["min_transmission_angle_deg"]
    cos2 = g[: len(thetas)] + np.cos(np.radians(mu_min + 1.0)) ** 2  # the term aims 1 deg inside
    mu = np.array([transmission_by_hand(chain, d, t, 1.0) for t in thetas])
    np.testing.assert_allclose(cos2, np.cos(np.radians(mu)) ** 2, atol=1e-12)
    # and the samples between locations lie on the crank's circle between them
    assert len(g) == len(thetas) + 7 * (len(thetas) - 1)


def stepped_range(chain: str, d: dict[str, Any], lo_deg: float, hi_deg: float) -> tuple[float, float]:
    """Least and greatest transmission angle of the hand-built linkage over crank angles
    ``[lo, hi]`` in 0.05 deg steps, on the assembly side that holds the task."""
    mu = [transmission_by_hand(chain, d, t, 1.0) for t in np.radians(np.arange(lo_deg, hi_deg, 0.05))]
    vals = [m for m in mu if m is not None]
    return min(vals), max(vals)


BINDING = {"planar_rrrp": (np.linspace(10, 300, 8), [0.3, 2.2]),
           "planar_rrpr": (np.linspace(0, 320, 8), [0.3, 2.2])}


@pytest.mark.parametrize("chain", CHAIN_NAMES)
def test_a_link_length_bound_binds(chain: str) -> None:
    """The exact task's best is its generator, whose coupler (RRRP, 2.52) or ground
    (RRPR, 2.52) is longer than the bound allows: the bounded result is within it,
    measured by hand on the returned design, and fits worse than the generator."""
    thetas, given = BINDING[chain]
    locs = locations(chain, thetas)
    assert links_by_hand(chain, DESIGN[chain])[1] > given[1] + 0.2
    result = solve(parse_synthesis({"chain": chain, "locations": locs, "starts": 6, "seed": 0,
                                    "options": {"bounds": {"link_length": given}}}))
    best = result["best"]
    assert best is not None and best["bounds"] == {"within": True, "violated": []}
    lo, hi = given
    for v in links_by_hand(chain, best["design"]):
        assert lo - 1e-9 <= v <= hi + 1e-9
    assert best["objective"] > 1e-8  # the generator (objective 0) is cut off


@pytest.mark.parametrize("chain", CHAIN_NAMES)
def test_a_transmission_angle_bound_binds(chain: str) -> None:
    """The generator's transmission angle over the task dips below the bound: the bounded
    result keeps to it over its simulated motion, and over the returned design's motion
    stepped by hand between its first and last location's crank angles."""
    thetas, _ = BINDING[chain]
    d = DESIGN[chain]
    lo_mu, hi_mu = stepped_range(chain, d, thetas[0], thetas[-1])
    mu_min = min(lo_mu, 180.0 - hi_mu) + 10.0
    assert mu_min < 80.0
    locs = locations(chain, thetas)
    result = solve(parse_synthesis({"chain": chain, "locations": locs, "starts": 8, "seed": 0,
                                    "options": {"bounds": {"min_transmission_angle_deg": mu_min}}}))
    best = result["best"]
    assert best is not None and best["bounds"]["within"]
    assert best["objective"] > 1e-8
    mu = best["defects"]["transmission_angle_deg"]
    assert mu_min - 1e-9 <= mu["min"] and mu["max"] <= 180 - mu_min + 1e-9


# -- the mobility class -------------------------------------------------------------------------
def crank_turns(chain: str, d: dict[str, Any]) -> bool:
    """Whether the hand-built linkage assembles at every crank angle, in 0.1 deg steps."""
    return all(POSE[chain](d, t, 1.0) is not None for t in np.radians(np.arange(0.0, 360.0, 0.1)))


def other_turns(chain: str, d: dict[str, Any]) -> bool:
    """Whether the RRRP's coupler, or the RRPR's guide (its line about ``C``), can take every
    world angle, in 0.05 deg steps of that angle: at angle ``psi`` the loop closes where the
    crank's circle reaches the place ``A`` must take.  RRRP: with the coupler along
    ``w(psi)``, ``A = B - l w`` lies on the slide moved by ``-l w``, at ``e + l n . w`` from
    ``O``; RRPR: with the line's world normal ``w(psi)``, ``A`` lies on the line at the offset
    from the one through ``C``, at ``e - w . (O - C)`` from ``O``."""
    psi = np.radians(np.arange(0.0, 360.0, 0.05))
    w = np.stack([np.cos(psi), np.sin(psi)], -1)
    u = np.array(d["line_direction"]) / np.linalg.norm(d["line_direction"])
    n = np.array([-u[1], u[0]])
    if chain == "planar_rrrp":
        e = n @ np.subtract(d["O"], d["line_point"])
        gap = e + np.linalg.norm(np.subtract(d["A"], d["B"])) * (w @ n)
    else:
        e = n @ np.subtract(d["A"], d["line_point"])
        gap = e - w @ np.subtract(d["O"], d["C"])
    return bool(np.all(np.abs(gap) <= abs(d["a"])))


def random_linkage(chain: str, rng: np.random.Generator) -> dict[str, Any]:
    """A linkage of crank 1 and random other link and offset (RRRP: coupler and the line's
    offset from O; RRPR: ground |OC| and A's offset from the coupler's line)."""
    other, e, phi = rng.uniform(0.2, 2.5), rng.uniform(-1.2, 1.2), rng.uniform(-np.pi, np.pi)
    u = [np.cos(phi), np.sin(phi)]
    n = np.array([-u[1], u[0]])
    if chain == "planar_rrrp":
        return {"O": [0.3, -0.2], "A": [0.1, 0.2], "a": 1.0, "B": [0.1 + other, 0.2],
                "line_direction": u, "line_point": (np.array([0.3, -0.2]) - e * n).tolist()}
    beta = rng.uniform(-np.pi, np.pi)
    w = [np.cos(beta), np.sin(beta)]
    m = np.array([-w[1], w[0]])
    A = np.array([0.2, -0.1])
    return {"O": [0.0, 0.0], "A": A.tolist(), "a": 1.0, "C": [other * np.cos(phi), other * np.sin(phi)],
            "line_direction": w, "line_point": (A - e * m).tolist()}


@pytest.mark.parametrize("chain", CHAIN_NAMES)
def test_the_mobility_class_is_what_stepping_the_crank_finds(chain: str) -> None:
    fam = CHAINS[chain].family
    rng = np.random.default_rng(11)
    seen = set()
    for _ in range(40):
        d = random_linkage(chain, rng)
        crank, other, offset = links_by_hand(chain, d)
        if abs(offset - abs(crank - other)) < 0.02 or offset > crank + other - 0.02:
            continue  # too near a change point for 0.05 deg steps, or never assembles
        p, b = fam.params_from_design(fam.design_model(True).model_validate(d | {"branch": 1}), True, 1.0)
        cls = fam.design(p, True, b, 1.0)["grashof"]
        seen.add(cls)
        assert crank_turns(chain, d) == (cls in ("crank-rocker", "double-crank")), (cls, d)
        # the coupler (RRRP) or the guide (RRPR) turns fully in the double classes only
        assert other_turns(chain, d) == (cls in ("double-rocker", "double-crank")), (cls, d)
        if cls == "triple-rocker":
            assert not crank_turns(chain, d)
    double = "double-rocker" if chain == "planar_rrrp" else "double-crank"
    assert seen == {"crank-rocker", double, "triple-rocker"}


@pytest.mark.parametrize("chain", CHAIN_NAMES)
def test_require_grashof_keeps_a_slider_whose_crank_turns(chain: str) -> None:
    """Both generators' cranks turn fully: ``grashof`` keeps them (it dropped every slider
    solution before they had a class), and the class is reported where the 4R's is."""
    thetas, _ = BINDING[chain]
    locs = locations(chain, thetas)
    assert crank_turns(chain, DESIGN[chain])
    result = solve(parse_synthesis({"chain": chain, "locations": locs, "starts": 4, "seed": 0,
                                    "options": {"require": ["grashof"]}}))
    best = result["best"]
    assert best is not None and best["objective"] < 1e-20
    assert best["design"]["grashof"] == best["defects"]["mobility"]["grashof"] == "crank-rocker"
    report = evaluate(parse_evaluate({"chain": chain, "locations": locs,
                                      "design": best["design"]}))
    assert report["defects"]["mobility"]["grashof"] == "crank-rocker"


def test_require_grashof_drops_a_slider_crank_that_cannot_turn() -> None:
    """Coupler 1.2, offset 0.4, crank 1: ``|e| = 0.4 > |r - l| = 0.2``, a triple rocker
    (stepping finds the crank rocking), which ``grashof`` drops and ``crank`` too."""
    d = DESIGN["planar_rrrp"] | {"A": [0.0, 0.0], "B": [1.2, 0.0]}
    assert not crank_turns("planar_rrrp", d)
    locs = locations("planar_rrrp", np.array([-40.0, 0.0, 60.0, 120.0, 180.0, 215.0]), design=d)
    report = min((evaluate(parse_evaluate({"chain": "planar_rrrp", "locations": locs,
                                           "design": d | {"branch": b}})) for b in (1, -1)),
                 key=lambda r: r["objective"])
    assert report["design"]["grashof"] == "triple-rocker"
    assert report["defects"]["mobility"] == report["defects"]["mobility"] | {"grashof": "triple-rocker"}
    # the crank's pin stays where its circle meets the pin's reach of the line
    assert crank_pin(d, np.radians(-40.0))[1] > -0.8
