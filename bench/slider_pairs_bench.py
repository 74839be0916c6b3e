"""How a slider four-bar's pooled starts are paired: cost per start and share that reach the
best, the strategies interleaved start by start in one process (so that the load of a shared
machine falls on all of them alike).

- ``fitted`` (the default): a pool crank with a slider dyad drawn and fitted for that start
  alone, the pool crank that fits the four-bar best with it
  (``solver.synthesis.starts.SLIDER_POOL`` False);
- ``pools``: a pool crank with a dyad of a second pool, of slider dyads, best combined fit
  of the two dyads first (``SLIDER_POOL`` True, the pairing before);
- ``unpaired``: two random dyads each fitted alone (``PAIR_FROM_POOL`` False).

Only the random starts run (the seeds before them are the same under every strategy).  Each
pool (cranks; slider dyads) is built once, timed apart (``pool s``), and its cost is also spread over the starts
(``with pool``).  A start reaches the best when it ends within 1% of the best objective of
any strategy.

    cd bench && PYTHONPATH=.. python slider_pairs_bench.py --task ../examples/planar_rrrp.json \
        --starts 32 --chains planar_rrrp planar_rrpr
"""

from __future__ import annotations

from common import time_to_best  # first: it pins one core before numpy loads

# isort: split

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from solver import warm_kernels
from solver.chains import CHAINS
from solver.synthesis import starts as solver_starts
from solver.synthesis.multistart import prepare, run_start
from solver.synthesis.schema import parse_synthesis

REACH = 0.01

STRATEGIES = {"fitted": {"SLIDER_POOL": False, "PAIR_FROM_POOL": True},
              "pools": {"SLIDER_POOL": True, "PAIR_FROM_POOL": True},
              "unpaired": {"SLIDER_POOL": False, "PAIR_FROM_POOL": False}}


def configure(settings: dict[str, Any]) -> None:
    for name, value in settings.items():
        setattr(solver_starts, name, value)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", type=Path, required=True)
    parser.add_argument("--starts", type=int, default=32, help="random starts per chain and strategy")
    parser.add_argument("--chains", nargs="+", default=["planar_rrrp", "planar_rrpr"])
    args = parser.parse_args()
    warm_kernels()
    locations = json.loads(args.task.read_text())["locations"]
    print(f"{args.starts} random starts per chain and strategy, interleaved, locations of {args.task}, one core")
    header = (f"{'chain':13s} {'strategy':9s} {'pool s':>7s} {'median s':>9s} {'mean s':>7s} "
              f"{'with pool':>9s} {'reach':>6s} {'t99 s':>7s} {'best':>13s}")
    print(header)
    print("-" * len(header))
    for chain in args.chains:
        assert CHAINS[chain].closed
        task = prepare(parse_synthesis({"chain": chain, "locations": locations, "starts": 1}))
        first = len(solver_starts.task_seeds(task).starts)  # the random starts follow the seeds
        solver_starts._POOLS.clear()
        t0 = time.perf_counter()
        solver_starts.dyad_pool(task, run_start)
        crank_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        solver_starts.dyad_pool(task, run_start, second=True)
        slider_s = time.perf_counter() - t0
        pool_s = {"fitted": crank_s, "pools": crank_s + slider_s, "unpaired": 0.0}
        # Every pool now cached: the strategies read them as their own (the crank pool is one).
        runs: dict[str, list[tuple[float, float | None]]] = {name: [] for name in STRATEGIES}
        for i in range(first, first + args.starts):
            for name, settings in STRATEGIES.items():
                configure(settings)
                t0 = time.perf_counter()
                r = run_start(task, i)
                runs[name].append((time.perf_counter() - t0, r["objective"]))
        configure(STRATEGIES["fitted"])
        best = min(o for rs in runs.values() for _, o in rs if o is not None)
        for name, rs in runs.items():
            walls = np.array([w for w, _ in rs])
            p = sum(o is not None and o <= best * (1 + REACH) for _, o in rs) / len(rs)
            t, mean = float(np.median(walls)), float(walls.mean())
            with_pool = mean + pool_s[name] / len(rs)
            objs = [o for _, o in rs if o is not None]
            print(f"{chain:13s} {name:9s} {pool_s[name]:7.3f} {t:9.4f} {mean:7.4f} {with_pool:9.4f} "
                  f"{p:6.2f} {time_to_best(with_pool, p):7.2f} {min(objs):13.6e}", flush=True)


if __name__ == "__main__":
    main()
