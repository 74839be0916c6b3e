"""Compile every kernel of the solver once, or load it from numba's cache, before work starts.

Each module with kernels lists them with tiny arguments of the types the solver passes them
(its ``WARM_UP``), and each chain carries its own (``chain.warm_up``: the records of
:mod:`solver.chains.kernels`), so this module knows no chain: it calls what the registry
and the shared modules list.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any, Protocol, cast

from solver.chains import CHAINS
from solver.chains.kernels import WarmUp
from solver.descent import compiled
from solver.jit import COMPILED
from solver.nearest import grid_kernels

COMPILING = "compiling the solver's kernels, once per install (up to a few minutes)..."
"""What a program tells its user before a compile (see :func:`warm_kernels`)."""

_warm = False


def warm_up_calls() -> list[WarmUp]:
    """Every compiled kernel with tiny arguments, each call once (chains share some)."""
    calls: dict[int, WarmUp] = {}
    for call in (*compiled.WARM_UP, *grid_kernels.WARM_UP,
                 *(c for chain in CHAINS.values() for c in chain.warm_up)):
        calls.setdefault(id(call), call)
    return list(calls.values())


def cache_ready() -> bool:
    """Whether numba's on-disk cache holds every kernel, so that :func:`warm_kernels` only
    loads them (a second or two) instead of compiling them (minutes on one slow core).

    True without numba: there is nothing to compile.
    """
    if not COMPILED:
        return True
    try:
        return all(os.path.exists(_index_path(k)) for k, _ in warm_up_calls())
    except AttributeError:  # another numba's internals: assume the worst, say it compiles
        return False


class _CacheFile(Protocol):
    _index_path: str


class _Cache(Protocol):
    _cache_file: _CacheFile


class _CachedDispatcher(Protocol):
    """The private attributes of a numba ``Dispatcher`` compiled with ``cache=True`` that
    say where its on-disk cache index is (numba's internals: its stubs omit them)."""

    _cache: _Cache


def _index_path(kernel: Callable[..., Any]) -> str:
    """Where numba keeps ``kernel``'s cache index; AttributeError where numba lays it out
    otherwise (or ``kernel`` is not compiled)."""
    return cast(_CachedDispatcher, kernel)._cache._cache_file._index_path


def warm_kernels(on_compile: Callable[[str], Any] | None = None) -> float:
    """Compile every kernel, or load it from numba's cache, on tiny inputs: the seconds taken.

    Workers and the API call this when they start, and the CLI and the embedded mode before
    their first solve, so that no request pays for the compilation; later calls in the
    process return 0 at once. ``on_compile(COMPILING)`` is called first when the cache lacks
    the kernels (:func:`cache_ready`), so that the caller can say why it pauses.
    """
    global _warm
    if _warm:
        return 0.0
    if on_compile is not None and not cache_ready():
        on_compile(COMPILING)
    t0 = time.perf_counter()
    for kernel, args in warm_up_calls():
        kernel(*args)
    _warm = True
    return time.perf_counter() - t0
