"""Exact-seeded against random starts, on the shipped examples (examples/<chain>.json).

Per chain, the same task runs under each ``options.starts_from``:

- ``random``: the chain's random starts only (for a 4R: pairs from a pool of 16 random
  dyad fits);
- ``exact,random``: the exact five-location seeds first (solver.chains.rotary.burmester on a few subsets
  spread over the task; for a 4R, pairs of two exact dyads of one subset), random starts
  after them;
- ``algebraic...`` (planar chains): the dyads of the pencil of constraint quadrics fitted
  to all locations by one SVD (Ge et al. 2017; pairs of them for a 4R), alone, before
  random starts, and before the exact seeds;
- ``exact``: the seeds alone (up to ``solver.synthesis.starts.SEED_STARTS`` of them).

A start reaches the best when it ends within 1% of the best objective any strategy found
for the chain.  Printed per chain and strategy: the seeded starts, the seeds' algebra in
milliseconds, the median seconds per start, the fraction of starts reaching the best, the
time to reach it with 99% probability from that fraction (``t_start * ceil(log(0.01) /
log(1 - p))``, bench/common.py, plus the seeds' algebra), the wall time until the first
start that reached it in run order (seeds first, so it is what a seeded run actually
waits; pool and seed costs included), and the best objective.  With planar_4r among the
chains, it then solves the paper's task requiring a buildable, non-degenerate linkage and
prints the best one's objective, design, defects and degeneracy.

    python bench/seeds_bench.py [--starts 24] [--closed-starts 12]
                                [--chains planar_rr spherical_rr planar_4r spherical_4r]

``--cost`` instead times the seeds alone, old against new in this one process: per chain
(planar_rr, planar_4r, spherical_rr, spherical_4r, spatial_cc, spatial_4c by default) the
exact dyads of every subset (``_dyad_groups``) and the whole ``task_seeds`` (ranking and
pairing included), each the best of ``--repeats`` alternating runs, with the batched algebra
and with the one-subset-at-a-time code it replaced (tests/solver/burmester_reference.py):

    python bench/seeds_bench.py --cost [--repeats 15]
"""

from __future__ import annotations

from common import time_to_best  # first: it pins one core before numpy loads

# isort: split

import argparse
import json
import math
import sys
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager, nullcontext
from dataclasses import replace
from pathlib import Path
from typing import Any
from unittest.mock import patch

import numpy as np

from solver.chains.planar.family import PlanarFamily
from solver.chains.spherical.family import SphericalFamily
from solver.synthesis import starts as solver_starts
from solver.synthesis.multistart import prepare, run_start, solve
from solver.synthesis.schema import parse_synthesis

ROOT = Path(__file__).resolve().parents[1]
REACH = 0.01
STRATEGIES = (("random",), ("exact", "random"), ("exact",))
PLANAR_STRATEGIES = (("algebraic", "random"), ("algebraic",), ("algebraic", "exact", "random"))
"""The algebraic fit (planar only) alone, before random starts, and before the exact seeds."""


def seed_algebra_ms(task: Any) -> tuple[float, int]:
    """Milliseconds of the exact seeds' algebra (subsets, Burmester, ranking) and their count."""
    open_task = replace(task, chain=task.chain.dyad) if task.chain.closed else task
    best = math.inf
    for _ in range(3):
        solver_starts._SEEDS.clear()
        t0 = time.perf_counter()
        n = len(solver_starts.task_seeds(open_task).starts)
        best = min(best, time.perf_counter() - t0)
    return 1e3 * best, n


def run(body: dict[str, Any], starts_from: tuple[str, ...], starts: int) -> dict[str, Any]:
    task = prepare(parse_synthesis(body | {"starts": starts,
                                           "options": body.get("options", {}) | {"starts_from": list(starts_from)}}))
    ms, _ = seed_algebra_ms(task) if set(starts_from) - {"random"} else (0.0, 0)
    solver_starts._SEEDS.clear()
    solver_starts._POOLS.clear()
    out = []
    for i in range(task.total_starts):
        t0 = time.perf_counter()
        r = run_start(task, i)
        out.append({"objective": r["objective"], "source": r["source"], "wall_s": time.perf_counter() - t0})
    # Slots past the seeds of an "exact"-only run are not run: the seeds alone are measured.
    out = [r for r in out if r["source"] != "none"]
    return {"runs": out, "seed_ms": ms}


COST_CHAINS = ["planar_rr", "planar_4r", "spherical_rr", "spherical_4r", "spatial_cc", "spatial_4c"]


@contextmanager
def reference_seeds() -> Iterator[None]:
    """The exact seeds as before batching: each subset alone, by the saved reference algebra."""
    from tests.solver import burmester_reference as reference

    with ExitStack() as stack:
        for cls in (PlanarFamily, SphericalFamily):
            stack.enter_context(patch.object(cls, "seed_dyads_many", None))
        stack.enter_context(patch("solver.chains.planar.family.planar_rr_dyads", reference.planar_rr_dyads))
        for module in ("spherical", "spatial"):
            stack.enter_context(patch(f"solver.chains.{module}.family.spherical_rr_dyads",
                                      reference.spherical_rr_dyads))
        yield


