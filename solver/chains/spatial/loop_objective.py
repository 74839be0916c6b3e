"""The spatial 4C's outer objective compiled whole: design in, ``f``, gradient and nearest points out.

:func:`spatial_4c_objective` is :meth:`solver.synthesis.task.Problem.fun_grad` of a
``spatial_4c`` task in the refined mode at the default grid, from the last evaluation's
nearest points, written for numba, as :mod:`solver.chains.rotary.loop_objective` is the 4R's:
the design's matrices (:meth:`ClosedChain.matrices <solver.chains.protocol.ClosedChain.matrices>`),
the grid of crank angles on both branches with the slide ``d1`` solved per cell
(:func:`solver.chains.spatial.loop_kernels.spatial_closed_grid`), kept on one circuit, the
warm refinement with its circuit walk and the grid basins that may beat it
(:mod:`solver.nearest.loop_steps`, :func:`~solver.chains.spatial.loop_kernels.spatial_closed_refine`)
and the Lagrange gradient (:func:`~solver.chains.spatial.loop_kernels.spatial_closed_gradient`).
The numpy path calls the same compiled pieces between its own array steps, so the two agree
to rounding; the outer loop (:mod:`solver.descent.compiled`) and the Python driver both
descend this one, so they agree bit for bit.

As for the 4R (:meth:`LoopKernels.loop_points <solver.chains.protocol.LoopKernels.loop_points>`),
a point's ``joints`` (N, 3) are ``(theta, d1, branch)`` and the task ``q`` (N, 9) holds the
design's branch as a last column.
"""

from __future__ import annotations

import numpy as np

from solver.chains.rotary.loop_kernels import rotary_circuit_arcs
from solver.chains.spatial.dyad_kernels import _cc_frames, cc_follower_frames
from solver.chains.spatial.loop_kernels import (
    SpatialLoopKernels,
    spatial_closed_gradient,
    spatial_closed_grid,
    spatial_closed_refine,
)
from solver.compiled_algebra import congruence
from solver.descent.compiled import descent_kernel, descent_warm_up
from solver.jit import jit
from solver.nearest.loop_steps import challengers, keep_one_circuit, least_cells, nearest_rows, on_kept
from solver.shared import GRID_DEFAULT, NEWTON_MAX_STEPS, Array

GRID = GRID_DEFAULT["refined"][True]
"""Crank angles of the grid the compiled objective searches: the refined mode's default."""

_ANGLES = np.linspace(0.0, 2 * np.pi, GRID, endpoint=False)  # solver.nearest.points.joint_grid's
# SpatialFamily.link_P: the real part e1^2 + e2^2 and the dual part 2 (e1 e5 + e2 e6)
_LINK_P = np.zeros((2, 8, 8))
_LINK_P[0, 0, 0] = _LINK_P[0, 1, 1] = 1.0
_LINK_P[1, 0, 4] = _LINK_P[1, 4, 0] = _LINK_P[1, 1, 5] = _LINK_P[1, 5, 1] = 1.0


