"""Time per start and start success rate of every chain, on its 10-location example.

Each chain runs the same seeded starts of ``examples/<chain>.json`` (with ``--task``, of that
file's locations for every chain) in this process, on one core, under one or more start
strategies:

- ``default``: the family's own sampling (for spherical and spatial chains a cone fit on the
  rotations, the lines placed by least squares, and a share of purely random starts);
- ``cone`` / ``random``: spherical and spatial chains with every start from the cone fit, or
  every start drawn at random (the family's ``random_start_fraction`` set to 0 or 1);
- ``spherical-first`` (spatial chains): each start first fits the spherical chain of the
  line directions (RR for CC, 4R for 4C) to the task's rotations, places the lines with
  :meth:`SpatialFamily.from_spherical`, then runs the spatial outer loop; its time includes
  the spherical start.

A start succeeds when it ends within 1% of the best objective found for the chain by any
strategy.  Printed per chain and strategy: median and mean seconds per start, success rate,
the time to reach the best with 99% probability (``t_start * ceil(log(0.01) / log(1 - p))``),
the strategy's best objective, the median outer iterations and the share of starts that
converged (not stopped by the iteration cap, a kinked objective or a runaway design).

Closed planar and spherical chains also run ``unpaired``: each start from two random dyads
fitted alone for a few iterations, the closed-chain starts before the dyad pool (the pool's
cost is in the first start's time).  Open chains without a closed form (``spatial_cc``) also
run ``warm-grid``: the outer loop's warm inner solves search the grid for nearer basins too,
as before the stale-basin rounds caught them at the end of each descent.

    python bench/chains_bench.py [--starts 8] [--chains spherical_rr spatial_4c ...] [--quick]
    python bench/chains_bench.py --task examples/planar_rrrp.json --starts 16 \
        --chains planar_4r planar_rrrp planar_rrpr planar_pr planar_rp planar_rr
"""

from __future__ import annotations

from common import time_to_best  # first: it pins one core before numpy loads

# isort: split

import argparse
import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from solver.algebra import rotation_translation_from_dual_quaternion
from solver.chains import CHAINS
from solver.descent.bfgs import bfgs
from solver.nearest import points
from solver.synthesis import starts as solver_starts
from solver.synthesis.multistart import Problem, Task, prepare, run_start, start_design
from solver.synthesis.schema import parse_synthesis

ROOT = Path(__file__).resolve().parents[1]
REACH = 0.01


def default_runs(task: Task, starts: int) -> list[dict[str, Any]]:
    out = []
    for i in range(starts):
        t0 = time.perf_counter()
        r = run_start(task, i)
        out.append({"objective": r["objective"], "iterations": r["iterations"],
                    "converged": r["converged"], "wall_s": time.perf_counter() - t0})
    return out


def unpaired(task: Task, starts: int) -> list[dict[str, Any]]:
    """Closed chains from two random dyads each fitted alone (the starts before the pool)."""
    solver_starts.PAIR_FROM_POOL = False
    try:
        return default_runs(task, starts)
    finally:
        solver_starts.PAIR_FROM_POOL = True


def warm_grid(task: Task, starts: int) -> list[dict[str, Any]]:
    """Open chains whose warm inner solves also search the grid (``solver.nearest.points.WARM_GRID``)."""
    points.WARM_GRID = True
    try:
        return default_runs(task, starts)
    finally:
        points.WARM_GRID = False


def with_fraction(fraction: float) -> Callable[[Task, int], list[dict[str, Any]]]:
    def runs(task: Task, starts: int) -> list[dict[str, Any]]:
        fam = task.chain.family
        saved = fam.random_start_fraction
        fam.random_start_fraction = fraction
        try:
            return default_runs(task, starts)
        finally:
            fam.random_start_fraction = saved
    return runs


