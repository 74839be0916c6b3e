"""Chunk lengths of the shipped examples (not a test): what the timeouts must allow.

For each ``examples/*.json``, the wall time of its first chunk (``MOTIONSYNTH_CHUNK_SIZE``
starts, 8 by default) in one process, and its longest start. ``docker-compose.yml``'s
``stop_grace_period`` and ``MOTIONSYNTH_JOB_TIMEOUT`` are set from these figures
(tests/service/test_compose.py holds the longest chunk measured).

Usage::

    python bench/chunk_bench.py [--chunk-size 8]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import common  # noqa: F401  (one BLAS thread, before numpy loads)

from solver.synthesis.multistart import prepare, run_start
from solver.synthesis.schema import parse_synthesis
from worker import constants as c

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--chunk-size", type=int, default=None,
                        help="starts per chunk (default: the service's per chain)")
    args = parser.parse_args(argv)
    print(f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start")
    longest = ("", 0.0)
    for path in sorted(EXAMPLES.glob("*.json")):
        task = prepare(parse_synthesis(json.loads(path.read_text())))
        times = []
        size = args.chunk_size or c.chunk_size_for(task.chain.name)
        for index in range(min(size, task.total_starts)):
            t0 = time.perf_counter()
            run_start(task, index)
            times.append(time.perf_counter() - t0)
        print(
            f"  {path.name:18s} chunk of {len(times)} starts {sum(times):7.2f} s"
            f"   longest start {max(times):6.2f} s"
        )
        if sum(times) > longest[1]:
            longest = (path.name, sum(times))
    print(f"longest chunk: {longest[0]}, {longest[1]:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