@jit
def spatial_4c_objective(params: Array, q: Array, warm_joints: Array, warm_sign: Array,
                         ) -> tuple[float, Array, Array, Array, Array, Array]:
    """``(f, grad (20,), joints (N, 3), sign (N,), D (N, 8), sqdist (N,))`` of a 4C at the task
    ``q`` (N, 9) from warm points ``warm_joints`` (N, 3) and ``warm_sign`` (N,), in the
    module's encoding; ``f`` is inf (and the points meaningless) where a location's circuit
    does not assemble.

    The steps are :func:`solver.nearest.nearest_points`' with a warm start: the grid of
    :data:`GRID` crank angles on each branch (slides solved per cell), kept on the circuit
    whose nearest cells sum least (the design's branch where the crank turns fully); each
    warm point on that circuit refined (the others from their best cell), and where a grid
    cell is nearer than the refined point, the least local minima of that point's grid
    refined beside it, the nearest taken (the first on a tie).  The circuits are those of
    the real closure, a spherical 4R's (:func:`rotary_circuit_arcs`).
    """
    N = q.shape[0]
    design_branch = q[0, 8]
    target = np.ascontiguousarray(q[:, :8])
    M1, dM1 = _cc_frames(params[:8])
    alpha, a = params[8], params[9]
    N2, dN2 = cc_follower_frames(params[10:18])
    alpha2, a2 = params[18], params[19]
    c = np.array([np.sin(alpha2 / 2) ** 2, a2 / 2 * np.sin(alpha2)])  # SpatialFamily.link_value
    dc = np.array([[np.sin(alpha2) / 2, 0.0], [a2 / 2 * np.cos(alpha2), np.sin(alpha2) / 2]])
    Q, K = np.empty((2, 8, 8)), np.empty((2, 8, 8))
    for e in range(2):
        Q[e] = congruence(N2, _LINK_P[e])
        K[e] = congruence(M1, Q[e])
    n = GRID
    grid = np.zeros((2 * n, 2))
    branch = np.empty(2 * n)
    for g in range(2 * n):
        grid[g, 0] = _ANGLES[g % n]
        branch[g] = 1.0 if g < n else -1.0
    sq, sign, slides = spatial_closed_grid(M1, K, c, alpha, a, grid, branch, target)
    ends, assembles = rotary_circuit_arcs(np.ascontiguousarray(K[0, :4, :4]), c[0], np.sin(alpha / 2),
                                          np.cos(alpha / 2))
    full_turn, kept = keep_one_circuit(sq, _ANGLES, branch, ends, assembles, design_branch)
    first, finite = least_cells(sq)
    if not finite:
        return np.inf, np.zeros(20), warm_joints, warm_sign, np.zeros((N, 8)), np.full(N, np.inf)
    # The warm points on the kept circuit, the others from their best cell at its best slide.
    joints, signs, rows = np.empty((N, 2)), np.empty(N), np.empty(N)
    for m in range(N):
        theta, b = warm_joints[m, 0], warm_joints[m, 2]
        if on_kept(theta, b, full_turn, kept, ends, assembles, design_branch):
            joints[m, 0], joints[m, 1], signs[m], rows[m] = theta, warm_joints[m, 1], warm_sign[m], b
        else:
            g = first[m]
            joints[m, 0], joints[m, 1], signs[m], rows[m] = grid[g, 0], slides[g, m, 0], sign[g, m], branch[g]
    step = 3.0 * 2 * np.pi / n
    out = spatial_closed_refine(M1, K, c, alpha, a, target, joints, signs, rows, step, NEWTON_MAX_STEPS)
    near_j, near_s, near_D, near_sq, near_b = out
    loc, cell = challengers(sq, n, first, near_sq)
    R = loc.size
    if R > N:  # the grid basins of the points whose least cell is nearer than their refined point
        cand_q, cand_j, cand_s, cand_b = np.empty((R, 8)), np.empty((R, 2)), np.empty(R), np.empty(R)
        for row in range(R):
            m, g = loc[row], cell[row]
            cand_q[row] = target[m]
            if row < N:
                cand_j[row, 0], cand_j[row, 1] = near_j[m, 0], near_j[m, 1]
                cand_s[row], cand_b[row] = near_s[m], near_b[m]
            else:
                cand_j[row, 0], cand_j[row, 1] = grid[g, 0], slides[g, m, 0]
                cand_s[row], cand_b[row] = sign[g, m], branch[g]
        res_j, res_s, res_D, res_sq, res_b = spatial_closed_refine(M1, K, c, alpha, a, cand_q, cand_j, cand_s,
                                                                   cand_b, step, NEWTON_MAX_STEPS)
        pick = nearest_rows(loc, res_sq, N)
        near_j, near_s, near_D, near_sq, near_b = res_j[pick], res_s[pick], res_D[pick], res_sq[pick], res_b[pick]
    f = near_sq.sum()
    points = np.empty((N, 3))
    for m in range(N):
        points[m, 0], points[m, 1], points[m, 2] = near_j[m, 0], near_j[m, 1], near_b[m]
    if not np.isfinite(f):
        return np.inf, np.zeros(20), points, near_s, near_D, near_sq
    r = np.empty((N, 8))
    for m in range(N):
        for i in range(8):
            r[m, i] = near_D[m, i] - near_s[m] * target[m, i]
    grad = spatial_closed_gradient(M1, dM1, K, c, alpha, a, Q, N2, dN2, _LINK_P, dc, np.ascontiguousarray(near_j),
                                   near_b, r, False)[0]
    return f, grad, points, near_s, near_D, near_sq


@jit
def spatial_4c_loop_objective(params: Array, q: Array, warm_joints: Array, warm_sign: Array,
                              best_joints: Array) -> tuple[float, Array, Array, Array, Array, Array]:
    """The 4C's loop objective (:mod:`solver.descent.compiled`): :func:`spatial_4c_objective`
    from the last evaluation's points (the least one's are not needed)."""
    return spatial_4c_objective(params, q, warm_joints, warm_sign)


def spatial_4c_kernels() -> SpatialLoopKernels:
    """The 4C's kernel record with its loop objective and that objective's compiled descent,
    cached as ``_descent_spatial_4c``, both in its warm-up calls."""
    descent = descent_kernel(spatial_4c_loop_objective, "spatial_4c")
    params = np.linspace(0.1, 1.0, 20)
    q = np.array([[0.1, 0.2, 0.3, 0.9, 0.0, 0.1, 0.2, 0.0, 1.0]])
    points = np.zeros((1, 3))
    warm_up = ((spatial_4c_loop_objective, (params, q, points, np.ones(1), points)),
               descent_warm_up(descent, params, q, 3))
    return SpatialLoopKernels(spatial_4c_loop_objective, descent, warm_up)
