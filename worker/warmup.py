"""The one warm-up of the solver's compiled kernels, for every program that runs the solver.

The workers, the API, the embedded mode and the command line load the kernels from numba's
cache before their first solve, so that no request or start pays for it. Once per install
the cache is empty and the load is a compile of minutes: each program then says so first, in
the same words, so that a user knows why it pauses.
"""

from __future__ import annotations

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
    return seconds
