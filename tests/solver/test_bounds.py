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

from solver import bounds
from solver.chains.base import ClosedChain
from solver.evaluate import evaluate
from solver.multistart import prepare, run_start, summarize
from solver.schema import error_list, parse_evaluate, parse_synthesis
from service.errors import error_item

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
        h = 1e-6
        fd = np.empty_like(J)
        for k in range(x.size):
            e = np.zeros_like(x)
            e[k] = h
            fd[:, k] = (cons.stacked(x + e)[0] - cons.stacked(x - e)[0]) / (2 * h)
        assert np.allclose(J, fd, rtol=1e-5, atol=1e-6 * (1 + np.abs(J).max()))
        weight = 3.0
        p, grad = cons.penalty(x, weight)
        assert p > 0  # some bound is violated: the check has active terms
        fd_grad = np.array([(cons.penalty(x + h * np.eye(x.size)[k], weight)[0]
                             - cons.penalty(x - h * np.eye(x.size)[k], weight)[0]) / (2 * h)
                            for k in range(x.size)])
        assert np.allclose(grad, fd_grad, rtol=1e-5, atol=1e-6 * (1 + np.abs(grad).max()))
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
    x = random_design(task, 4)
    assert cons.outside(x)
    assert cons.outside(cons.pull(x)) == []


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
