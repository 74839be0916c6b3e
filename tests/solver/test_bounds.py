"""Issue 11, section 2: ``options.bounds``, enforced inside the outer optimisation.

The penalty's gradient is checked against central differences for every kind of bound; on
the paper's planar tasks every returned solution's pivots are checked against the bounds in
plain geometry (the reported pivots, not the solver's parameters), and the bounded run's best
is compared with the best feasible solution among unconstrained starts filtered afterwards.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError

from service.errors import error_item
from solver.chains.protocol import ClosedChain
from solver.synthesis import bounds
from solver.synthesis.evaluate import evaluate
from solver.synthesis.multistart import prepare, run_start, summarize
from solver.synthesis.schema import error_list, parse_evaluate, parse_synthesis

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"


def example(chain: str) -> dict[str, Any]:
    body: dict[str, Any] = json.loads((EXAMPLES / f"{chain}.json").read_text())
    return body


def random_design(task: Any, seed: int) -> np.ndarray:
    """Parameters of a design drawn as the starts draw their dyads (both dyads for a closed
    chain), without fitting anything."""
    rng = np.random.default_rng(seed)
    fam = task.chain.family
    n = 2 if isinstance(task.chain, ClosedChain) else 1
    return np.concatenate([fam.sample_dyad(rng, task.q) for _ in range(n)])


# Bounds that every design drawn above violates in part: the gradient checks need active terms.
GRADIENT_CASES = {
    "planar_rr": {"fixed_pivot": {"box": [[1.0, -2.0], [4.0, 3.0]]},
                  "moving_pivot": {"circle": {"centre": [0.5, -1.0], "radius": 1.5}},
                  "link_length": [7.0, 8.0]},
    "planar_4r": {"fixed_pivot": {"circle": {"centre": [3.0, 2.0], "radius": 2.0}},
                  "moving_pivot": {"box": [[-1.0, -1.0], [1.0, 1.0]]},
                  "link_length": [2.0, 3.0], "min_transmission_angle_deg": 80.0},
    "spherical_rr": {"fixed_axis": {"axis": [0.0, 0.3, 1.0], "half_angle_deg": 10.0},
                     "moving_axis": {"axis": [1.0, 0.0, 0.0], "half_angle_deg": 15.0},
                     "twist_deg": [20.0, 30.0]},
    "spherical_4r": {"fixed_axis": {"axis": [0.0, 0.3, 1.0], "half_angle_deg": 10.0},
                     "moving_axis": {"axis": [1.0, 1.0, 0.0], "half_angle_deg": 15.0},
                     "twist_deg": [20.0, 30.0], "min_transmission_angle_deg": 85.0},
    "spatial_cc": {"fixed_axis": {"axis": [0.0, 0.3, 1.0], "half_angle_deg": 10.0},
                   "moving_axis": {"axis": [1.0, 0.0, 0.0], "half_angle_deg": 15.0},
                   "twist_deg": [20.0, 30.0]},
    "spatial_4c": {"fixed_axis": {"axis": [0.0, 0.3, 1.0], "half_angle_deg": 10.0},
                   "moving_axis": {"axis": [1.0, 1.0, 0.0], "half_angle_deg": 15.0},
                   "twist_deg": [20.0, 30.0]},
}


def assert_derivatives(cons: bounds.Constraints, x: np.ndarray, *penalty: float) -> None:
    """The bounds' stacked Jacobian and the penalty's gradient (weights ``penalty``) at ``x``
    match central differences of step 1e-6."""
    h, eye = 1e-6, np.eye(x.size)
    _, J = cons.stacked(x)
    fd = np.array([(cons.stacked(x + h * e)[0] - cons.stacked(x - h * e)[0]) / (2 * h) for e in eye]).T
    assert np.allclose(J, fd, rtol=1e-5, atol=1e-6 * (1 + np.abs(J).max()))
    _, grad = cons.penalty(x, *penalty)
    fd_grad = np.array([(cons.penalty(x + h * e, *penalty)[0] - cons.penalty(x - h * e, *penalty)[0]) / (2 * h)
                        for e in eye])
    assert np.allclose(grad, fd_grad, rtol=1e-5, atol=1e-6 * (1 + np.abs(grad).max()))


@pytest.mark.parametrize("frame", ["as_given", "centred"])
@pytest.mark.parametrize("chain", list(GRADIENT_CASES))
def test_penalty_gradient_matches_central_differences(chain: str, frame: str) -> None:
    # order acts inside the optimisation for planar and spherical chains: its term too.
    order = ["order"] if not chain.startswith("spatial") else []
    body = example(chain) | {"options": {"bounds": GRADIENT_CASES[chain], "frame": frame,
                                         "require": order}}
    task = prepare(parse_synthesis(body))
    cons = bounds.constraints(task)
    assert cons is not None
    assert {name for name, _ in cons.terms} == set(GRADIENT_CASES[chain]) | set(order)
    for seed in range(3):
        x = random_design(task, seed)
        g, J = cons.stacked(x)
        assert g.shape[0] == J.shape[0] and J.shape[1] == x.size
        weight, soft = 3.0, 0.25  # the order term (bounds.SOFT) takes its own weight
        assert cons.penalty(x, weight, soft)[0] > 0  # some bound is violated: the check has active terms
        assert_derivatives(cons, x, weight, soft)
        # The values match the names: each bound's g is positive somewhere or not at all.
        assert any(v.max() > 0 for v in cons.values(x).values())


def test_pull_moves_a_start_inside_linear_bounds() -> None:
    body = example("planar_4r") | {"options": {"bounds": {
        "fixed_pivot": {"box": [[0.0, -3.0], [6.0, 2.0]]},
        "moving_pivot": {"circle": {"centre": [0.0, 0.0], "radius": 3.0}},
        "link_length": [1.0, 9.0]}}}
    task = prepare(parse_synthesis(body))
    cons = bounds.constraints(task)
    assert cons is not None
    pulled = 0
    for seed in range(12):
        x = random_design(task, seed)
        if cons.outside(x):
            assert cons.outside(cons.pull(x)) == [], seed
            pulled += 1
    assert pulled >= 6


def bad(body: dict[str, Any]) -> list[dict[str, str]]:
    with pytest.raises(ValidationError) as err:
        parse_synthesis(body)
    return error_list(err.value)


@pytest.mark.parametrize(
    ("chain", "given", "field", "words"),
    [
        ("planar_rr", {"fixed_pivot": {"box": [[1, 0], [0, 2]]}}, "options.bounds.fixed_pivot.box",
         "empty region"),
        ("planar_4r", {"moving_pivot": {"box": [[0, 0], [2, 0]]}}, "options.bounds.moving_pivot.box",
         "empty region"),
        ("planar_rr", {"fixed_pivot": {"circle": {"centre": [0, 0], "radius": 0}}},
         "options.bounds.fixed_pivot.circle.radius", "greater than 0"),
        ("planar_rr", {"fixed_pivot": {"box": [[0, 0], [1, 1]], "circle": {"centre": [0, 0], "radius": 1}}},
         "options.bounds.fixed_pivot", "exactly one"),
        ("planar_rr", {"fixed_pivot": {}}, "options.bounds.fixed_pivot", "exactly one"),
        ("planar_4r", {"link_length": [5, 2]}, "options.bounds.link_length", "above the maximum"),
        ("planar_4r", {"link_length": [0, 0]}, "options.bounds.link_length", "above 0"),
        ("planar_4r", {"link_length": [-1, 2]}, "options.bounds.link_length.0", "greater than or equal"),
        ("spherical_4r", {"twist_deg": [100, 50]}, "options.bounds.twist_deg", "above the maximum"),
        ("spherical_rr", {"twist_deg": [10, 200]}, "options.bounds.twist_deg.1", "less than or equal"),
        ("spherical_rr", {"fixed_axis": {"axis": [0, 0, 0], "half_angle_deg": 10}},
         "options.bounds.fixed_axis", "zero"),
        ("spatial_cc", {"moving_axis": {"axis": [0, 0, 1], "half_angle_deg": 0}},
         "options.bounds.moving_axis.half_angle_deg", "greater than 0"),
        ("planar_4r", {"min_transmission_angle_deg": 95}, "options.bounds.min_transmission_angle_deg",
         "less than 90"),
        # Bounds the chain does not have:
        ("planar_rr", {"min_transmission_angle_deg": 40}, "options.bounds.min_transmission_angle_deg",
         "planar_rr has no bound 'min_transmission_angle_deg'"),
        ("spatial_4c", {"min_transmission_angle_deg": 40}, "options.bounds.min_transmission_angle_deg",
         "spatial_4c has no bound"),
        ("planar_4r", {"fixed_axis": {"axis": [0, 0, 1], "half_angle_deg": 10}},
         "options.bounds.fixed_axis", "its bounds are: fixed_pivot"),
        ("spherical_4r", {"link_length": [1, 2]}, "options.bounds.link_length", "spherical_4r has no bound"),
    ],
)
def test_bad_bounds_are_refused_by_field(chain: str, given: dict[str, Any], field: str, words: str) -> None:
    errors = bad(example(chain) | {"options": {"bounds": given}})
    assert [e["field"] for e in errors] == [field], errors
    assert words in errors[0]["message"], errors


def test_the_api_names_the_bound_too() -> None:
    """The service answers validation errors through :func:`service.errors.error_item`, on
    FastAPI's errors, whose paths start at ``body``."""
    with pytest.raises(ValidationError) as err:
        parse_synthesis(example("planar_rr") | {"options": {"bounds": {"min_transmission_angle_deg": 40}}})
    items = [error_item(dict(e, loc=("body", *e["loc"]))) for e in err.value.errors()]
    assert items[0]["loc"] == ["body", "options", "bounds", "min_transmission_angle_deg"]
    assert "planar_rr has no bound" in items[0]["msg"]


