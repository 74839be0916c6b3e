"""Spatial seeds by transference: the best objective and the reach rate, before and after.

"Before" is ``options.starts_from: ["random"]`` (what the default ran before spatial chains
had exact seeds); "after" is the default ``["exact", "random"]``, the same number of starts,
in this process.

- ``spatial_cc``: ten noisy 15-location tasks of hand-built CC dyads whose lines pass tens of
  units from the origin (``tests.solver.test_spatial_seeds.far_cc_task``), each run with the
  default 32 starts; printed: the generator's objective, each run's best, whether it beats
  (or equals) the generator, and how many starts reached the best of both runs.
- ``spatial_4c``: ``examples/spatial_4c.json`` and a noisy 12-location task of a known 4C
  (``tests.solver.test_spatial``'s generator), 32 starts each; printed: the best of both runs
  and how many starts of each reached it (within 1%), and the seconds per start.

    python bench/spatial_seeds_bench.py [--tasks 10] [--starts 32]
"""

from __future__ import annotations

from common import time_to_best  # first: it pins one core before numpy loads

# isort: split

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from solver.synthesis.evaluate import evaluate  # noqa: E402
from solver.synthesis.multistart import prepare, run_start  # noqa: E402
from solver.synthesis.schema import parse_evaluate, parse_synthesis  # noqa: E402
from tests.solver.chain_checks import locations_from_points, motion  # noqa: E402
from tests.solver.test_spatial import SPATIAL_4C, noisy, random_linkage  # noqa: E402
from tests.solver.test_spatial_seeds import far_cc_task  # noqa: E402

REACH = 0.01
RUNS = {"before": ["random"], "after": ["exact", "random"]}


def objectives(body: dict[str, Any], starts_from: list[str], starts: int) -> tuple[np.ndarray, float]:
    """Every start's objective (inf where it failed) and the mean seconds a start."""
    task = prepare(parse_synthesis(body | {"starts": starts,
                                           "options": body.get("options", {}) | {"starts_from": starts_from}}))
    t0 = time.perf_counter()
    out = [run_start(task, i)["objective"] for i in range(starts)]
    return np.array([np.inf if f is None else f for f in out]), (time.perf_counter() - t0) / starts


def compare(name: str, body: dict[str, Any], starts: int, generator: float | None = None) -> None:
    runs = {k: objectives(body, v, starts) for k, v in RUNS.items()}
    best = min(f.min() for f, _ in runs.values())
    cells = []
    for k, (f, sec) in runs.items():
        reached = int((f <= best * (1 + REACH) + 1e-15).sum())
        beats = "" if generator is None else (" beats gen" if f.min() <= generator * (1 + 1e-9) else " WORSE than gen")
        cells.append(f"{k}: best {f.min():.4g}{beats}, reached {reached}/{starts}, {sec:.2f} s/start, "
                     f"99% in {time_to_best(sec, reached / starts):.1f} s")
    gen = "" if generator is None else f"gen {generator:.4g}  "
    print(f"{name:22s} {gen}" + "  |  ".join(cells), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tasks", type=int, default=10)
    ap.add_argument("--starts", type=int, default=32)
    args = ap.parse_args()
    for seed in range(args.tasks):
        locs, design = far_cc_task(seed)
        gen = evaluate(parse_evaluate({"chain": "spatial_cc", "locations": locs, "design": design}))["objective"]
        compare(f"spatial_cc far #{seed}", {"chain": "spatial_cc", "locations": locs}, args.starts, gen)
    compare("spatial_4c example", json.loads((ROOT / "examples/spatial_4c.json").read_text()), args.starts)
    rng = np.random.default_rng(3)
    params, branch = random_linkage(rng)
    joints = np.column_stack([np.sort(rng.uniform(0, 2 * np.pi, 12)), rng.normal(0, 1, 12)])
    locs = locations_from_points(noisy(motion(SPATIAL_4C, params, branch, joints), rng))
    compare("spatial_4c noisy 12", {"chain": "spatial_4c", "locations": locs}, args.starts)


if __name__ == "__main__":
    main()
