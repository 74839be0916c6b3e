"""motionsynth's solver: approximate motion synthesis by constraint manifold fitting.

A chain's constraint manifold in the image space of displacements is fitted to the desired
image points by nested optimisation (Larochelle, DETC2003): the nearest manifold point of
each location inside (:mod:`solver.nearest`), a variable-metric descent on the design outside
(:mod:`solver.descent`), from many starts (:mod:`solver.synthesis`).  The chains, one record
each, are in :mod:`solver.chains`.
"""

from __future__ import annotations

from typing import Any

__all__ = ["warm_kernels"]


def __getattr__(name: str) -> Any:
    # Lazily, so that importing a light module (solver.errors) loads no chain and no numba.
    if name == "warm_kernels":
        from solver.warmup import warm_kernels

        return warm_kernels
    raise AttributeError(f"module 'solver' has no attribute {name!r}")