def seed_cost(chains: list[str], repeats: int) -> None:
    """Old and new milliseconds of the exact seeds' algebra and of task_seeds, per chain."""
    print(f"exact seeds, old (one subset at a time) / new (batched), best of {repeats}, ms; one process")
    header = (f"{'chain':13s} {'subsets':>7s} {'dyads':>6s} {'algebra old':>12s} {'new':>7s} {'ratio':>6s} "
              f"{'task_seeds old':>15s} {'new':>7s} {'ratio':>6s}")
    print(header)
    print("-" * len(header))
    for chain in chains:
        body = json.loads((ROOT / "examples" / f"{chain}.json").read_text()) | {"starts": 1}
        task = prepare(parse_synthesis(body | {"options": body.get("options", {}) | {"starts_from": ["exact"]}}))
        best = dict.fromkeys(("ao", "an", "so", "sn"), math.inf)
        for i in range(repeats + 1):  # the first round warms kernels and caches, not counted
            for old in (False, True):
                with reference_seeds() if old else nullcontext():
                    t0 = time.perf_counter()
                    groups = solver_starts._dyad_groups(task, "exact")
                    t1 = time.perf_counter()
                    solver_starts._SEEDS.clear()
                    solver_starts.task_seeds(task)
                    t2 = time.perf_counter()
                    solver_starts._SEEDS.clear()
                if i:
                    a, b = ("ao", "so") if old else ("an", "sn")
                    best[a], best[b] = min(best[a], t1 - t0), min(best[b], t2 - t1)
        ms = {k: 1e3 * v for k, v in best.items()}
        print(f"{chain:13s} {len(groups):7d} {sum(len(d) for _, d in groups):6d} {ms['ao']:12.2f} {ms['an']:7.2f} "
              f"{ms['ao'] / ms['an']:6.2f} {ms['so']:15.2f} {ms['sn']:7.2f} {ms['so'] / ms['sn']:6.2f}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, default=24, help="starts per dyad chain and strategy")
    parser.add_argument("--closed-starts", type=int, default=12, help="starts per 4R chain and strategy")
    parser.add_argument("--chains", nargs="+", default=["planar_rr", "spherical_rr", "planar_4r"],
                        choices=COST_CHAINS)
    parser.add_argument("--cost", action="store_true", help="time the seeds alone, old against new")
    parser.add_argument("--repeats", type=int, default=15, help="--cost: runs per chain and version")
    args = parser.parse_args()
    if args.cost:
        seed_cost(args.chains if "--chains" in sys.argv else COST_CHAINS, args.repeats)
        return
    print(f"{args.starts} starts per dyad chain and strategy, {args.closed_starts} per 4R (the seeds "
          "alone: up to as many), 10 locations (examples/), one core")
    header = (f"{'chain':13s} {'starts_from':22s} {'seeded':>6s} {'seed ms':>8s} {'median s':>9s} "
              f"{'reach':>6s} {'t99 s':>8s} {'first s':>8s} {'best objective':>15s}")
    print(header)
    print("-" * len(header))
    for chain in args.chains:
        body = json.loads((ROOT / "examples" / f"{chain}.json").read_text())
        run(body, ("random",), 1)  # warm-up: compiled kernels and caches, not timed
        n = args.closed_starts if chain.endswith("4r") else args.starts
        strategies = STRATEGIES + (PLANAR_STRATEGIES if chain.startswith("planar") else ())
        results = {sf: run(body, sf, n) for sf in strategies}
        best = min(r["objective"] for res in results.values() for r in res["runs"] if r["objective"] is not None)
        limit = best * (1 + REACH) + 1e-12
        for sf, res in results.items():
            rs = res["runs"]
            objs = [r["objective"] for r in rs if r["objective"] is not None]
            reached = [r["objective"] is not None and r["objective"] <= limit for r in rs]
            p = sum(reached) / len(rs) if rs else 0.0
            walls = np.array([r["wall_s"] for r in rs])
            t = float(np.median(walls)) if rs else math.nan
            first = float(walls[: reached.index(True) + 1].sum()) if any(reached) else math.inf
            seeded = sum(r["source"] in ("exact", "algebraic") for r in rs)
            print(f"{chain:13s} {','.join(sf):22s} {seeded:6d} {res['seed_ms']:8.1f} {t:9.3f} {p:6.2f} "
                  f"{res['seed_ms'] / 1e3 + time_to_best(t, p):8.2f} {first:8.2f} "
                  f"{min(objs) if objs else math.inf:15.6e}",
                  flush=True)
    if "planar_4r" in args.chains:
        buildable(args.closed_starts)


BUILDABLE = ["circuit", "branch", "order", "not_degenerate"]


def buildable(starts: int) -> None:
    """The best defect-free, non-degenerate planar_4r of the paper's task, with its defects."""
    body = json.loads((ROOT / "examples" / "planar_4r.json").read_text())
    body = body | {"starts": starts, "options": {"require": BUILDABLE}}
    t0 = time.perf_counter()
    result = solve(parse_synthesis(body))
    took = time.perf_counter() - t0
    print(f"\nplanar_4r, paper's task, {starts} starts (default starts_from), require {BUILDABLE}: "
          f"{took:.1f} s, {result['starts']['outside_requirements']} starts outside")
    best = result["best"]
    if best is None:
        print("  no start ended in a buildable, non-degenerate design")
        return
    print(f"  best objective {best['objective']:.6e}")
    print("  design " + json.dumps(best["design"]))
    print("  defects " + json.dumps(best["defects"]))
    print("  degeneracy " + json.dumps(best["degeneracy"]))


if __name__ == "__main__":
    main()
