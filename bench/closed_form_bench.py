"""Closed-form nearest points against the refined grid-and-Newton search, per call.

For each RR dyad, the example task's 10 locations (``examples/<chain>.json``, through
``parse_synthesis`` and ``prepare``) and ``--designs`` designs from the family's
``sample_dyad``; then planar random tasks of 10 locations with translations of size 1e-3, 1
and 1e3, not normalised by a characteristic length, each with a design from ``sample_dyad``.  Each call gets a fresh manifold (so both pay for ``M``) and the best of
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
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from solver.algebra import planar_quaternion_from_pose
from solver.chains import Chain
from solver.chains.planar import PLANAR_RR
from solver.closed_form import nearest_closed_form
from solver.inner import Nearest, nearest_points
from solver.multistart import prepare
from solver.schema import parse_synthesis

ROOT = Path(__file__).resolve().parents[1]
Array = NDArray[np.float64]
RELATIVE = 1e-12


def best_time(call: Callable[[], Nearest | None], repeat: int) -> tuple[float, Nearest]:
    """The best of ``repeat`` timings of ``call`` (seconds) and its result."""
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = call()
        best = min(best, time.perf_counter() - t0)
    assert out is not None
    return best, out


def example_cases(chain_name: str, designs: int) -> tuple[Chain, list[tuple[Array, Array]]]:
    """The example task's image points and ``designs`` designs from ``sample_dyad``."""
    task = prepare(parse_synthesis(json.loads((ROOT / "examples" / f"{chain_name}.json").read_text())))
    rng = np.random.default_rng(0)
    return task.chain, [(task.chain.family.sample_dyad(rng, task.q), task.q) for _ in range(designs)]


def scaled_planar_cases(scale: float, designs: int) -> tuple[Chain, list[tuple[Array, Array]]]:
    """Random planar tasks of 10 locations, translations of size ``scale`` and angles of any
    size (unnormalised, unlike a prepared task), each with a design from ``sample_dyad``."""
    rng = np.random.default_rng(1)
    cases = []
    for _ in range(designs):
        q = planar_quaternion_from_pose(*(rng.normal(0.0, scale, 10) for _ in range(2)),
                                        rng.uniform(-np.pi, np.pi, 10))
        cases.append((PLANAR_RR.family.sample_dyad(rng, q), q))
    return PLANAR_RR, cases


def bench(label: str, chain: Chain, cases: list[tuple[Array, Array]], repeat: int) -> None:
    """Print the figures of one set of (design, task) cases (module docstring)."""

    def farther(a: Array, b: Array, q: Array) -> int:
        size = 1.0 + np.abs(q).max(1)
        rounding = 8 * np.finfo(float).eps * np.sqrt(b) * size + (1e-15 * size) ** 2
        return int((a > b * (1 + RELATIVE) + rounding).sum())

    times: dict[str, list[float]] = {"closed form": [], "refined": []}
    cf_worse = ref_worse = 0
    for p, q in cases:
        t_cf, cf = best_time(lambda: nearest_closed_form(chain.manifold(p), q), repeat)
        t_ref, ref = best_time(lambda: nearest_points(chain.manifold(p), q), repeat)
        times["closed form"].append(t_cf)
        times["refined"].append(t_ref)
        cf_worse += farther(cf.sqdist, ref.sqdist, q)
        ref_worse += farther(ref.sqdist, cf.sqdist, q)
    med = {k: float(np.median(v)) for k, v in times.items()}
    mean = {k: float(np.mean(v)) for k, v in times.items()}
    n_loc = sum(len(q) for _, q in cases)
    print(f"{label}: {len(cases)} designs x {len(cases[0][1])} locations, best of {repeat}")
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
        bench(f"{name} example", *example_cases(name, args.designs), args.repeat)
    for scale in (1e-3, 1.0, 1e3):
        bench(f"planar_rr random task, translations x{scale:g}", *scaled_planar_cases(scale, args.designs),
              args.repeat)


if __name__ == "__main__":
    main()
