"""The fan-in's cost of assessing every four-bar in each of its drivings (issue 20, item 1).

For each closed chain, the example's starts are run once, then merged by ``summarize`` (the
fan-in: de-duplication, and the defects of every distinct motion) twice in one process:
with the chain's drivings (``O`` and ``C``: the second searched afresh on the swapped
manifold) and with ``O`` alone, the baseline (what the fan-in did before).  Printed per
chain: the starts, the distinct solutions, both fan-in times (the best of ``--repeat``) and
their ratio, and how many solutions the second driving made buildable.

    python bench/drivings_bench.py [--chains planar_4r spherical_4r spatial_4c] [--starts 64]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import bench.common  # noqa: E402, F401  (one core)
from solver.chains import CHAINS  # noqa: E402
from solver.synthesis.multistart import prepare, run_start, summarize  # noqa: E402
from solver.synthesis.schema import parse_synthesis  # noqa: E402


def fan_in(task: object, starts: list[dict], repeat: int) -> tuple[float, dict]:
    best = float("inf")
    result: dict = {}
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = summarize(task, starts, 0.0)  # type: ignore[arg-type]
        best = min(best, time.perf_counter() - t0)
    return best, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--chains", nargs="+", default=["planar_4r", "spherical_4r", "spatial_4c"])
    parser.add_argument("--starts", type=int, default=64)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    print(f"{'chain':<13} {'starts':>6} {'solutions':>9} {'O only s':>9} {'O and C s':>9} {'ratio':>6} "
          f"{'buildable O':>11} {'buildable any':>13}")
    for name in args.chains:
        body = json.loads((ROOT / "examples" / f"{name}.json").read_text())
        body.pop("initial_guesses", None)
        task = prepare(parse_synthesis(body | {"starts": args.starts, "seed": 1}))
        starts = [run_start(task, i) for i in range(task.total_starts)]
        chain = CHAINS[name]
        both = chain.drivings
        try:
            chain.drivings = ("O",)  # type: ignore[attr-defined]
            alone, before = fan_in(task, starts, args.repeat)
        finally:
            chain.drivings = both  # type: ignore[attr-defined]
        with_c, after = fan_in(task, starts, args.repeat)
        built_o = sum(s["defects"]["buildable"] for s in before["solutions"])
        built = sum(s["defects"]["buildable"] for s in after["solutions"])
        print(f"{name:<13} {len(starts):>6} {len(after['solutions']):>9} {alone:>9.3f} {with_c:>9.3f} "
              f"{with_c / alone:>6.2f} {built_o:>11} {built:>13}")


if __name__ == "__main__":
    main()
