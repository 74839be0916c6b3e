"""The one warm-up of the solver's compiled kernels, for every program that runs the solver.

The workers, the API, the embedded mode and the command line load the kernels from numba's
cache before their first solve, so that no request or start pays for it. Once per install
the cache is empty and the load is a compile of minutes: each program then says so first, in
the same words, so that a user knows why it pauses.
"""

from __future__ import annotations

import gc
import logging
import sys

from solver.warmup import warm_kernels

log = logging.getLogger(__name__)


def _say(message: str) -> None:
    print(f"motionsynth: {message}", file=sys.stderr, flush=True)


def warm_solver(*, quiet: bool = False) -> float:
    """Load the solver's compiled kernels, compiling them first if the cache lacks them.

    Parameters
    ----------
    quiet : bool, optional
        Print nothing, not even before a compile (``motionsynth solve --quiet``).

    Returns
    -------
    float
        Seconds taken; 0 once this process has warmed them.
    """
    seconds = warm_kernels(None if quiet else _say)
    log.info("solver kernels ready in %.1f s", seconds)
    freeze_loaded_heap()
    return seconds


def freeze_loaded_heap() -> None:
    """Move every object alive now out of the garbage collector's reach (``gc.freeze``).

    The loaded solver (numpy, scipy, numba's kernels) is some 190,000 objects that live as
    long as the process, and a full collection walks them all: 85 ms on a quiet core. In
    the API such a pause, under load, held every request in flight: at 100 POST/s beside
    busy workers a run's p99 was 0.1-0.3 s, from a p50 of 10 ms (``python
    bench/service_bench.py --only latency``). In a worker, a horse's collections then leave
    the pages it shares with its parent unwritten, so they stay shared.
    """
    gc.collect()
    gc.freeze()
