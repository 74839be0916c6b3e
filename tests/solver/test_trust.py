"""Issue 10's guarantees: reported objectives are their designs', the search is unit-free,
frames behave as the metric says, and closed chains know their circuits exactly."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from solver.chains import CHAINS
from solver.synthesis.evaluate import evaluate
from solver.synthesis.multistart import solve
from solver.synthesis.schema import parse_evaluate, parse_synthesis

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"

PAPER_OPTIMUM = {"u": [15.28, -12.30], "v": [-10.05, -6.46], "a": 26.40}
"""The unscaled paper task's best dyad (README), rounded to two decimals."""


def example(chain: str) -> dict[str, Any]:
    body: dict[str, Any] = json.loads((EXAMPLES / f"{chain}.json").read_text())
    body.pop("initial_guesses", None)
    return body


def reevaluate(body: dict[str, Any], result: dict[str, Any], design: dict[str, Any]) -> float:
    """``evaluate`` of a reported design with the result's options, as a user would call it."""
    request = {"chain": body["chain"], "locations": body["locations"], "design": design,
               "options": result["options"]}
    return float(evaluate(parse_evaluate(json.loads(json.dumps(request))))["objective"])


@pytest.mark.parametrize("chain", list(CHAINS))
def test_every_reported_objective_is_its_designs(chain: str) -> None:
    body = example(chain) | {"starts": 3, "seed": 5}
    body["options"] = {"max_iterations": 25}
    result = solve(parse_synthesis(body))
    assert result["solutions"]
    for sol in result["solutions"]:
        again = reevaluate(body, result, sol["design"])
        assert again == pytest.approx(sol["objective"], rel=1e-9, abs=1e-300)
        per_location = sum(row["squared_distance"] for row in sol["locations"])
        assert per_location == pytest.approx(sol["objective"], rel=1e-12)


def test_reported_objective_survives_the_centred_frame() -> None:
    body = example("spatial_cc") | {"starts": 2, "seed": 1}
    for loc in body["locations"]:
        loc["translation"] = [t + 500.0 for t in loc["translation"]]
    body["options"] = {"frame": "centred", "max_iterations": 25}
    result = solve(parse_synthesis(body))
    assert result["options"]["frame"] == "centred"
    best = result["best"]
    assert reevaluate(body, result, best["design"]) == pytest.approx(best["objective"], rel=1e-9)


def scaled_paper(k: float) -> dict[str, Any]:
    body = example("planar_rr") | {"starts": 32, "seed": 0}
    for loc in body["locations"]:
        loc["x"] *= k
        loc["y"] *= k
    return body


def reach(result: dict[str, Any]) -> float:
    return float(result["starts"]["reached_best"] / result["starts"]["total"])


def test_search_is_unit_free_on_the_scaled_paper_task() -> None:
    plain = solve(parse_synthesis(scaled_paper(1.0)))
    assert plain["best"]["objective"] < 1.2614e-3
    for k in (1000.0, 0.001):
        body = scaled_paper(k)
        result = solve(parse_synthesis(body))
        # The metric is the default one (length 1): its optimum, not the unscaled one's.
        scaled_optimum = {key: [v * k for v in val] if isinstance(val, list) else val * k
                          for key, val in PAPER_OPTIMUM.items()}
        benchmark = evaluate(parse_evaluate({"chain": "planar_rr", "locations": body["locations"],
                                             "design": scaled_optimum}))["objective"]
        assert result["best"]["objective"] <= benchmark * (1 + 1e-6), k
        assert reach(result) >= 0.4 * reach(plain), (k, reach(result), reach(plain))
    # x1000 with the length that undoes the scale is the unscaled task exactly.
    same = solve(parse_synthesis(scaled_paper(1000.0) | {"options": {"characteristic_length": 1000.0}}))
    assert same["best"]["objective"] == pytest.approx(plain["best"]["objective"], rel=1e-9)


def moved(body: dict[str, Any], shift: np.ndarray, turn_deg: float = 0.0) -> dict[str, Any]:
    """The planar locations seen from a world frame moved by ``shift`` and turned about the
    origin by ``turn_deg``."""
    c, s = np.cos(np.radians(turn_deg)), np.sin(np.radians(turn_deg))
    out = json.loads(json.dumps(body))
    for loc in out["locations"]:
        x, y = loc["x"], loc["y"]
        loc["x"], loc["y"] = c * x - s * y + shift[0], s * x + c * y + shift[1]
        loc["theta_deg"] += turn_deg
    return out


