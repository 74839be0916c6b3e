"""What the starts of a task compute once (exact seeds, a closed chain's dyad pool), carried
between processes as JSON (solver.synthesis.starts.shared_state): a farmed chunk runs in a fresh fork."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from solver.synthesis import starts
from solver.synthesis.multistart import prepare, run_start
from solver.synthesis.schema import parse_synthesis

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("chain_name", ["planar_rr", "planar_4r"])
def test_an_adopted_state_gives_the_same_starts(chain_name: str) -> None:
    body = json.loads((ROOT / f"examples/{chain_name}.json").read_text())
    task = prepare(parse_synthesis(body))
    # a seeded start and a random (closed: paired from the pool) one
    indices = (0, len(starts.task_seeds(task).starts) + 4)
    first = [run_start(task, i) for i in indices]
    state = json.loads(json.dumps(starts.shared_state(task)))
    assert starts.shared_parts(task) == (True, chain_name == "planar_4r")
    starts._SEEDS.clear()
    starts._POOLS.clear()
    assert starts.shared_parts(task) == (False, False)
    starts.adopt_shared_state(task, state)
    assert starts.shared_parts(task) == (True, chain_name == "planar_4r")
    again = [run_start(task, i) for i in indices]
    for a, b in zip(first, again):
        assert (a["objective"], a["params"], a["source"]) == (b["objective"], b["params"], b["source"])


def test_a_state_of_another_task_is_ignored() -> None:
    body = json.loads((ROOT / "examples/planar_rr.json").read_text())
    task = prepare(parse_synthesis(body))
    run_start(task, 0)
    state = starts.shared_state(task)
    other = prepare(parse_synthesis(dict(body, seed=body.get("seed", 0) + 1)))
    starts._SEEDS.clear()
    starts.adopt_shared_state(other, state)
    assert starts.shared_state(other) is None


def test_adopted_states_are_kept_for_the_latest_tasks_only() -> None:
    """A worker runs chunks of many syntheses in one process: what it adopts for each must
    not pile up (the oldest go, as for the seeds and pools it computes)."""
    body = json.loads((ROOT / "examples/planar_4r.json").read_text())
    task = prepare(parse_synthesis(body))
    run_start(task, 0)
    state = starts.shared_state(task)
    assert state is not None
    starts._SEEDS.clear()
    starts._POOLS.clear()
    tasks = []
    for seed in range(3 * starts._KEPT):
        other = prepare(parse_synthesis(dict(body, seed=seed + 1)))
        # The same parts under each task's own key: one state for each of many tasks.
        moved = dict(state, key=starts._task_key(other))
        starts.adopt_shared_state(other, json.loads(json.dumps(moved)))
        tasks.append(other)
    assert len(starts._SEEDS) == len(starts._POOLS) == starts._KEPT
    assert starts.shared_parts(tasks[-1]) == (True, True)
    assert starts.shared_parts(tasks[0]) == (False, False)
