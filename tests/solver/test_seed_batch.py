"""The batched exact seeds (solver.chains.rotary.burmester ``*_many``) against the code they
replaced, kept verbatim in tests/solver/burmester_reference.py: the same dyads, in the same
count and order, bit for bit (every batched LAPACK/FFT call runs the same kernel per matrix
or row as the one-problem calls did)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from solver.algebra import matrix_from_quaternion
from solver.chains.planar.family import PlanarFamily
from solver.chains.rotary import burmester
from solver.chains.spherical.family import SphericalFamily
from solver.synthesis import starts
from solver.synthesis.schema import parse_synthesis
from solver.synthesis.task import prepare
from tests.solver import burmester_reference as reference

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
CHAINS = ["planar_rr", "planar_4r", "spherical_rr", "spherical_4r", "spatial_cc", "spatial_4c"]


def _task(chain: str):
    return prepare(parse_synthesis(json.loads((EXAMPLES / f"{chain}.json").read_text()) | {"starts": 1}))


def _subsets(task) -> list[list[int]]:
    n = len(task.q)
    return starts.seed_subsets(n, starts.FOUR_R_SEED_SUBSETS) if starts._four_r(task) else starts.spread_subsets(n)


def _reference_dyads(fam, q: np.ndarray, subset: list[int]) -> list[np.ndarray]:
    """The family's exact dyads of one subset by the reference algebra."""
    if isinstance(fam, PlanarFamily):
        return reference.planar_rr_dyads(*fam.poses(q[subset]))
    return [fam.dyad_params(s, w, a) for s, w, a in reference.spherical_rr_dyads(matrix_from_quaternion(q[subset, :4]))]


def _same(new: list[np.ndarray], old: list[np.ndarray]) -> None:
    assert len(new) == len(old)
    for a, b in zip(new, old):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("chain", ["planar_rr", "planar_4r", "spherical_rr", "spherical_4r"])
def test_batched_exact_dyads_are_the_reference_ones_on_the_examples(chain):
    task = _task(chain)
    fam, subsets = task.chain.family, _subsets(task)
    batched = fam.seed_dyads_many("exact", task.q, subsets)
    assert sum(map(len, batched)) > 0
    for subset, new in zip(subsets, batched):
        _same(new, _reference_dyads(fam, task.q, subset))


@pytest.mark.parametrize("seed", range(4))
def test_batched_bilinear_solutions_are_the_reference_ones_on_random_locations(seed):
    rng = np.random.default_rng(seed)
    t = rng.uniform(-1.5, 1.5, (12, 5))
    R = np.stack([np.stack([np.cos(t), -np.sin(t)], -1), np.stack([np.sin(t), np.cos(t)], -1)], -2)
    origin = rng.normal(size=(12, 5, 2)) * rng.uniform(0.1, 10)
    B = burmester.planar_forms(origin.reshape(-1, 2), R.reshape(-1, 2, 2)).reshape(12, 5, 3, 3)
    Rs = matrix_from_quaternion(rng.normal(size=(60, 4)) / 1.0).reshape(12, 5, 3, 3)
    for forms in (B, Rs):
        for new, Bs in zip(burmester.bilinear_solutions_many(forms), forms):
            old = reference.bilinear_solutions(Bs)
            assert len(new) == len(old)
            for (xn, yn), (xo, yo) in zip(new, old):
                np.testing.assert_array_equal(np.concatenate([xn, yn]), np.concatenate([xo, yo]))


def test_roots_many_are_numpy_roots():
    rng = np.random.default_rng(1)
    polys = [rng.normal(size=n) + 1j * rng.normal(size=n) for n in (10, 10, 4, 1, 2)]
    polys += [np.array([0, 0, 1.0, 2.0, 0, 0], dtype=complex), np.zeros(3, dtype=complex)]
    for p, r in zip(polys, burmester._roots_many(polys)):
        np.testing.assert_array_equal(r, np.roots(p))


@pytest.mark.parametrize("chain", CHAINS)
def test_task_seeds_are_the_reference_ones(chain, monkeypatch: pytest.MonkeyPatch):
    """The whole of task_seeds (ranking, pairing) with the batched algebra and with the
    reference algebra one subset at a time."""
    task = _task(chain)
    starts._SEEDS.clear()
    new = starts.task_seeds(task)
    monkeypatch.delattr(PlanarFamily, "seed_dyads_many")
    monkeypatch.delattr(SphericalFamily, "seed_dyads_many")
    monkeypatch.setattr("solver.chains.planar.family.planar_rr_dyads", reference.planar_rr_dyads)
    monkeypatch.setattr("solver.chains.spherical.family.spherical_rr_dyads", reference.spherical_rr_dyads)
    monkeypatch.setattr("solver.chains.spatial.family.spherical_rr_dyads", reference.spherical_rr_dyads)
    starts._SEEDS.clear()
    old = starts.task_seeds(task)
    starts._SEEDS.clear()
    assert new.subsets == old.subsets
    assert [(b, s) for _, b, s in new.starts] == [(b, s) for _, b, s in old.starts]
    _same([p for p, _, _ in new.starts], [p for p, _, _ in old.starts])
