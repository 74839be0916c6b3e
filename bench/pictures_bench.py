"""Time to draw a mechanism and to sample its motion, for every chain, on one core.

Each chain's example (``examples/<chain>.json``) is solved with a few seeded starts; then the
best design is drawn as SVG and as PNG (:func:`solver.plot.design_picture`) and sampled along
its circuit (:func:`solver.synthesis.motion.motion`, 120 samples), each ``--repeat`` times.  Printed per
chain: the median seconds of each and the SVG's size.  These are the costs of the API's
``plot.svg``, ``plot.png`` and ``motion`` routes, which run in the API process.

    python bench/pictures_bench.py [--starts 2] [--repeat 3] [--chains planar_rr ...]
"""

from __future__ import annotations

import common  # noqa: F401  # first: it pins one core before numpy loads

# isort: split

import argparse
import json
import statistics
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

from solver.plot import design_picture
from solver.synthesis.motion import motion, solution_request
from solver.synthesis.multistart import solve
from solver.synthesis.schema import parse_evaluate, parse_synthesis

ROOT = Path(__file__).resolve().parents[1]
CHAINS = ["planar_rr", "planar_4r", "spherical_rr", "spherical_4r", "spatial_cc", "spatial_4c"]


def median_time(fn: Callable[[], Any], repeat: int) -> tuple[float, Any]:
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--starts", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--chains", nargs="+", default=CHAINS)
    args = parser.parse_args()
    print(f"{'chain':<14}{'svg s':>8}{'png s':>8}{'motion s':>10}{'svg KB':>8}")
    for chain in args.chains:
        body = json.loads((ROOT / "examples" / f"{chain}.json").read_text()) | {"starts": args.starts}
        result = solve(parse_synthesis(body))
        request = parse_evaluate(solution_request(result, body["locations"], 1))
        t_svg, svg = median_time(partial(design_picture, request, "svg"), args.repeat)
        t_png, _ = median_time(partial(design_picture, request, "png"), args.repeat)
        t_motion, _ = median_time(partial(motion, request, 120), args.repeat)
        print(f"{chain:<14}{t_svg:>8.3f}{t_png:>8.3f}{t_motion:>10.3f}{len(svg) / 1000:>8.1f}")


if __name__ == "__main__":
    main()