def test_good_bounds_parse_and_default_to_none() -> None:
    request = parse_synthesis(example("planar_4r") | {"options": {"bounds": GRADIENT_CASES["planar_4r"]}})
    assert request.options.bounds.link_length == [2.0, 3.0]
    assert bounds.constraints(prepare(parse_synthesis(example("planar_4r")))) is None


# -- bounded runs on the paper's planar tasks ----------------------------------------------------
def inside(point: list[float], region: dict[str, Any], tol: float = 1e-9) -> bool:
    """Plain geometry: is ``point`` in the box or circle?"""
    p = np.asarray(point, dtype=float)
    if "box" in region:
        lo, hi = np.asarray(region["box"], dtype=float)
        return bool(np.all(p >= lo - tol * (1 + np.abs(lo))) and np.all(p <= hi + tol * (1 + np.abs(hi))))
    c, r = np.asarray(region["circle"]["centre"], dtype=float), region["circle"]["radius"]
    return bool(np.linalg.norm(p - c) <= r * (1 + tol))


def pivots(chain: str, design: dict[str, Any]) -> tuple[list[Any], list[Any]]:
    """Fixed and moving pivots of a reported design, as a person reads them."""
    if chain == "planar_rr":
        return [design["fixed_pivot"]], [design["moving_pivot"]]
    return [design["O"], design["C"]], [design["A"], design["B"]]


