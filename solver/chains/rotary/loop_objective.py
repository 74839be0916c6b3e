"""The 4R chains' outer objective compiled whole: design in, ``f``, gradient and nearest points out.

:func:`rotary_4r_objective` is :meth:`solver.synthesis.task.Problem.fun_grad` of a
``planar_4r`` or ``spherical_4r`` task in the refined mode at the default grid, from the last
evaluation's nearest points, written for numba: the design's matrices
(:meth:`ClosedChain.matrices <solver.chains.protocol.ClosedChain.matrices>`), the grid search
on one circuit (:func:`solver.nearest.points._search_grid`, :func:`~solver.nearest.points._one_circuit`),
the warm refinement with the grid basins that may beat it
(:func:`~solver.nearest.points._refine_from_warm`: the crank Newton and the circuit walk of
:func:`solver.chains.rotary.loop_kernels.rotary_closed_refine`) and the Lagrange gradient
(:func:`~solver.chains.rotary.loop_kernels.rotary_closed_gradient`).  The numpy path calls the
same compiled pieces between its own array steps, so the two agree to rounding (the design's
matrices are summed in another order); the outer loop (:mod:`solver.descent.compiled`) and the
Python driver both descend this one, so they agree bit for bit.

The loop's interface (:data:`solver.descent.compiled.LoopObjective`) carries joints, signs,
``D`` and distances; a closed chain's points also carry their branch, and its design one.  So
here a point's ``joints`` (N, 2) are ``(theta, branch)``, and the task ``q`` (N, 5) holds the
design's branch as a last column (:class:`RotaryLoopKernels
<solver.chains.rotary.loop_kernels.RotaryLoopKernels>` converts).
"""

from __future__ import annotations

import numpy as np

from solver.chains.protocol import RotaryFamily
from solver.chains.rotary.exact_kernels import _frames, _planar_frames, _spherical_frames
from solver.chains.rotary.loop_kernels import (
    RotaryLoopKernels,
    rotary_circuit_arcs,
    rotary_closed_gradient,
    rotary_closed_grid,
    rotary_closed_refine,
)
from solver.compiled_algebra import congruence, zy_rotation_kernel
from solver.descent.compiled import LoopObjective, descent_kernel, descent_warm_up
from solver.jit import jit
from solver.nearest.loop_steps import challengers, keep_one_circuit, least_cells, nearest_rows, on_kept
from solver.shared import GRID_DEFAULT, NEWTON_MAX_STEPS, Array

GRID = GRID_DEFAULT["refined"][True]
"""Crank angles of the grid the compiled objective searches: the refined mode's default."""

_ANGLES = np.linspace(0.0, 2 * np.pi, GRID, endpoint=False)  # solver.nearest.points.joint_grid's
_CONJ = np.array([-1.0, -1.0, -1.0, 1.0])
_LINK_P = np.diag([1.0, 1.0, 0.0, 0.0])  # both families' link_P[0]: e1^2 + e2^2 = c


@jit
def _follower(spherical: bool, p: Array) -> tuple[Array, Array, float, float]:
    """``N2 = G+(g2*) H-(h2*)``, ``dN2`` (5, 4, 4) and the link value ``c`` with ``dc/dlink``
    of the second dyad ``p`` (5,) (:meth:`ClosedChain.matrices`)."""
    if spherical:
        g, dg = zy_rotation_kernel(p[0], p[1])
        h, dh = zy_rotation_kernel(p[2], p[3])  # the moving frame is a conjugate: h* is z y
        N2, dN2 = _frames(g * _CONJ, dg * _CONJ, h, dh, False)
        return N2, dN2, np.sin(p[4] / 2) ** 2, np.sin(p[4]) / 2
    g = np.array([p[0] / 2, p[1] / 2, 0.0, 1.0]) * _CONJ
    h = np.array([p[2] / 2, p[3] / 2, 0.0, 1.0]) * _CONJ
    dg = np.zeros((2, 4))
    dg[0, 0], dg[1, 1] = 0.5, 0.5
    dg = dg * _CONJ
    N2, dN2 = _frames(g, dg, h, dg, True)
    return N2, dN2, p[4] ** 2 / 4, p[4] / 2


