"""Paper-faithful grid mode against the default refined mode, on the paper's 10 locations.

Both modes run the same seeded starts in this process, on one core:

- grid: the paper's direct search of a fine joint grid, and a variable-metric outer loop
  on forward finite differences (as the paper's ADS did);
- refined (default): coarse grid, Newton refinement, analytic envelope-theorem gradient.

Prints per mode the median time per start, the fraction of starts that reach within 1% of
the best objective found (by either mode), the time to reach that best with 99%
probability (``t_start * ceil(log(0.01) / log(1 - p))``), and the ratios between the modes.

    python bench/planar_bench.py [--chain planar_rr] [--starts 16] [--grid 360]
"""

from __future__ import annotations

from common import time_to_best  # first: it pins one core before numpy loads

# isort: split

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from solver.synthesis.multistart import prepare, run_start
from solver.synthesis.schema import parse_synthesis

ROOT = Path(__file__).resolve().parents[1]


def run_mode(body: dict, mode: str, starts: int, grid: int | None) -> list[dict]:
    options = {"inner": mode} | ({"grid": grid} if grid and mode == "grid" else {})
    task = prepare(parse_synthesis(body | {"starts": starts, "options": options}))
    results = []
    for i in range(starts):
        t0 = time.perf_counter()
        r = run_start(task, i)
        r["wall_s"] = time.perf_counter() - t0
        results.append(r)
    return results



def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--chain", default="planar_rr", choices=["planar_rr", "planar_4r"])
    parser.add_argument("--starts", type=int, default=16)
    parser.add_argument("--grid", type=int, default=None, help="grid mode's points per angle")
    args = parser.parse_args()
    body = json.loads((ROOT / "examples" / f"{args.chain}.json").read_text())
    runs = {mode: run_mode(body, mode, args.starts, args.grid) for mode in ("grid", "refined")}
    best = min(r["objective"] for rs in runs.values() for r in rs if r["objective"] is not None)
    print(f"{args.chain}, {len(body['locations'])} locations, {args.starts} seeded starts per mode, "
          f"best objective found {best:.6e}")
    print(f"{'mode':8s} {'median s/start':>15s} {'best of mode':>13s} {'reach 1%':>9s} "
          f"{'t99 to best s':>14s} {'median iters':>13s}")
    stats = {}
    for mode, rs in runs.items():
        t = float(np.median([r["wall_s"] for r in rs]))
        objs = [r["objective"] for r in rs if r["objective"] is not None]
        p = sum(o <= best * 1.01 for o in objs) / len(rs)
        stats[mode] = (t, p, time_to_best(t, p), min(objs))
        print(f"{mode:8s} {t:15.4f} {min(objs):13.6e} {p:9.2f} {stats[mode][2]:14.3f} "
              f"{np.median([r['iterations'] for r in rs]):13.0f}")
    g, r = stats["grid"], stats["refined"]
    print(f"ratio grid/refined: time per start {g[0] / r[0]:.1f}x, "
          f"time to best at 99% {g[2] / r[2] if math.isfinite(g[2]) else math.inf:.1f}x, "
          f"best objective {g[3] / r[3]:.3f}")


if __name__ == "__main__":
    main()