def feasible(chain: str, design: dict[str, Any], given: dict[str, Any]) -> bool:
    fixed, moving = pivots(chain, design)
    return (all(inside(p, given["fixed_pivot"]) for p in fixed if "fixed_pivot" in given)
            and all(inside(p, given["moving_pivot"]) for p in moving if "moving_pivot" in given))


def run(body: dict[str, Any], n: int) -> tuple[Any, list[dict[str, Any]]]:
    task = prepare(parse_synthesis(body | {"starts": n}))
    return task, [run_start(task, i) for i in range(n)]


def check_bounded_against_filtered(chain: str, given: dict[str, Any], free_starts: int,
                                   bounded_starts: int) -> dict[str, Any]:
    """The issue's test: bounds that exclude the unconstrained optimum; the bounded run's
    best must match or beat the best feasible one among ``free_starts`` unconstrained starts."""
    _, free = run(example(chain), free_starts)
    done = [r for r in free if r["objective"] is not None]
    best_free = min(r["objective"] for r in done)
    kept = [r["objective"] for r in done if feasible(chain, r["design"], given)]
    assert kept, "no unconstrained start ends within the bounds: the comparison needs one"
    filtered = min(kept)
    assert best_free < filtered * (1 - 1e-3)  # the bounds exclude the unconstrained optimum

    task, starts = run(example(chain) | {"options": {"bounds": given}}, bounded_starts)
    result = summarize(task, starts, 0.0)
    assert result["bounds"] == given
    assert result["solutions"]
    for sol in result["solutions"]:  # every returned solution's pivots lie inside them
        assert feasible(chain, sol["design"], given), sol["design"]
        assert sol["bounds"] == {"within": True, "violated": []}
    counted = sum(len(s["starts"]) for s in result["solutions"]) + result["starts"]["outside_bounds"]
    assert counted == bounded_starts - result["starts"]["failed"]
    best = result["best"]["objective"]
    assert best <= filtered * (1 + 1e-6), (best, filtered)
    # The reported objective is the design's own, without the penalty.
    again = evaluate(parse_evaluate({"chain": chain, "locations": example(chain)["locations"],
                                     "design": result["best"]["design"], "options": result["options"]}))
    assert abs(again["objective"] - best) <= 1e-9 * max(best, 1e-300)
    # The same bounds as a filter on the unconstrained starts: they are what the test compared.
    filt = summarize(prepare(parse_synthesis(example(chain) | {"starts": free_starts,
                                                               "options": {"bounds": given}})),
                     free, 0.0)
    assert filt["best"]["objective"] == pytest.approx(filtered, rel=1e-12)
    assert filt["starts"]["outside_bounds"] > 0
    return {"best_free": best_free, "filtered": filtered, "bounded": best,
            "outside": result["starts"]["outside_bounds"]}