@jit
def rotary_4r_objective(spherical: bool, params: Array, q: Array, warm_joints: Array, warm_sign: Array,
                        ) -> tuple[float, Array, Array, Array, Array, Array]:
    """``(f, grad (10,), joints (N, 2), sign (N,), D (N, 4), sqdist (N,))`` of a planar or
    (``spherical``) spherical 4R at the task ``q`` (N, 5) from warm points ``warm_joints``
    (N, 2) and ``warm_sign`` (N,), in the module's encoding; ``f`` is inf (and the points
    meaningless) where a location's circuit does not assemble.

    The steps are :func:`solver.nearest.nearest_points`' with a warm start: the grid of
    :data:`GRID` crank angles on each branch, kept on the circuit whose nearest cells sum
    least (the design's branch where the crank turns fully); each warm point on that circuit
    refined (the others from their best cell, as is a warm point of branch 0: none), and
    where a grid cell is nearer than the refined point, the :data:`CANDIDATES` least local
    minima of that point's grid refined beside it, the nearest taken (the first on a tie).
    """
    N = q.shape[0]
    design_branch = q[0, 4]
    target = np.ascontiguousarray(q[:, :4])
    if spherical:
        M1, dM1, link = _spherical_frames(params[:5])
    else:
        M1, dM1, link = _planar_frames(params[:5])
    L1, L2, dL1, dL2 = link[0], link[1], link[2], link[3]
    N2, dN2, c, dc = _follower(spherical, params[5:])
    Q = congruence(N2, _LINK_P)
    K = congruence(M1, Q)
    n = GRID
    grid = np.empty((2 * n, 1))
    branch = np.empty(2 * n)
    for g in range(2 * n):
        grid[g, 0] = _ANGLES[g % n]
        branch[g] = 1.0 if g < n else -1.0
    sq, sign = rotary_closed_grid(M1, K, c, L1, L2, grid, branch, target)
    ends, assembles = rotary_circuit_arcs(K, c, L1, L2)
    full_turn, kept = keep_one_circuit(sq, _ANGLES, branch, ends, assembles, design_branch)
    first, finite = least_cells(sq)
    if not finite:
        return np.inf, np.zeros(10), warm_joints, warm_sign, np.zeros((N, 4)), np.full(N, np.inf)
    # The warm points on the kept circuit, the others (and those of branch 0: no warm point,
    # a cold evaluation's) from their best cell.
    joints, signs, rows = np.empty((N, 1)), np.empty(N), np.empty(N)
    for m in range(N):
        theta, b = warm_joints[m, 0], warm_joints[m, 1]
        if b != 0 and on_kept(theta, b, full_turn, kept, ends, assembles, design_branch):
            joints[m, 0], signs[m], rows[m] = theta, warm_sign[m], b
        else:
            joints[m, 0], signs[m], rows[m] = grid[first[m], 0], sign[first[m], m], branch[first[m]]
    step = 3.0 * 2 * np.pi / n
    out = rotary_closed_refine(M1, K, c, L1, L2, target, joints, signs, rows, step, NEWTON_MAX_STEPS)
    near_j, near_s, near_D, near_sq, near_b = out
    loc, cell = challengers(sq, n, first, near_sq)
    R = loc.size
    if R > N:  # the grid basins of the points whose least cell is nearer than their refined point
        cand_q, cand_j, cand_s, cand_b = np.empty((R, 4)), np.empty((R, 1)), np.empty(R), np.empty(R)
        for row in range(R):
            m, g = loc[row], cell[row]
            cand_q[row] = target[m]
            if row < N:
                cand_j[row, 0], cand_s[row], cand_b[row] = near_j[m, 0], near_s[m], near_b[m]
            else:
                cand_j[row, 0], cand_s[row], cand_b[row] = grid[g, 0], sign[g, m], branch[g]
        res_j, res_s, res_D, res_sq, res_b = rotary_closed_refine(M1, K, c, L1, L2, cand_q, cand_j, cand_s, cand_b,
                                                                  step, NEWTON_MAX_STEPS)
        pick = nearest_rows(loc, res_sq, N)
        near_j, near_s, near_D, near_sq, near_b = res_j[pick], res_s[pick], res_D[pick], res_sq[pick], res_b[pick]
    f = near_sq.sum()
    points = np.empty((N, 2))
    for m in range(N):
        points[m, 0], points[m, 1] = near_j[m, 0], near_b[m]
    if not np.isfinite(f):
        return np.inf, np.zeros(10), points, near_s, near_D, near_sq
    r = np.empty((N, 4))
    for m in range(N):
        for i in range(4):
            r[m, i] = near_D[m, i] - near_s[m] * target[m, i]
    rows_grad = rotary_closed_gradient(M1, dM1, K, c, L1, L2, dL1, dL2, Q, N2, dN2, _LINK_P, dc,
                                       np.ascontiguousarray(near_j), near_b, r)
    grad = np.zeros(10)
    for m in range(N):
        for p in range(10):
            grad[p] += rows_grad[m, p]
    return f, grad, points, near_s, near_D, near_sq


@jit
def planar_4r_loop_objective(params: Array, q: Array, warm_joints: Array, warm_sign: Array,
                             best_joints: Array) -> tuple[float, Array, Array, Array, Array, Array]:
    """The planar 4R's loop objective (:mod:`solver.descent.compiled`): :func:`rotary_4r_objective`
    from the last evaluation's points (the least one's are not needed)."""
    return rotary_4r_objective(False, params, q, warm_joints, warm_sign)


@jit
def spherical_4r_loop_objective(params: Array, q: Array, warm_joints: Array, warm_sign: Array,
                                best_joints: Array) -> tuple[float, Array, Array, Array, Array, Array]:
    """The spherical 4R's loop objective: :func:`rotary_4r_objective` of the sphere."""
    return rotary_4r_objective(True, params, q, warm_joints, warm_sign)


def rotary_4r_kernels(family: RotaryFamily, objective: LoopObjective, name: str) -> RotaryLoopKernels:
    """A 4R's kernel record with its loop ``objective`` and that objective's compiled descent,
    cached as ``_descent_<name>``, both in its warm-up calls."""
    descent = descent_kernel(objective, name)
    params, q = np.linspace(0.1, 1.0, 10), np.array([[0.1, 0.2, 0.3, 0.9, 1.0]])
    points = np.zeros((1, 2))
    warm_up = ((objective, (params, q, points, np.ones(1), points)), descent_warm_up(descent, params, q, 2))
    return RotaryLoopKernels(family, objective, descent, warm_up)
