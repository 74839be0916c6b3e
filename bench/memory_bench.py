"""Peak memory of a worker on the heaviest request the service accepts (not a test).

For each chain, it builds the request that the default caps allow with the most joint-grid
points times locations (the grid search's memory: ``max_grid_cells``), in both inner modes,
checks that :func:`service.limits.check_limits` accepts it, and runs one start of it in a
fresh process, as a worker's horse would, printing that process' peak resident set size
(``ru_maxrss``) and the time of its first outer iterations.

Usage::

    python bench/memory_bench.py [--iterations 2]
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def heaviest(chain: str, inner: str, iterations: int, locations: int | None) -> dict[str, Any]:
    """The accepted request of ``chain`` with the most grid cells (grid 4096 per angle), or
    with ``locations`` locations."""
    from service.limits import check_limits
    from solver.synthesis.schema import parse_synthesis
    from solver.synthesis.task import grid_size
    from worker.settings import Settings

    settings = Settings()
    body = json.loads((EXAMPLES / f"{chain}.json").read_text())
    body = dict(body, starts=1, options={"inner": inner, "grid": 4096, "max_iterations": iterations})
    base = body["locations"]
    points = grid_size(parse_synthesis(body))
    n = locations or min(settings.max_locations, settings.max_grid_cells // points)
    # Distinct locations: the example's, nudged a little on each round.
    body["locations"] = [_nudged(base[i % len(base)], i // len(base)) for i in range(n)]
    check_limits(parse_synthesis(body), settings)
    return body


def _nudged(location: dict[str, Any], k: int) -> dict[str, Any]:
    out = dict(location)
    for name in ("x", "y"):
        if name in out:
            out[name] = out[name] + 0.01 * k
    if "translation" in out:
        out["translation"] = [t + 0.01 * k for t in out["translation"]]
    if "angle_deg" in out:
        out["angle_deg"] = out["angle_deg"] + 0.1 * k
    if "quaternion" in out and k:
        q = list(out["quaternion"])
        q[0] += 0.001 * k
        norm = math.sqrt(sum(v * v for v in q))
        out["quaternion"] = [v / norm for v in q]
    return out


def child(body_json: str) -> None:
    from solver.synthesis.multistart import prepare, run_start
    from solver.synthesis.schema import parse_synthesis

    task = prepare(parse_synthesis(json.loads(body_json)))
    t0 = time.perf_counter()
    start = run_start(task, 0)
    took = time.perf_counter() - t0
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"peak_mb": peak_mb, "seconds": took, "iterations": start["iterations"]}))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--iterations", type=int, default=1)
    parser.add_argument("--locations", type=int, default=None,
                        help="this many locations instead of the most accepted")
    parser.add_argument("--inner", default="refined,grid")
    parser.add_argument("--chains", default="planar_rr,planar_4r,spherical_rr,spherical_4r,"
                        "spatial_cc,spatial_4c")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(sys.stdin.read())
        return
    print(f"{'chain':14} {'inner':8} {'locations':>9} {'grid cells':>11} {'peak RSS':>9} "
          f"{'s/iteration':>11}")
    for chain in args.chains.split(","):
        for inner in args.inner.split(","):
            from solver.synthesis.schema import parse_synthesis
            from solver.synthesis.task import search_cells

            body = heaviest(chain, inner, args.iterations, args.locations)
            cells = search_cells(parse_synthesis(body))
            done = subprocess.run(
                # The request on stdin: 1000 locations are past the kernel's argument limit.
                [sys.executable, __file__, "--child"], input=json.dumps(body),
                capture_output=True, text=True,
            )
            if done.returncode != 0:
                print(f"{chain:14} {inner:8} {len(body['locations']):9d} {cells:11d} "
                      f"died (status {done.returncode}; SIGKILL is the kernel's OOM killer)")
                continue
            out = json.loads(done.stdout.strip().splitlines()[-1])
            per = out["seconds"] / max(1, out["iterations"])
            print(f"{chain:14} {inner:8} {len(body['locations']):9d} {cells:11d} "
                  f"{out['peak_mb']:7.0f} MB {per:11.1f}", flush=True)


if __name__ == "__main__":
    main()
