"""A chain's compiled numerics, offered as data on the chain.

Like ``scipy.spatial.distance``'s one record per metric with its Python and its compiled
function, every chain carries one record of the compiled kernels it has: an open chain a
:class:`DyadKernels`, a closed chain a :class:`~solver.chains.protocol.LoopKernels`.  The numpy reference is the
chain's own (:mod:`solver.chains.protocol`, :mod:`solver.nearest`); a kernel computes the
same numbers faster, and the solver asks the record instead of a table keyed by the
chain's name.  A record answers None where the chain has no such kernel, where numba is
missing (as plain Python the kernels are slower than the reference) or where
:data:`solver.jit.ENABLED` is off, so the reference runs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from solver import jit as switch
from solver.shared import NEWTON_MAX_STEPS, Array, Nearest

Points = tuple[Array, Array, Array, Array]
"""``(joints (N, n_joints), sign (N,), D (N, k), sqdist (N,))``: nearest points as arrays."""

Evaluation = tuple[float, Array, Array, Array, Array, Array]
"""``(f, grad (n_params,), joints, sign, D, sqdist)``: an objective with its nearest points."""

ExactKernel = Callable[[Array, Array], Evaluation]
"""``(params, q (N, k)) -> Evaluation`` from exact nearest points (no warm start needed)."""

WarmKernel = Callable[[Array, Array, Array, Array, int], Evaluation]
"""``(params, q, joints, sign, max_steps) -> Evaluation`` from warm nearest points."""

GridKernel = Callable[[Array, Array, Array, bool], tuple[Array, Array, Array]]
"""``(params, grid (G, n_joints), q (N, k), full) -> (sq (G, N), sign, slides)``."""

WarmUp = tuple[Callable[..., Any], tuple[Any, ...]]
"""A kernel and tiny arguments of the types the solver passes it (:mod:`solver.warmup`)."""


def read_only(a: Array) -> Array:
    """A read-only float64 copy of ``a``: numba compiles read-only arrays apart from writable
    ones, and the solver passes its joint grids read-only (:func:`solver.nearest.joint_grid`),
    so a warm-up must too (a kernel warmed on a writable grid was loaded again from the disk
    cache by every forked horse, which made a ``planar_4r`` start in a worker about 1.4x as
    long as in one process)."""
    out = np.array(a, dtype=np.float64)
    out.setflags(write=False)
    return out


def _contiguous(a: Array) -> Array:
    # Contiguous float64 always: another layout would compile another specialisation.
    return np.ascontiguousarray(a, dtype=np.float64)


@dataclass(frozen=True)
class DyadKernels:
    """The compiled kernels of an open chain (an RR or CC dyad).

    Attributes
    ----------
    exact : ExactKernel or None
        The objective and its exact nearest points: what reports and ``evaluate`` use.
    exact_in_loop : bool
        Whether the outer loop descends ``exact`` (a function of the design alone); where
        False, the loop follows warm nearest points through ``warm``.
    warm : WarmKernel or None
        The outer loop's objective from the last evaluation's nearest points.
    warm_points : int
        How many sets of warm joints ``warm`` takes side by side: 2 where it also needs the
        least evaluation's (a line search's rejected trial must not make it lose the
        iterate's basin), else 1.
    refines : bool
        Whether ``warm`` at unit angle steps is also :func:`solver.nearest.refine` of the
        chain's rows.
    grid : GridKernel or None
        The grid search's distances.
    descent : callable or None
        The whole outer loop compiled (:func:`solver.descent.compiled.descent_kernel`).
    warm_up : tuple of WarmUp
        Every kernel above with tiny arguments, for :func:`solver.warmup.warm_kernels`.
    """

    exact: ExactKernel | None = None
    exact_in_loop: bool = False
    warm: WarmKernel | None = None
    warm_points: int = 1
    refines: bool = False
    grid: GridKernel | None = None
    descent: Callable[..., Any] | None = None
    warm_up: tuple[WarmUp, ...] = field(default=())

    def nearest(self) -> Callable[[Array, Array], Points] | None:
        """``(params, q) -> Points``: the exact nearest points, compiled, or None."""
        exact = self.exact
        if exact is None or not switch.on():
            return None
        return lambda params, q: exact(_contiguous(params), _contiguous(q))[2:]

    def objective(self) -> Callable[[Array, Array], tuple[float, Array]] | None:
        """``(params, q) -> (f, grad)`` that the outer loop descends, compiled, or None."""
        exact = self.exact
        if exact is None or not self.exact_in_loop or not switch.on():
            return None

        def fun_grad(params: Array, q: Array) -> tuple[float, Array]:
            f, grad = exact(_contiguous(params), _contiguous(q))[:2]
            return float(f), grad

        return fun_grad

    def warm_objective(self) -> Callable[[Array, Array, Nearest, Nearest], tuple[float, Array, Nearest]] | None:
        """``(params, q, warm, best) -> (f, grad, nearest)``: the outer loop's objective from
        the last evaluation's nearest points (``warm``) and the least one's (``best``), as
        :attr:`warm_points` says, compiled, or None."""
        kernel = self.warm
        if kernel is None or not switch.on():
            return None
        both = self.warm_points == 2

        def objective(params: Array, q: Array, warm: Nearest, best: Nearest) -> tuple[float, Array, Nearest]:
            joints = np.hstack([warm.joints, best.joints]) if both else warm.joints
            f, grad, near = _from_warm(kernel, params, q, joints, warm.sign, NEWTON_MAX_STEPS)
            return f, grad, near

        return objective

    def refine(self) -> Callable[[Array, Array, Array, Array, int], Nearest] | None:
        """``(params, q, joints, sign, max_steps) -> Nearest``: :func:`solver.nearest.refine`
        of the chain's rows (N,) at unit angle steps, compiled, or None."""
        kernel = self.warm
        if kernel is None or not self.refines or not switch.on():
            return None
        return lambda params, q, joints, sign, max_steps: _from_warm(kernel, params, q, joints, sign, max_steps)[2]

    def grid_distances(self) -> Callable[[Array, Array, Array, bool], tuple[Array, Array | None, Array | None]] | None:
        """``(params, grid, q, full) -> (sq, sign, slides)`` of the grid search, compiled, or
        None; without ``full``, ``sign`` and ``slides`` are None."""
        kernel = self.grid
        if kernel is None or not switch.on():
            return None

        def distances(params: Array, grid: Array, q: Array, full: bool) -> tuple[Array, Array | None, Array | None]:
            sq, sign, slides = kernel(_contiguous(params), _contiguous(grid), _contiguous(q), full)
            return (sq, sign, slides) if full else (sq, None, None)

        return distances

    def compiled_descent(self) -> Callable[..., Any] | None:
        """The compiled outer loop, or None where it is off (:data:`solver.jit.LOOP_ENABLED`)."""
        return self.descent if switch.on() and switch.LOOP_ENABLED else None


def _from_warm(kernel: WarmKernel, params: Array, q: Array, joints: Array, sign: Array,
               max_steps: int) -> tuple[float, Array, Nearest]:
    """One call of a warm kernel: ``(f, grad, nearest points)``."""
    f, grad, out, out_sign, D, sq = kernel(_contiguous(params), _contiguous(q), _contiguous(joints),
                                           _contiguous(sign), max_steps)
    return float(f), grad, Nearest(out, out_sign, D, sq)
