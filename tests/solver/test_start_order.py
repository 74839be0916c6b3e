"""Closed-chain start order: pool pairs each two like dyads once, driven from the better side,
and a spatial chain's seeds, then its pool pairs, then its lifted starts."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from solver.synthesis import starts
from solver.synthesis.multistart import prepare
from solver.synthesis.schema import parse_synthesis

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"

# Three dyads by hand: their fits alone, best second, then third, then first.
POOL = [(0.3, np.array([3.0])), (0.1, np.array([1.0])), (0.2, np.array([2.0]))]


def test_ordered_pairs_list_both_orders_best_combined_fit_first() -> None:
    assert starts.pairs(POOL) == [(1, 2), (2, 1), (0, 1), (1, 0), (0, 2), (2, 0)]


def test_unordered_pairs_list_each_two_once() -> None:
    out = starts.pairs(POOL, unordered=True)
    assert out == [(1, 2), (0, 1), (0, 2)]
    assert {frozenset(ab) for ab in starts.pairs(POOL)} == {frozenset(ab) for ab in out}


def test_a_driven_pool_pairs_every_dyad_with_every_one_whatever_the_order_flag() -> None:
    driven = [(0.05, np.array([9.0])), (0.4, np.array([8.0]))]
    both = [(1, 0), (2, 0), (0, 0), (1, 1), (2, 1), (0, 1)]
    assert starts.pairs(POOL, driven) == both
    assert starts.pairs(POOL, driven, unordered=True) == both


def _score_by_first_dyad(task: Any, params: np.ndarray, score: Any = None) -> tuple[float, int]:
    """A stand-in fit: the driving dyad's number, on branch -1 when it is odd."""
    return float(params[0]), -1 if int(params[0]) % 2 else 1


def test_an_unordered_pair_is_driven_from_the_side_that_fits_better(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(starts, "_better_branch", _score_by_first_dyad)
    params, branch = starts._pool_pair(None, POOL, None, 1, True)  # type: ignore[arg-type,misc]
    # pair (0, 1): dyads 3 and 1, of which 1 driving fits better (1 < 3)
    np.testing.assert_array_equal(params, [1.0, 3.0])
    assert branch == -1
    assert starts._pool_pair(None, POOL, None, 3, True) is None  # type: ignore[arg-type]


def test_ordered_pairs_keep_the_listed_order(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(starts, "_better_branch", _score_by_first_dyad)
    got = [starts._pool_pair(None, POOL, None, r, False) for r in range(7)]  # type: ignore[arg-type]
    assert [None if g is None else g[0].tolist() for g in got] == [
        [1.0, 2.0], [2.0, 1.0], [3.0, 1.0], [1.0, 3.0], [3.0, 2.0], [2.0, 3.0], None]


LIFTED = np.array([-1.0])


def _order(monkeypatch: pytest.MonkeyPatch, count: int) -> list[tuple[list[float], str]]:
    """Sources and designs of the first ``count`` starts of the 4C's example, its seeds, pool
    and lifted starts stood in by hand-made ones."""
    task = prepare(parse_synthesis(json.loads((EXAMPLES / "spatial_4c.json").read_text())))
    seeds = starts.Seeds([(np.array([10.0]), 1, "exact"), (np.array([11.0]), 1, "exact")])
    monkeypatch.setattr(starts, "task_seeds", lambda t: seeds)
    monkeypatch.setattr(starts, "dyad_pool", lambda t, run, second=False: POOL)
    monkeypatch.setattr(starts, "_better_branch", _score_by_first_dyad)
    monkeypatch.setattr(starts, "_start_from_indicatrix", lambda t, i, ind, run: (LIFTED, 1))
    out = []
    for i in range(count):
        params, _, source = starts.start_with_source(task, i, run_start=lambda t, i: {})
        out.append((params.tolist(), source))
    return out


def test_a_spatial_chain_starts_from_seeds_then_pool_pairs_then_lifted_starts(
        monkeypatch: pytest.MonkeyPatch) -> None:
    assert _order(monkeypatch, 7) == [
        ([10.0], "exact"), ([11.0], "exact"),
        ([1.0, 2.0], "random"), ([1.0, 3.0], "random"), ([2.0, 3.0], "random"),
        ([-1.0], "random"), ([-1.0], "random")]


def test_a_spatial_chain_pairs_in_both_orders_when_told(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(starts, "UNORDERED_PAIRS", False)
    assert [p for p, _ in _order(monkeypatch, 5)] == [[10.0], [11.0], [1.0, 2.0], [2.0, 1.0], [3.0, 1.0]]


def test_a_spatial_chain_takes_only_the_first_pairs_it_is_told(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(starts, "LIFTED_AFTER_PAIRS", 1)
    assert [p for p, _ in _order(monkeypatch, 5)] == [[10.0], [11.0], [1.0, 2.0], [-1.0], [-1.0]]
    monkeypatch.setattr(starts, "LIFTED_AFTER_PAIRS", 0)
    assert [p for p, _ in _order(monkeypatch, 4)] == [[10.0], [11.0], [-1.0], [-1.0]]
