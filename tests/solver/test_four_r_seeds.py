"""The 4R's exact seeds: more subsets of five, and their compiled cold scoring."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solver.chains.planar.family import PLANAR_4R
from solver.chains.spherical.family import SPHERICAL_4R
from solver.synthesis import starts
from solver.synthesis.task import Problem, from_user
from tests.solver import test_spherical
from tests.solver.chain_checks import full_turn_linkage, locations_from_points, motion, task_for


def _planar_dyad(rng: np.random.Generator) -> np.ndarray:
    """A planar RR dyad: fixed pivot, moving pivot (x, y each) and crank length."""
    return np.array([*rng.uniform(-2, 2, 2), *rng.uniform(-2, 2, 2), rng.uniform(0.5, 2.0)])


def _linkage(chain, rng: np.random.Generator) -> tuple[np.ndarray, int]:
    if chain is SPHERICAL_4R:
        return test_spherical.random_linkage(rng)
    return full_turn_linkage(PLANAR_4R, rng, _planar_dyad, lambda r: r.uniform(0, 2 * np.pi, 2))


def _known_task(chain, seed: int, n: int = 10):
    """A task of ``n`` locations on the motion of a full-turn 4R, and that 4R."""
    rng = np.random.default_rng(seed)
    params, branch = _linkage(chain, rng)
    crank = np.sort(rng.uniform(0, 2 * np.pi, n))
    joints = np.zeros((n, chain.n_joints))
    joints[:, 0] = crank
    D = motion(chain, params, branch, joints)
    locations = chain.family.locations(D, 1.0) if chain is PLANAR_4R else locations_from_points(D)
    task = task_for(chain, locations, 4)
    return task, from_user(task, params, branch)[0], branch


@pytest.mark.parametrize("n", [5, 6, 7, 10, 40])
def test_seed_subsets_are_distinct_fives_that_extend_the_spread_ones(n: int) -> None:
    subsets = starts.seed_subsets(n, 24)
    assert len(subsets) == min(24, math.comb(n, 5))
    assert len({tuple(s) for s in subsets}) == len(subsets)
    assert all(len(s) == 5 and s == sorted(s) and 0 <= s[0] and s[-1] < n for s in subsets)
    spread = starts.spread_subsets(n, 24)
    assert subsets[: len(spread)] == spread
    assert starts.seed_subsets(n, 24) == subsets  # a function of n alone: farmed chunks agree


@pytest.mark.parametrize("chain", [PLANAR_4R, SPHERICAL_4R], ids=lambda c: c.name)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cold_compiled_score_is_the_objective(chain, seed: int) -> None:
    """The scorer that ranks 4R seeds is the task's objective: zero at the 4R that made
    the locations, and Problem.fun's (a fresh, numpy search) to rounding at designs
    near it, on either branch."""
    task, params, branch = _known_task(chain, seed)
    score = starts._branch_scorer(task)
    assert score(params, branch) < 1e-20
    rng = np.random.default_rng(seed + 10)
    compared = 0
    for _ in range(12):
        p = params + rng.normal(0.0, 0.05, params.shape)
        for b in (1, -1):
            expected = Problem(task, b).fun(p)
            got = score(p, b)
            assert np.isfinite(got) == np.isfinite(expected)
            if np.isfinite(expected):
                compared += 1
                assert got == pytest.approx(expected, rel=1e-9, abs=1e-15)
    assert compared >= 6


@pytest.mark.parametrize("chain", [PLANAR_4R, SPHERICAL_4R], ids=lambda c: c.name)
def test_four_r_seeds_come_from_more_subsets_and_one_is_exact(chain) -> None:
    """Ten locations of a known 4R: its seeds come from FOUR_R_SEED_SUBSETS subsets of
    five, ranked by the objective, and the best passes every location (the subsets'
    five-location four-bars include the 4R itself)."""
    task = _known_task(chain, 3)[0]
    seeds = starts.task_seeds(task)
    assert [s["locations"] for s in seeds.subsets] == starts.seed_subsets(10, starts.FOUR_R_SEED_SUBSETS)
    assert 0 < len(seeds.starts) <= starts.FOUR_R_SEED_STARTS
    objectives = np.array([Problem(task, b).fun(p) for p, b, _ in seeds.starts])
    assert np.all(np.diff(objectives) >= -1e-12 * (1 + objectives[:-1]))
    assert objectives[0] < 1e-18