# The unconstrained optimum of the paper's planar_rr task (0.00126) has its fixed pivot at
# (15.3, -12.3); the box cuts it off.
RR_BOUNDS: dict[str, Any] = {"fixed_pivot": {"box": [[0.0, -8.0], [14.0, 8.0]]},
                             "moving_pivot": {"circle": {"centre": [0.0, 0.0], "radius": 15.0}}}
# The paper's planar_4r task: the best of 16 unconstrained starts (0.0298, a rocker-crank) has
# a fixed pivot at (14.7, -0.3), outside this disc; two of the 16 end inside it.
R4_BOUNDS: dict[str, Any] = {"fixed_pivot": {"circle": {"centre": [6.0, -9.0], "radius": 9.5}}}
R4_FREE, R4_BOUNDED, R4_TRANSMISSION = 16, 8, 30.0
# The two best unconstrained spherical_rr solutions have fixed axes 66 and 36 deg from z.
SPHERICAL_BOUNDS: dict[str, Any] = {"fixed_axis": {"axis": [0.0, 0.0, 2.0], "half_angle_deg": 30.0},
                                    "moving_axis": {"axis": [1.0, 0.0, 0.0], "half_angle_deg": 60.0},
                                    "twist_deg": [20.0, 60.0]}


def test_bounded_planar_rr_matches_or_beats_256_filtered_unconstrained_starts() -> None:
    check_bounded_against_filtered("planar_rr", RR_BOUNDS, 256, 32)


def test_bounded_planar_4r_matches_or_beats_filtered_unconstrained_starts() -> None:
    """Fewer starts than the issue's 256 (a planar_4r start costs ~100 planar_rr starts)."""
    check_bounded_against_filtered("planar_4r", R4_BOUNDS, R4_FREE, R4_BOUNDED)


# -- the command line ----------------------------------------------------------------------------
def cli(body: dict[str, Any] | str) -> subprocess.CompletedProcess[str]:
    text = body if isinstance(body, str) else json.dumps(body)
    return subprocess.run([sys.executable, "-m", "service.cli", "solve", "-"], input=text,
                          capture_output=True, text=True, cwd=ROOT, timeout=300)


def test_motionsynth_solve_keeps_to_the_bounds_and_refuses_bad_ones() -> None:
    proc = cli(example("planar_rr") | {"starts": 4, "options": {"bounds": RR_BOUNDS}})
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result["bounds"] == RR_BOUNDS and "outside_bounds" in result["starts"]
    assert result["solutions"]
    assert all(feasible("planar_rr", s["design"], RR_BOUNDS) for s in result["solutions"])
    proc = cli(example("planar_rr") | {"options": {"bounds": {"link_length": [5, 2]}}})
    assert proc.returncode == 2 and "options.bounds.link_length" in proc.stderr
    assert "above the maximum" in proc.stderr and "Traceback" not in proc.stderr
    proc = cli(example("planar_rr") | {"options": {"bounds": {"min_transmission_angle_deg": 40}}})
    assert proc.returncode == 2 and "options.bounds.min_transmission_angle_deg" in proc.stderr


# -- the other bounds, checked on what solutions report ------------------------------------------
def angle_to_line_deg(v: list[float], axis: list[float]) -> float:
    """Angle between the line of ``v`` and ``axis`` (either sense), degrees in [0, 90]."""
    a, b = np.asarray(v, float), np.asarray(axis, float)
    c = abs(a @ b) / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(min(c, 1.0))))


def test_spherical_rr_axes_and_twist_keep_to_their_bounds() -> None:
    given = SPHERICAL_BOUNDS
    task, starts = run(example("spherical_rr") | {"options": {"bounds": given}}, 16)
    result = summarize(task, starts, 0.0)
    assert result["solutions"]
    for sol in result["solutions"]:
        d = sol["design"]
        for axis in ("fixed_axis", "moving_axis"):
            assert angle_to_line_deg(d[axis], given[axis]["axis"]) <= given[axis]["half_angle_deg"] + 1e-6
        lo, hi = given["twist_deg"]
        assert lo - 1e-6 <= d["link_angle_deg"] <= hi + 1e-6