def spherical_first(task: Task, starts: int) -> list[dict[str, Any]]:
    """Fit the rotations with the spherical chain first, then place the lines."""
    rot, _ = rotation_translation_from_dual_quaternion(task.q)
    name = "spherical_4r" if task.chain.closed else "spherical_rr"
    sph = prepare(parse_synthesis({"chain": name, "locations": [{"quaternion": r.tolist()} for r in rot],
                                   "starts": starts, "seed": task.seed}))
    out = []
    for i in range(starts):
        t0 = time.perf_counter()
        r = run_start(sph, i)
        params = None if r["params"] is None else task.chain.family.from_spherical(np.array(r["params"]), task.q)
        branch = r["branch"] or 1
        if params is None or not np.isfinite(Problem(task, branch).fun(params)):
            params, branch = start_design(task, i)
        res = bfgs(Problem(task, branch).objective(), params, task.max_iterations)
        out.append({"objective": float(res.f) if np.isfinite(res.f) else None,
                    "iterations": res.iterations, "wall_s": time.perf_counter() - t0})
    return out


def strategies(chain: str, quick: bool) -> dict[str, Callable[[Task, int], list[dict[str, Any]]]]:
    out: dict[str, Callable[[Task, int], list[dict[str, Any]]]] = {"default": default_runs}
    family = CHAINS[chain].family.name
    if CHAINS[chain].closed and CHAINS[chain].family.indicatrix is None:
        out["unpaired"] = unpaired
    if not CHAINS[chain].closed and getattr(CHAINS[chain], "exact", None) is None:  # no closed form
        out["warm-grid"] = warm_grid
    if quick or family == "planar":
        return out
    out["cone"] = with_fraction(0.0)
    out["random"] = with_fraction(1.0)
    if family == "spatial":
        out["spherical-first"] = spherical_first
    return out



def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, default=8, help="seeded starts per chain and strategy")
    parser.add_argument("--chains", nargs="+", default=list(CHAINS), choices=list(CHAINS))
    parser.add_argument("--quick", action="store_true", help="the default strategy only")
    parser.add_argument("--task", type=Path, default=None,
                        help="one request file whose locations every chain fits (default: each "
                             "chain's own example), e.g. examples/planar_rrrp.json for the slider "
                             "chains beside planar_4r")
    args = parser.parse_args()
    where = "examples/" if args.task is None else str(args.task)
    print(f"{args.starts} seeded starts per chain and strategy, locations of {where}, one core")
    header = (f"{'chain':13s} {'strategy':16s} {'median s':>9s} {'mean s':>8s} {'success':>8s} "
              f"{'t99 s':>8s} {'best objective':>15s} {'iters':>6s} {'conv':>5s}")
    print(header)
    print("-" * len(header))
    for chain in args.chains:
        body = json.loads((ROOT / "examples" / f"{chain}.json").read_text())
        if args.task is not None:
            body = {"chain": chain, "locations": json.loads(args.task.read_text())["locations"]}
        task = prepare(parse_synthesis(body | {"starts": args.starts}))
        runs = {name: run(task, args.starts) for name, run in strategies(chain, args.quick).items()}
        best = min(r["objective"] for rs in runs.values() for r in rs if r["objective"] is not None)
        for name, rs in runs.items():
            walls = [r["wall_s"] for r in rs]
            objs = [r["objective"] for r in rs if r["objective"] is not None]
            p = sum(o <= best * (1 + REACH) + 1e-300 for o in objs) / len(rs)
            t = float(np.median(walls))
            print(f"{chain:13s} {name:16s} {t:9.4f} {np.mean(walls):8.4f} {p:8.2f} "
                  f"{time_to_best(t, p):8.1f} {min(objs) if objs else math.inf:15.6e} "
                  f"{np.median([r['iterations'] for r in rs]):6.0f} "
                  f"{np.mean([bool(r.get('converged')) for r in rs]):5.2f}", flush=True)


if __name__ == "__main__":
    main()
