"""Time per start and start success rate of every chain, on its 10-location example.

Each chain runs the same seeded starts of ``examples/<chain>.json`` (with ``--task``, of that
file's locations for every chain) in this process, on one core, under one or more start
strategies:

- ``default``: the family's own sampling (for spherical and spatial chains a cone fit on the
  rotations, the lines placed by least squares, and a share of purely random starts);
- ``cone`` / ``random``: spherical and spatial chains with every start from the cone fit, or
  every start drawn at random (the family's ``random_start_fraction`` set to 0 or 1);
- ``cc-pool`` (spatial closed chains): random starts paired from the CC dyad pool, best
  combined fit first, as a 4R's are, instead of lifted from a fitted spherical 4R;
- ``spherical-first`` (spatial chains): each start first fits the spherical chain of the
  line directions (RR for CC, 4R for 4C) to the task's rotations, places the lines with
  :meth:`SpatialFamily.from_spherical`, then runs the spatial outer loop; its time includes
  the spherical start.

A start succeeds when it ends within 1% of the best objective found for the chain by any
strategy (or below ``EXACT_FIT``, an exact fit).  Printed per chain and strategy: median
and mean seconds per start, success rate, the time to reach the best with 99% probability
(``t_start * ceil(log(0.01) / log(1 - p))``), that time plus what the first start spent
beyond the median (``t99+``: the task's seeds, computed once per task and process), the
strategy's best objective, the median
outer iterations and the share of starts that converged (not stopped by the iteration cap,
a kinked objective or a runaway design).

Closed chains whose objective is compiled whole also run ``numpy-objective``: the numpy
inner search around their compiled kernels, driven from Python, as before it was (the
baseline, with a ratio line).  Chains with compiled kernels (but ``spatial_cc``, whose
reference is the grid search) also run ``uncompiled``: their kernel record taken away, the
numpy reference alone (a baseline with a ratio line).  Closed planar and spherical chains also run ``slider-pool``
(their dyad pool keeps the near-slider optima, as before it dropped them: a baseline too),
``six-subsets`` (4R seeds of six subsets of five, the eight best kept, as before
``FOUR_R_SEED_SUBSETS``: a baseline) and ``unpaired``: each start from two random dyads
fitted alone for a few iterations, the closed-chain starts before the dyad pool (the
pool's cost is in the first start's time).  Slider four-bars also run ``paired-pools``: the
pool's cranks paired with a second pool of slider dyads (``solver.synthesis.starts.SLIDER_POOL``),
as before each start took a pool crank with a slider fitted for it alone (a baseline).
Open chains without a closed form
(``spatial_cc``) also run ``warm-grid``: the outer loop's warm inner solves search the grid
for nearer basins too, as before the stale-basin rounds caught them at the end of each
descent.

With ``--known``, planar and spatial closed chains also run two tasks of a known mechanism
(:func:`known_tasks`): its exact motion at 10 points, and those points with noise.  Spatial
closed chains also run ``lifted-only`` (an open chain's count of seeds, then every random
start lifted from the spherical indicatrix, no pool pairs: the starts before, a baseline) and 4Rs ``unordered-pairs``
(each two pool dyads paired once, as a 4C's are, where a 4R's default pairs (a, b) and
(b, a): an experiment).

    python bench/chains_bench.py [--starts 8] [--chains spherical_rr spatial_4c ...] [--quick] [--known] [--cpu]
        [--strategies default six-subsets]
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
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from solver import warm_kernels
from solver.algebra import rotation_translation_from_dual_quaternion
from solver.chains import CHAINS
from solver.chains.kernels import DyadKernels
from solver.descent.bfgs import bfgs
from solver.nearest import points
from solver.synthesis import starts as solver_starts
from solver.synthesis.multistart import Problem, Task, prepare, run_start, start_design
from solver.synthesis.schema import parse_synthesis

ROOT = Path(__file__).resolve().parents[1]
REACH = 0.01

EXACT_FIT = 1e-12
"""An objective below this is an exact fit (a known mechanism's task): the best, whatever its rounding."""


def default_runs(task: Task, starts: int) -> list[dict[str, Any]]:
    # The shared state afresh: its cost is in the first start's time, whichever strategy ran before.
    solver_starts._SEEDS.clear()
    solver_starts._POOLS.clear()
    out = []
    for i in range(starts):
        t0, c0 = time.perf_counter(), time.process_time()
        r = run_start(task, i)
        out.append({"objective": r["objective"], "iterations": r["iterations"],
                    "converged": r["converged"], "wall_s": time.perf_counter() - t0,
                    "cpu_s": time.process_time() - c0})
    return out


@contextmanager
def setting(owner: Any, name: str, value: Any) -> Iterator[None]:
    """``owner.name`` set to ``value`` for a strategy's runs, and the dyad pools (cached per
    task, whatever the setting) computed afresh under it."""
    saved = getattr(owner, name)
    setattr(owner, name, value)
    solver_starts._POOLS.clear()
    solver_starts._SEEDS.clear()
    try:
        yield
    finally:
        setattr(owner, name, saved)
        solver_starts._POOLS.clear()
        solver_starts._SEEDS.clear()


def unpaired(task: Task, starts: int) -> list[dict[str, Any]]:
    """Closed chains from two random dyads each fitted alone (the starts before the pool)."""
    with setting(solver_starts, "PAIR_FROM_POOL", False):
        return default_runs(task, starts)


def six_subsets(task: Task, starts: int) -> list[dict[str, Any]]:
    """4R seeds as before :data:`solver.synthesis.starts.FOUR_R_SEED_SUBSETS`: the eight best
    of the six spread subsets' (the open chains' count), the dyad pool's pairs after them."""
    with setting(solver_starts, "FOUR_R_SEED_SUBSETS", solver_starts.SEED_SUBSETS), \
            setting(solver_starts, "FOUR_R_SEED_STARTS", solver_starts.SEED_STARTS):
        return default_runs(task, starts)


def warm_grid(task: Task, starts: int) -> list[dict[str, Any]]:
    """Open chains whose warm inner solves also search the grid (``solver.nearest.points.WARM_GRID``)."""
    with setting(points, "WARM_GRID", True):
        return default_runs(task, starts)


def numpy_objective(task: Task, starts: int) -> list[dict[str, Any]]:
    """Closed chains whose objective is the numpy path around their compiled kernels, driven
    from Python (the objective compiled whole, :attr:`LoopKernels.objective
    <solver.chains.protocol.LoopKernels.objective>`, off): the baseline of ``default``."""
    with setting(task.chain.kernels, "objective", None):
        return default_runs(task, starts)


def cc_pool(task: Task, starts: int) -> list[dict[str, Any]]:
    """Spatial closed chains whose random starts pair the dyads of their CC dyad pool, best
    combined fit first, as the 4R's do (the family's ``indicatrix`` off), instead of lifting
    a spherical 4R fitted to the rotations."""
    with setting(task.chain.family, "indicatrix", None):
        return default_runs(task, starts)


def unordered_pairs(task: Task, starts: int) -> list[dict[str, Any]]:
    """4Rs whose pool pairs each two dyads once, driven from the better side, as a 4C's do
    (``solver.synthesis.starts.FOUR_R_UNORDERED_PAIRS`` on): an experiment, not adopted."""
    with setting(solver_starts, "FOUR_R_UNORDERED_PAIRS", True):
        return default_runs(task, starts)


def lifted_only(task: Task, starts: int) -> list[dict[str, Any]]:
    """Spatial closed chains as they started before: an open chain's count of seeds
    (``solver.synthesis.starts.SPATIAL_FOUR_R_SEEDS`` off), then every random start lifted
    from the spherical indicatrix, no pool pairs first (``LIFTED_AFTER_PAIRS`` 0): the
    baseline of ``default``."""
    with setting(solver_starts, "LIFTED_AFTER_PAIRS", 0), setting(solver_starts, "UNORDERED_PAIRS", False), \
            setting(solver_starts, "SPATIAL_FOUR_R_SEEDS", False):
        return default_runs(task, starts)


def uncompiled(task: Task, starts: int) -> list[dict[str, Any]]:
    """A chain with no compiled kernel record (an open chain's emptied, a closed chain's None):
    the numpy reference alone, driven from Python, the baseline of ``default``."""
    with setting(task.chain, "kernels", None if task.chain.closed else DyadKernels()):
        return default_runs(task, starts)


def slider_pool(task: Task, starts: int) -> list[dict[str, Any]]:
    """Closed chains whose dyad pool keeps its near-slider optima too
    (``solver.synthesis.starts.POOL_REACH`` infinite): the baseline of ``default``'s pool."""
    with setting(solver_starts, "POOL_REACH", float("inf")):
        return default_runs(task, starts)


def paired_pools(task: Task, starts: int) -> list[dict[str, Any]]:
    """Slider four-bars whose pooled starts pair two pools, cranks and slider dyads
    (``solver.synthesis.starts.SLIDER_POOL``): the baseline of ``default``'s pairing."""
    with setting(solver_starts, "SLIDER_POOL", True):
        return default_runs(task, starts)


def with_fraction(fraction: float) -> Callable[[Task, int], list[dict[str, Any]]]:
    def runs(task: Task, starts: int) -> list[dict[str, Any]]:
        with setting(task.chain.family, "random_start_fraction", fraction):
            return default_runs(task, starts)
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
        out["slider-pool"] = slider_pool
        if CHAINS[chain].dyad2 is CHAINS[chain].dyad:
            out["six-subsets"] = six_subsets
            out["unordered-pairs"] = unordered_pairs
        else:
            out["paired-pools"] = paired_pools
    if CHAINS[chain].closed and getattr(CHAINS[chain].kernels, "objective", None) is not None:
        out["numpy-objective"] = numpy_objective
    if CHAINS[chain].closed and CHAINS[chain].family.indicatrix is not None:
        out["cc-pool"] = cc_pool
        out["lifted-only"] = lifted_only
    kernels = CHAINS[chain].kernels
    if kernels is not None and (CHAINS[chain].closed or getattr(kernels, "exact", None) is not None):
        out["uncompiled"] = uncompiled
    if not CHAINS[chain].closed and getattr(CHAINS[chain], "exact", None) is None:  # no closed form
        out["warm-grid"] = warm_grid
    if quick or family == "planar":
        return out
    out["cone"] = with_fraction(0.0)
    out["random"] = with_fraction(1.0)
    if family == "spatial":
        out["spherical-first"] = spherical_first
    return out



def _quaternion_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a b`` of quaternions ``(w, x, y, z)``: the rotation ``b`` then ``a``."""
    w1, v1, w2, v2 = a[0], a[1:], b[0], b[1:]
    return np.array([w1 * w2 - v1 @ v2, *(w1 * v2 + w2 * v1 + np.cross(v1, v2))])


def known_tasks(chain: str, starts: int) -> dict[str, Task]:
    """Two tasks of a closed chain's own making, from a known mechanism: the best design
    of 12 starts of its example, its motion at 10 points spread evenly round its first
    circuit (``known``: an objective of zero is reachable), and those locations moved by
    noise of 1% of the task's spread in place and 1 degree in angle (``noisy``; a spatial
location's rotation turned 1 degree about a random axis)."""
    body = json.loads((ROOT / "examples" / f"{chain}.json").read_text())
    task = prepare(parse_synthesis(body | {"starts": 12}))
    fits = [r for r in (run_start(task, i) for i in range(12)) if r["objective"] is not None]
    best = min(fits, key=lambda r: r["objective"])
    man = task.chain.manifold(np.asarray(best["params"]), best["branch"])
    loop = task.chain.loops(man)[0]
    theta, branch = loop.place(np.linspace(0.0, loop.extent, 10, endpoint=False) + 0.05)
    D, valid = man.evaluate(theta[:, None], 0, branch)
    assert valid.all()
    fam = task.chain.family
    exact = fam.locations(D, task.length) if task.centre is None else None
    assert exact is not None, "the examples keep the user's frame"
    rng = np.random.default_rng(7)
    noisy = []
    for loc in exact:
        loc = dict(loc)
        for key in ("x", "y"):
            if key in loc:
                loc[key] += 0.01 * task.spread * task.length * rng.normal()
        if "theta_deg" in loc:
            loc["theta_deg"] += rng.normal()
        if "translation" in loc:  # spatial: the translation moved, the rotation turned about a random axis
            loc["translation"] = (np.asarray(loc["translation"])
                                  + 0.01 * task.spread * task.length * rng.normal(size=3)).tolist()
        if "quaternion" in loc:
            axis = rng.normal(size=3)
            half = math.radians(1.0) / 2
            turn = np.array([math.cos(half), *(math.sin(half) * axis / np.linalg.norm(axis))])
            loc["quaternion"] = _quaternion_product(turn, np.asarray(loc["quaternion"])).tolist()
        noisy.append(loc)
    out = {}
    for name, locations in (("known", exact), ("noisy", noisy)):
        out[name] = prepare(parse_synthesis(body | {"locations": locations, "starts": starts}))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, default=8, help="seeded starts per chain and strategy")
    parser.add_argument("--chains", nargs="+", default=list(CHAINS), choices=list(CHAINS))
    parser.add_argument("--quick", action="store_true", help="the default strategy only")
    parser.add_argument("--strategies", nargs="+", default=None,
                        help="run only these of each chain's strategies (default: all of them)")
    parser.add_argument("--known", action="store_true",
                        help="planar and spatial closed chains also run two tasks of a known mechanism (known_tasks)")
    parser.add_argument("--task", type=Path, default=None,
                        help="one request file whose locations every chain fits (default: each "
                             "chain's own example), e.g. examples/planar_rrrp.json for the slider "
                             "chains beside planar_4r")
    parser.add_argument("--cpu", action="store_true",
                        help="time starts by this process's CPU time, not wall time (on a machine "
                             "shared with other work, nearer what one quiet core gives)")
    args = parser.parse_args()
    warm_kernels()  # loaded from numba's cache before any start is timed, not in the first strategy's
    where = "examples/" if args.task is None else str(args.task)
    clock = "CPU time" if args.cpu else "wall time"
    print(f"{args.starts} seeded starts per chain and strategy, locations of {where}, one core, {clock}")
    header = (f"{'chain':13s} {'strategy':16s} {'median s':>9s} {'mean s':>8s} {'success':>8s} "
              f"{'t99 s':>8s} {'t99+ s':>8s} {'best objective':>15s} {'iters':>6s} {'conv':>5s}")
    print(header)
    print("-" * len(header))
    tasks = []
    for chain in args.chains:
        body = json.loads((ROOT / "examples" / f"{chain}.json").read_text())
        if args.task is not None:
            body = {"chain": chain, "locations": json.loads(args.task.read_text())["locations"]}
        tasks.append((chain, prepare(parse_synthesis(body | {"starts": args.starts}))))
        if args.known and CHAINS[chain].closed and CHAINS[chain].family.name in ("planar", "spatial"):
            tasks.extend((f"{chain}/{name}", t) for name, t in known_tasks(chain, args.starts).items())
    for chain, task in tasks:
        runs = {name: run(task, args.starts) for name, run in strategies(task.chain.name, args.quick).items()
                if args.strategies is None or name in args.strategies}
        best = min(r["objective"] for rs in runs.values() for r in rs if r["objective"] is not None)
        figures, means = {}, {}
        for name, rs in runs.items():
            walls = [r["cpu_s" if args.cpu and "cpu_s" in r else "wall_s"] for r in rs]
            objs = [r["objective"] for r in rs if r["objective"] is not None]
            p = sum(o <= max(best * (1 + REACH), EXACT_FIT) for o in objs) / len(rs)
            t = float(np.median(walls))
            figures[name] = (t, time_to_best(t, p))
            shared = max(walls[0] - t, 0.0)  # the first start computes what all share: seeds, pool
            means[name] = float(np.mean(walls))
            print(f"{chain:13s} {name:16s} {t:9.4f} {np.mean(walls):8.4f} {p:8.2f} "
                  f"{time_to_best(t, p):8.3f} {time_to_best(t, p) + shared:8.3f} "
                  f"{min(objs) if objs else math.inf:15.6e} "
                  f"{np.median([r['iterations'] for r in rs]):6.0f} "
                  f"{np.mean([bool(r.get('converged')) for r in rs]):5.2f}", flush=True)
        for baseline in ("numpy-objective", "uncompiled", "slider-pool", "six-subsets", "paired-pools", "unpaired",
                         "unordered-pairs", "lifted-only"):
            if baseline in figures:
                (t, t99), (t0, t99_0) = figures["default"], figures[baseline]
                print(f"{chain:13s} default / {baseline}: median {t / t0:.2f}x, t99 {t99 / t99_0:.2f}x, "
                      f"mean {means['default'] / means[baseline]:.2f}x", flush=True)


if __name__ == "__main__":
    main()