def test_planar_4r_transmission_angle_bound_holds_over_the_simulated_motion() -> None:
    mu = R4_TRANSMISSION
    task, starts = run(example("planar_4r") | {"options": {"bounds": {"min_transmission_angle_deg": mu}}},
                       R4_BOUNDED)
    result = summarize(task, starts, 0.0)
    assert result["solutions"]
    for sol in result["solutions"]:
        angles = sol["defects"]["transmission_angle_deg"]
        assert mu - 1e-9 <= angles["min"] and angles["max"] <= 180 - mu + 1e-9


def test_order_acts_inside_the_optimisation(monkeypatch: pytest.MonkeyPatch) -> None:
    """require order on the paper's planar_rr task: with the crank-turn penalty fewer of 64
    starts end out of order than with the filter alone, and the best in order is as good."""
    body = example("planar_rr") | {"starts": 64, "options": {"require": ["order"]}}

    def outcome() -> tuple[int, float]:
        task = prepare(parse_synthesis(body))
        result = summarize(task, [run_start(task, i) for i in range(64)], 0.0)
        assert all(s["defects"]["order"] for s in result["solutions"])
        return result["starts"]["outside_requirements"], result["best"]["objective"]

    steered = outcome()
    original = bounds.constraints
    monkeypatch.setattr(bounds, "constraints", lambda task: (
        None if original(task) is None else
        bounds.Constraints([t for t in original(task).terms if t[0] != "order"], None)))
    filtered = outcome()
    assert steered[0] < filtered[0], (steered, filtered)
    assert steered[1] <= filtered[1] * (1 + 1e-9)


def test_spherical_4r_transmission_bound_beats_the_filter() -> None:
    """The shipped spherical_4r task: its unconstrained best has a transmission angle down to
    36.8 deg; with 45 required the bounded run beats the filtered unconstrained starts (8
    each), and every solution's simulated motion keeps within [45, 135] deg."""
    given = {"min_transmission_angle_deg": 45.0}
    _, free = run(example("spherical_4r"), 8)
    task, starts = run(example("spherical_4r") | {"options": {"bounds": given}}, 8)
    filtered = summarize(task, free, 0.0)
    result = summarize(task, starts, 0.0)
    assert filtered["starts"]["outside_bounds"] > 0 and result["solutions"]
    for sol in result["solutions"]:
        angles = sol["defects"]["transmission_angle_deg"]
        assert 45.0 - 1e-9 <= angles["min"] and angles["max"] <= 135.0 + 1e-9
    assert filtered["best"] is None or result["best"]["objective"] <= filtered["best"]["objective"] * (1 + 1e-9)


def test_bounds_are_in_the_users_frame_when_the_solver_centres_its_own() -> None:
    """``frame: centred`` moves the solver's origin to the locations' centroid and divides
    by the auto length; the bounds stay in the request's frame and units."""
    body = example("planar_rr") | {"options": {"bounds": RR_BOUNDS, "frame": "centred"}}
    task, starts = run(body, 12)
    assert task.centre is not None and task.length != 1.0
    result = summarize(task, starts, 0.0)
    assert result["solutions"]
    assert all(feasible("planar_rr", s["design"], RR_BOUNDS) for s in result["solutions"])
    assert any(abs(s["design"]["fixed_pivot"][0] - 14.0) < 0.05 for s in result["solutions"])  # on the edge


def test_spatial_cc_line_directions_keep_to_their_cone() -> None:
    """The shipped spatial_cc task (its own options kept): its unconstrained starts end with
    fixed lines 46.5 and 27.7 deg from z; with a 20 deg cone every solution's lies in it."""
    body = example("spatial_cc")
    given = {"fixed_axis": {"axis": [0.0, 0.0, 1.0], "half_angle_deg": 20.0}, "twist_deg": [10.0, 80.0]}
    body["options"] = body.get("options", {}) | {"bounds": given}
    task, starts = run(body, 4)
    result = summarize(task, starts, 0.0)
    assert result["solutions"]
    for sol in result["solutions"]:
        assert angle_to_line_deg(sol["design"]["fixed_line"]["direction"], [0, 0, 1]) <= 20.0 + 1e-6
        assert 10.0 - 1e-6 <= abs(sol["design"]["alpha_deg"]) <= 80.0 + 1e-6
