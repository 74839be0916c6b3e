"""Closed-form nearest points against the grid-and-Newton searches, per call.

Cases: for each RR dyad, the example task's 10 locations (``examples/<chain>.json``, through
``parse_synthesis`` and ``prepare``) with ``--designs`` designs from the family's
``sample_dyad``; then planar random tasks of 10 locations with translations of size 1e-3, 1
and 1e3 (image points made with length 1), each with a design from ``sample_dyad``.

Paths: the closed form (the chain's ``exact``: :mod:`solver.chains.rotary.exact`), the outer loop's
refined search (:func:`solver.nearest.nearest_points`, no warm start) and the reported
design's global search (:func:`solver.nearest.global_nearest`, with the task's spread).  Each
call gets a fresh manifold (so every path pays for ``M``) and the best of ``--repeat``
timings.  Prints the median and mean time per call, the ratios to the closed form, and how
many locations each search put farther than the closed form, or the closed form farther
than it, by more than 1e-12 relative plus the rounding of ``|D - q|^2``
(``8 eps |D - q| (1 + |q|)``: a distance of 1e-8 is only known to about 1e-12 of itself).

    python bench/closed_form_bench.py [--designs 200] [--repeat 3]
"""

from __future__ import annotations

from common import time_to_best  # noqa: F401  # first: it pins one core before numpy loads

# isort: split

import argparse
import json
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from solver.algebra import planar_quaternion_from_pose
from solver.chains import Chain
from solver.chains.planar.family import PLANAR_RR
from solver.nearest import Nearest, global_nearest, nearest_points
from solver.synthesis.schema import parse_synthesis
from solver.synthesis.task import prepare

ROOT = Path(__file__).resolve().parents[1]
Array = NDArray[np.float64]
RELATIVE = 1e-12

Case = tuple[Array, Array, float]
"""A design's parameters, the task's image points (N, k) and its spread in image units."""


def example_cases(chain_name: str, designs: int) -> tuple[Chain, list[Case]]:
    """The example task's image points and ``designs`` designs from ``sample_dyad``."""
    task = prepare(parse_synthesis(json.loads((ROOT / "examples" / f"{chain_name}.json").read_text())))
    rng = np.random.default_rng(0)
    fam = task.chain.family
    return task.chain, [(fam.sample_dyad(rng, task.q), task.q, task.spread) for _ in range(designs)]


def scaled_planar_cases(scale: float, designs: int) -> tuple[Chain, list[Case]]:
    """Random planar tasks of 10 locations, translations of size ``scale`` and angles of any
    size, each with a design from ``sample_dyad``."""
    rng = np.random.default_rng(1)
    fam = PLANAR_RR.family
    cases = []
    for _ in range(designs):
        q = planar_quaternion_from_pose(*(rng.normal(0.0, scale, 10) for _ in range(2)),
                                        rng.uniform(-np.pi, np.pi, 10))
        origins = fam.origins(q)
        spread = float(np.sqrt(((origins - origins.mean(0)) ** 2).sum(1).mean()))
        cases.append((fam.sample_dyad(rng, q), q, spread))
    return PLANAR_RR, cases


def best_time(call: Callable[[], Nearest | None], repeat: int) -> tuple[float, Nearest]:
    """The best of ``repeat`` timings of ``call`` (seconds) and its result."""
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = call()
        best = min(best, time.perf_counter() - t0)
    assert out is not None
    return best, out


def farther(a: Array, b: Array, q: Array) -> int:
    """How many of the distances ``a`` exceed ``b`` beyond 1e-12 relative and rounding."""
    size = 1.0 + np.abs(q).max(1)
    rounding = 8 * np.finfo(float).eps * np.sqrt(b) * size + (1e-15 * size) ** 2
    return int((a > b * (1 + RELATIVE) + rounding).sum())


def bench(label: str, chain: Chain, cases: list[Case], repeat: int) -> None:
    """Print the figures of one set of cases (module docstring)."""
    paths: dict[str, Callable[[Array, Array, float], Nearest | None]] = {
        "closed form": lambda p, q, spread: chain.exact(chain.manifold(p), q),
        "refined": lambda p, q, spread: nearest_points(chain.manifold(p), q),
        "global": lambda p, q, spread: global_nearest(chain.manifold(p), q, spread=spread),
    }
    times: dict[str, list[float]] = {k: [] for k in paths}
    worse = {k: [0, 0] for k in paths if k != "closed form"}  # [it, closed form] farther
    for p, q, spread in cases:
        out = {}
        for k, path in paths.items():
            t, out[k] = best_time(partial(path, p, q, spread), repeat)
            times[k].append(t)
        cf = out["closed form"].sqdist
        for k, counts in worse.items():
            counts[0] += farther(out[k].sqdist, cf, q)
            counts[1] += farther(cf, out[k].sqdist, q)
    med = {k: float(np.median(v)) for k, v in times.items()}
    mean = {k: float(np.mean(v)) for k, v in times.items()}
    n_loc = sum(len(q) for _, q, _ in cases)
    print(f"{label}: {len(cases)} designs x {len(cases[0][1])} locations, best of {repeat}")
    for k in paths:
        ratio = "" if k == "closed form" else (
            f"   / closed form: median {med[k] / med['closed form']:5.1f}x, "
            f"mean {mean[k] / mean['closed form']:5.1f}x")
        print(f"  {k:12s} median {med[k] * 1e3:7.3f} ms, mean {mean[k] * 1e3:7.3f} ms per call{ratio}")
    for k, (it, closed) in worse.items():
        print(f"  {k} farther than closed form: {it} of {n_loc} locations; "
              f"closed form farther than {k}: {closed}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--designs", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    for name in ("planar_rr", "spherical_rr"):
        bench(f"{name} example", *example_cases(name, args.designs), args.repeat)
    for scale in (1e-3, 1.0, 1e3):
        bench(f"planar_rr random task, translations x{scale:g}",
              *scaled_planar_cases(scale, args.designs), args.repeat)


if __name__ == "__main__":
    main()
