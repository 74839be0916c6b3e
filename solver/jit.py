"""The one switch between compiled and plain-Python numerics.

``jit`` is ``numba.njit(cache=True)``: a process compiles a function once per install and
later processes load it from numba's on-disk cache.  Without numba, or with
``MOTIONSYNTH_NO_JIT=1``, it returns the function unchanged, so the same code runs as plain
Python (what the tests compare the compiled path against).
"""

from __future__ import annotations

import os
from collections.abc import Callable

try:
    if os.environ.get("MOTIONSYNTH_NO_JIT", "") not in ("", "0"):
        raise ImportError("MOTIONSYNTH_NO_JIT is set")
    import numba

    def jit(fn: Callable) -> Callable:
        return numba.njit(cache=True, fastmath=False)(fn)

    COMPILED = True
except ImportError:

    def jit(fn: Callable) -> Callable:
        return fn

    COMPILED = False
