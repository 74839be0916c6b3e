"""The outer loop: BFGS as steps that a Python driver and a compiled one share."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from solver import jit
from solver.chains import CHAINS
from solver.descent.bfgs import bfgs
from solver.errors import Cancelled
from solver.synthesis import defects
from solver.synthesis.multistart import RUNAWAY_SIZE, run_start
from solver.synthesis.schema import parse_synthesis
from solver.synthesis.starts import start_with_source
from solver.synthesis.task import Problem, prepare

ROOT = Path(__file__).resolve().parents[2]


def _rosenbrock(x: np.ndarray) -> tuple[float, np.ndarray]:
    f = float(np.sum(100 * (x[1:] - x[:-1] ** 2) ** 2 + (1 - x[:-1]) ** 2))
    g = np.zeros_like(x)
    g[:-1] = -400 * x[:-1] * (x[1:] - x[:-1] ** 2) - 2 * (1 - x[:-1])
    g[1:] += 200 * (x[1:] - x[:-1] ** 2)
    return f, g


def test_bfgs_finds_the_minimum_of_rosenbrocks_valley() -> None:
    rng = np.random.default_rng(3)
    for _ in range(5):  # two dimensions: the one minimum is (1, 1)
        out = bfgs(_rosenbrock, rng.normal(size=2))
        assert out.converged
        assert np.abs(out.x - 1).max() < 1e-6
        assert len(out.trace) == out.iterations + 1
        assert out.trace[-1] == out.f and all(b <= a for a, b in zip(out.trace, out.trace[1:]))
        assert out.evaluations >= out.iterations + 1


def test_bfgs_backs_away_from_an_infeasible_step() -> None:
    """f = inf beyond x = 0.5: the line search shortens the step and the descent stops at
    the wall's foot, not at the unconstrained minimum x = 1."""

    def walled(x: np.ndarray) -> tuple[float, np.ndarray]:
        if x[0] > 0.5:
            return np.inf, np.zeros(1)
        return float((x[0] - 1) ** 2), 2 * (x - 1)

    out = bfgs(walled, np.array([-3.0]))
    assert np.isfinite(out.f) and 0.45 < out.x[0] <= 0.5


def test_runaway_is_asked_only_beyond_its_bound() -> None:
    asked: list[float] = []

    def runaway(x: np.ndarray) -> bool:
        asked.append(float(np.abs(x).max()))
        return float(np.abs(x).max()) > 3.0

    # f = -x falls for ever: the descent runs off and stops once runaway says so
    out = bfgs(lambda x: (float(-x[0]), np.array([-1.0])), np.array([0.0]), 500,
               runaway=runaway, runaway_bound=2.0)
    assert not out.converged and out.x[0] > 3.0
    assert asked and min(asked) > 2.0


def _example(chain_name: str, starts: int):
    body = json.loads((ROOT / "examples" / f"{chain_name}.json").read_text())
    return prepare(parse_synthesis(body | {"starts": starts}))


@pytest.mark.skipif(not jit.COMPILED, reason="numba is not installed")
@pytest.mark.parametrize("chain_name", sorted(n for n, c in CHAINS.items() if getattr(c.kernels, "descent", None)))
def test_the_compiled_loop_takes_the_python_drivers_steps(chain_name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """A chain's whole outer loop runs compiled (``Problem.descend``, open chains and the
    4R); its starts are those of :func:`solver.descent.bfgs.bfgs` driving the same
    objective, bit for bit, the stale-basin rounds included."""
    task = _example(chain_name, 12)
    compiled = [run_start(task, i) for i in range(task.total_starts)]
    monkeypatch.setattr(jit, "LOOP_ENABLED", False)
    python = [run_start(task, i) for i in range(task.total_starts)]
    keys = ("objective", "params", "trace", "iterations", "evaluations", "converged", "nearest")
    for a, b in zip(compiled, python):
        assert {k: a[k] for k in keys} == {k: b[k] for k in keys}


@pytest.mark.skipif(not jit.COMPILED, reason="numba is not installed")
def test_the_compiled_loop_leaves_the_problems_points_as_fun_grad_would() -> None:
    """After a compiled descent, the problem's warm points are its last evaluation's and
    its best ones the least evaluation's: the next round's warm start is unchanged."""
    task = _example("planar_rr", 4)
    params, branch, _ = start_with_source(task, 1, run_start)
    problem = Problem(task, branch)
    problem.gauss_newton_inverse(params)
    out = problem.descend(params, 50)
    assert np.isfinite(out.f)
    assert problem.best.objective <= problem.warm.objective * (1 + 1e-12)
    assert problem.best.objective == pytest.approx(out.f, rel=1e-12)
    f_next, _ = problem.fun_grad(out.x)  # from those points: the same basin
    assert f_next == pytest.approx(out.f, rel=1e-9)


@pytest.mark.skipif(not jit.COMPILED, reason="numba is not installed")
def test_a_compiled_descent_can_be_cancelled() -> None:
    task = _example("spatial_cc", 2)
    params, branch, _ = start_with_source(task, 0, run_start)
    with pytest.raises(Cancelled):
        Problem(task, branch).descend(params, 50, should_stop=lambda: True)


@pytest.mark.skipif(not jit.COMPILED, reason="numba is not installed")
def test_a_compiled_descent_towards_a_slider_stops_as_the_python_one(monkeypatch: pytest.MonkeyPatch) -> None:
    """Locations along a straight line: the best RR dyad's pivot lies at infinity, descents
    run away, and the compiled loop hands every iterate past the bound to the runaway test,
    as the Python driver does."""
    rng = np.random.default_rng(0)
    locations = [{"x": float(i), "y": float(1e-3 * rng.normal()), "theta_deg": 0.0} for i in range(8)]
    task = prepare(parse_synthesis({"chain": "planar_rr", "locations": locations, "starts": 8}))
    compiled = [run_start(task, i) for i in range(8)]
    monkeypatch.setattr(jit, "LOOP_ENABLED", False)
    python = [run_start(task, i) for i in range(8)]
    keys = ("objective", "params", "trace", "iterations", "evaluations", "converged")
    assert [{k: r[k] for k in keys} for r in compiled] == [{k: r[k] for k in keys} for r in python]
    limit = RUNAWAY_SIZE * task.spread
    ran_away = [r for r in compiled if not r["converged"] and r["iterations"] < task.max_iterations
                and defects.reach(task.chain, task.centroid, np.array(r["params"])) > limit]
    assert ran_away
