"""Bounds in the optimisation against bounds as a filter (issue 11, section 2).

For each chain, the same bounds (those of ``tests/solver/test_bounds.py``, which exclude
the unconstrained optimum) are met two ways:

- ``filtered``: ``--free`` unconstrained starts, of which the best whose pivots lie within
  the bounds is kept (what a filter on the output gives);
- ``bounded``: ``--bounded`` starts with ``options.bounds``, the penalty acting in every
  descent.

Printed per chain: the unconstrained best, the filtered best and how many starts were
within the bounds, the bounded best and how many of its starts reached it (within 1%), how
many ended outside, and the seconds of each run (one process, one core).

    python bench/bounds_bench.py [--chains planar_rr planar_4r] [--free 256] [--bounded 32]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from solver.synthesis.multistart import prepare, run_start, summarize  # noqa: E402
from solver.synthesis.schema import parse_synthesis  # noqa: E402
from tests.solver.test_bounds import R4_BOUNDS, RR_BOUNDS, feasible  # noqa: E402

BOUNDS = {"planar_rr": RR_BOUNDS, "planar_4r": R4_BOUNDS}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--chains", nargs="+", default=list(BOUNDS))
    parser.add_argument("--free", type=int, default=256)
    parser.add_argument("--bounded", type=int, default=32)
    args = parser.parse_args()
    for chain in args.chains:
        body = json.loads((ROOT / "examples" / f"{chain}.json").read_text())
        given = BOUNDS[chain]
        t0 = time.perf_counter()
        task = prepare(parse_synthesis(body | {"starts": args.free}))
        free = [r for r in (run_start(task, i) for i in range(args.free)) if r["objective"] is not None]
        t_free = time.perf_counter() - t0
        kept = [r["objective"] for r in free if feasible(chain, r["design"], given)]
        t0 = time.perf_counter()
        task = prepare(parse_synthesis(body | {"starts": args.bounded, "options": {"bounds": given}}))
        result = summarize(task, [run_start(task, i) for i in range(args.bounded)], 0.0)
        t_bounded = time.perf_counter() - t0
        best = result["best"]["objective"] if result["best"] else float("nan")
        print(f"{chain}: bounds {json.dumps(given)}")
        print(f"  unconstrained best {min(r['objective'] for r in free):.6g} ({len(free)} starts, {t_free:.1f} s)")
        print(f"  filtered best      {min(kept) if kept else float('nan'):.6g} "
              f"({len(kept)} of {len(free)} starts within the bounds)")
        print(f"  bounded best       {best:.6g} ({args.bounded} starts, {t_bounded:.1f} s; "
              f"{result['starts']['reached_best']} reached it, "
              f"{result['starts']['outside_bounds']} ended outside)")


if __name__ == "__main__":
    main()
