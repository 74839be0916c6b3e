"""The one switch between compiled and plain-Python numerics.

``jit`` is ``numba.njit(cache=True)``: a process compiles a function once per install and
later processes load it from numba's on-disk cache.  Without numba, or with
``MOTIONSYNTH_NO_JIT=1``, it returns the function unchanged, so the same code runs as plain
Python (what the tests compare the compiled path against).

:data:`ENABLED` and :data:`LOOP_ENABLED` choose, at run time, whether the solver uses the
compiled kernels at all and whether the open chains' outer loop runs compiled: switches for
the benches and the tests that compare each path with the numpy reference.
"""

from __future__ import annotations

import os
import types
from collections.abc import Callable
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

ENABLED = True
"""Whether the chains offer their compiled kernels (where :data:`COMPILED`)."""

LOOP_ENABLED = True
"""Whether the open chains' outer loop runs compiled (where the kernels are on); off, their
compiled objectives are driven by the Python BFGS driver."""

try:
    if os.environ.get("MOTIONSYNTH_NO_JIT", "") not in ("", "0"):
        raise ImportError("MOTIONSYNTH_NO_JIT is set")
    import numba

    def jit(fn: F) -> F:
        # numba's stubs say Dispatcher[F]: it is called as ``fn`` is, all that the solver does with it.
        return numba.njit(cache=True, fastmath=False)(fn)  # type: ignore[return-value]  # called as fn

    COMPILED = True
except ImportError:

    def jit(fn: F) -> F:
        return fn

    COMPILED = False


def on() -> bool:
    """Whether compiled kernels are to be used now: numba is there and :data:`ENABLED`."""
    return COMPILED and ENABLED


def jit_bound(template: F, name: str, **names: Any) -> F:
    """``template`` compiled with some of its global names bound to other functions.

    One generic kernel (the open chains' compiled descent) calls a chain's own objective by
    a global name.  numba caches a function that calls another compiled function through a
    global, but not one that takes it as an argument or a closure variable (it compiles
    those again in every process), so each chain gets its own copy of the template's code
    with that global bound, cached under its own name ``<template>_<name>``.

    Parameters
    ----------
    template : callable
        A plain Python function whose code refers to ``names`` as globals.
    name : str
        What tells this copy's cache entry from the others'.
    **names
        The globals to bind, e.g. ``objective=planar_rr_loop_objective``.
    """
    scope = dict(template.__globals__)
    scope.update(names)
    fn = types.FunctionType(template.__code__, scope, f"{template.__name__}_{name}",
                            template.__defaults__, template.__closure__)
    fn.__qualname__ = f"{template.__qualname__}_{name}"
    fn.__doc__ = template.__doc__
    fn.__module__ = template.__module__
    # ``fn`` is the template's code under another name and globals, so it has the template's signature.
    return jit(fn)  # type: ignore[return-value]  # a FunctionType with the template's signature
