"""A slider four-bar's pooled starts: a pool crank with a slider dyad fitted for the start
(solver.synthesis.starts.SLIDER_POOL), the same start whatever else the process has run."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from solver.synthesis import starts
from solver.synthesis.multistart import prepare, run_start
from solver.synthesis.schema import parse_synthesis

ROOT = Path(__file__).resolve().parents[2]


def task_of(chain: str) -> Any:
    body = json.loads((ROOT / "examples/planar_rrrp.json").read_text()) | {"chain": chain, "starts": 12}
    return prepare(parse_synthesis(body))


@pytest.mark.parametrize("chain", ["planar_rrrp", "planar_rrpr"])
def test_a_pooled_slider_start_depends_only_on_the_task_and_its_index(chain: str) -> None:
    task = task_of(chain)
    first = len(starts.task_seeds(task).starts)
    indices = (first + 2, first)  # two pooled starts, run out of order
    starts._POOLS.clear()
    alone = [run_start(task, i) for i in indices]
    state = json.loads(json.dumps(starts.shared_state(task)))
    # A farmed chunk: a fresh process that adopts the state, running the starts the other way round.
    starts._SEEDS.clear()
    starts._POOLS.clear()
    starts.adopt_shared_state(task, state)
    assert starts.shared_parts(task) == (True, True)  # the crank pool is all a start needs
    again = [run_start(task, i) for i in reversed(indices)][::-1]
    for a, b in zip(alone, again):
        assert a["source"] == b["source"] == "random"
        assert (a["objective"], a["params"], a["branch"]) == (b["objective"], b["params"], b["branch"])
    # No slider pool was built: the slider of each start is fitted for it.
    slider_key = starts._pool_key(task, task.chain.dyad2)
    assert slider_key not in starts._POOLS


def test_a_pooled_slider_start_takes_a_pool_crank_and_its_own_slider() -> None:
    task = task_of("planar_rrrp")
    first = len(starts.task_seeds(task).starts)
    pool = starts.dyad_pool(task, run_start)
    assert pool
    cranks = [p for _, p in pool]
    sliders = []
    for i in range(first, first + 3):
        params, _, source = starts.start_with_source(task, i, run_start)
        assert source == "random"
        assert any(np.array_equal(params[:5], c) for c in cranks)
        sliders.append(params[5:])
    assert len({tuple(s) for s in sliders}) == 3  # a new slider each start, not a pool's one