def test_rotating_the_world_changes_nothing_moving_it_does() -> None:
    body = {k: v for k, v in example("planar_rr").items() if k in ("chain", "locations")}
    design = PAPER_OPTIMUM
    f0 = evaluate(parse_evaluate({**body, "design": design}))["objective"]
    turned = moved(body, np.zeros(2), 30.0)
    c, s = np.cos(np.radians(30.0)), np.sin(np.radians(30.0))
    u = design["u"]
    turned_design = {"u": [c * u[0] - s * u[1], s * u[0] + c * u[1]], "v": design["v"], "a": design["a"]}
    assert evaluate(parse_evaluate({**turned, "design": turned_design}))["objective"] == pytest.approx(f0, rel=1e-9)
    shifted = moved(body, np.array([100.0, -40.0]))
    shifted_design = {"u": [u[0] + 100.0, u[1] - 40.0], "v": design["v"], "a": design["a"]}
    out = evaluate(parse_evaluate({**shifted, "design": shifted_design}))
    assert out["objective"] != pytest.approx(f0, rel=1e-3)  # the metric depends on the origin
    assert any("frame" in w for w in out["warnings"])
    centred = {"frame": "centred"}
    a = evaluate(parse_evaluate({**body, "design": design, "options": centred}))
    b = evaluate(parse_evaluate({**shifted, "design": shifted_design, "options": centred}))
    assert b["objective"] == pytest.approx(a["objective"], rel=1e-9)  # not in the centred frame
    assert not b["warnings"]


def test_centred_synthesis_is_translation_invariant_and_in_the_users_frame() -> None:
    body = example("planar_rr") | {"starts": 6, "seed": 2, "options": {"frame": "centred"}}
    shift = np.array([250.0, 75.0])
    a = solve(parse_synthesis(body))
    b = solve(parse_synthesis(moved(body, shift)))
    assert b["best"]["objective"] == pytest.approx(a["best"]["objective"], rel=1e-6)
    assert np.allclose(np.array(b["best"]["design"]["fixed_pivot"]) - shift,
                       a["best"]["design"]["fixed_pivot"], atol=1e-5)
    assert b["options"]["characteristic_length"] == pytest.approx(a["options"]["characteristic_length"])
    assert a["options"]["frame"] == "centred" and not b["warnings"]


def test_far_task_in_the_given_frame_is_warned_about() -> None:
    body = moved(example("planar_rr"), np.array([500.0, 0.0])) | {"starts": 1}
    result = solve(parse_synthesis(body))
    assert result["warnings"] and "options.frame" in result["warnings"][0]


@pytest.mark.parametrize("chain_name", ["planar_4r", "spherical_4r", "spatial_4c"])
def test_assembly_arcs_are_exact(chain_name: str) -> None:
    """Arc ends are where a fine crank sweep changes assemblability, however narrow a gap."""
    chain = CHAINS[chain_name]
    body = example(chain_name) | {"starts": 1}
    from solver.synthesis.multistart import prepare

    task = prepare(parse_synthesis(body))
    rng = np.random.default_rng(3)
    theta = np.linspace(0, 2 * np.pi, 200_000, endpoint=False)
    checked = 0
    for _ in range(40):
        params = np.concatenate([chain.family.sample_dyad(rng, task.q) for _ in range(2)])
        man = chain.manifold(params, 1)
        ends, _ = chain.circuit_arcs(man)
        x = np.zeros((theta.size, chain.n_joints))
        x[:, 0] = theta
        _, valid = chain.open_joints(man, x)
        flips = theta[np.flatnonzero(valid != np.roll(valid, 1))]
        arcs_valid = chain.arc_of(man, theta) >= 0
        # Away from the ends (within a sweep step) the arcs and the sweep agree.
        near_end = np.min(np.abs(np.angle(np.exp(1j * (theta[:, None] - np.r_[ends, flips][None, :])))),
                          axis=1) < 1e-4 if ends.size + flips.size else np.zeros(theta.size, bool)
        assert np.array_equal(arcs_valid[~near_end], valid[~near_end])
        assert ends.size == flips.size
        checked += ends.size
    assert checked > 0
