"""What the solver benchmarks share: one core, and the time to reach the best."""

from __future__ import annotations

import math
import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # one core per run; set before numpy is first imported


def time_to_best(t_start: float, p: float) -> float:
    """Time to reach the best with 99% probability from starts that reach it with rate p:
    ``t_start * ceil(log(0.01) / log(1 - p))``."""
    if p <= 0:
        return math.inf
    if p >= 1:
        return t_start
    return t_start * math.ceil(math.log(0.01) / math.log(1 - p))
