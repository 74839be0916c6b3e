"""Closed-form nearest points against the refined grid-and-Newton search, per call.

For each RR dyad, the example task's 10 locations (``examples/<chain>.json``, through
``parse_synthesis`` and ``prepare``) and ``--designs`` designs from the family's
``sample_dyad``.  Each call gets a fresh manifold (so both pay for ``M``) and the best of
``--repeat`` timings.  Prints the median and mean time per call of each path and their
ratio, and how many of the locations each path put farther than the other by more than
1e-12 relative plus the rounding of ``|D - q|^2`` (``8 eps |D - q| (1 + |q|)``: a distance of
1e-8 is only known to about 1e-12 of itself).

    python bench/closed_form_bench.py [--designs 200] [--repeat 3]
"""

from __future__ import annotations

from common import time_to_best  # noqa: F401  # first: it pins one core before numpy loads

import argparse
import json
import time
from pathlib import Path

import numpy as np

from solver.closed_form import nearest_closed_form
from solver.inner import nearest_points
from solver.multistart import prepare
from solver.schema import parse_synthesis

ROOT = Path(__file__).resolve().parents[1]
RELATIVE = 1e-12


def best_time(call, repeat: int) -> tuple[float, object]:
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = call()
        best = min(best, time.perf_counter() - t0)
    return best, out


def bench(chain_name: str, designs: int, repeat: int) -> None:
    task = prepare(parse_synthesis(json.loads((ROOT / "examples" / f"{chain_name}.json").read_text())))
    chain, q = task.chain, task.q
    rng = np.random.default_rng(0)
    params = [chain.family.sample_dyad(rng, q) for _ in range(designs)]
    size = 1.0 + np.abs(q).max(1)

    def farther(a: np.ndarray, b: np.ndarray) -> int:
        rounding = 8 * np.finfo(float).eps * np.sqrt(b) * size + (1e-15 * size) ** 2
        return int((a > b * (1 + RELATIVE) + rounding).sum())

    times = {"closed form": [], "refined": []}
    cf_worse = ref_worse = 0
    for p in params:
        t_cf, cf = best_time(lambda: nearest_closed_form(chain.manifold(p), q), repeat)
        t_ref, ref = best_time(lambda: nearest_points(chain.manifold(p), q), repeat)
        times["closed form"].append(t_cf)
        times["refined"].append(t_ref)
        cf_worse += farther(cf.sqdist, ref.sqdist)
        ref_worse += farther(ref.sqdist, cf.sqdist)
    med = {k: float(np.median(v)) for k, v in times.items()}
    mean = {k: float(np.mean(v)) for k, v in times.items()}
    n_loc = designs * len(q)
    print(f"{chain_name}: {designs} designs x {len(q)} locations, best of {repeat}")
    for k in times:
        print(f"  {k:12s} median {med[k] * 1e3:8.3f} ms   mean {mean[k] * 1e3:8.3f} ms per call")
    print(f"  ratio refined / closed form: median {med['refined'] / med['closed form']:.1f}x, "
          f"mean {mean['refined'] / mean['closed form']:.1f}x")
    print(f"  closed form worse than refined (>{RELATIVE:g} rel): {cf_worse} of {n_loc} locations")
    print(f"  refined worse than closed form (>{RELATIVE:g} rel): {ref_worse} of {n_loc} locations")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--designs", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    for name in ("planar_rr", "spherical_rr"):
        bench(name, args.designs, args.repeat)


if __name__ == "__main__":
    main()
