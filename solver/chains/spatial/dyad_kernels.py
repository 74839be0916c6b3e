"""Compiled nested objective of the spatial CC dyad: the outer loop's warm refinement and the
grid search's distances, written as scalar loops for numba (:mod:`solver.jit`).
"""

from __future__ import annotations

import numpy as np

from solver.chains.kernels import read_only
from solver.chains.spatial.dprime import cc_dprime_into
from solver.compiled_algebra import (
    DQ_CONJ,
    GPLUS_SIGN,
    HMINUS_SIGN,
    dq_matrix,
    image_residual,
    matmul,
    newton_step,
    zy_rotation_kernel,
)
from solver.jit import jit
from solver.shared import MAX_HALVINGS, NEWTON_MAX_STEPS, NEWTON_RTOL, NEWTON_TOL, Array


@jit
def _line_frame(p: Array) -> tuple[Array, Array]:
    """``g = R(lam, beta) T(px, py, 0)`` (8,) and ``dg`` (4, 8) of
    :meth:`solver.chains.spatial.family.SpatialFamily.frame_fixed`."""
    r, dr = zy_rotation_kernel(p[0], p[1])
    R = np.zeros(8)
    R[:4] = r
    T = np.zeros(8)
    T[3], T[4], T[5] = 1.0, p[2] / 2, p[3] / 2
    dg = np.zeros((4, 8))
    dT = np.zeros((2, 8))
    dT[0, 4] = dT[1, 5] = 0.5
    RG = dq_matrix(R, GPLUS_SIGN)
    g = RG @ T
    for k in range(2):
        dR = np.zeros(8)
        dR[:4] = dr[k]
        dg[k] = dq_matrix(dR, GPLUS_SIGN) @ T
        dg[2 + k] = RG @ dT[k]
    return g, dg

@jit
def cc_frame_product(g: Array, dg: Array, h: Array, dh: Array) -> tuple[Array, Array]:
    """``G+(g) H-(h)`` (8, 8) and its derivative (8, 8, 8) by the parameters of ``g`` and
    ``h`` (8,), whose derivatives ``dg`` and ``dh`` are (4, 8)."""
    Gp, Hm = dq_matrix(g, GPLUS_SIGN), dq_matrix(h, HMINUS_SIGN)
    dM = np.empty((8, 8, 8))
    for k in range(4):
        dM[k] = matmul(dq_matrix(dg[k], GPLUS_SIGN), Hm)
        dM[4 + k] = matmul(Gp, dq_matrix(dh[k], HMINUS_SIGN))
    return matmul(Gp, Hm), dM

@jit
def _cc_frames(p: Array) -> tuple[Array, Array]:
    """``M = G+(g) H-(h)`` (8, 8) and ``dM`` (8, 8, 8) by the eight frame parameters
    (:func:`solver.chains.protocol.frame_matrices`; ``h`` is the conjugate line frame)."""
    g, dg = _line_frame(p[0:4])
    h, dh = _line_frame(p[4:8])
    return cc_frame_product(g, dg, h * DQ_CONJ, dh * DQ_CONJ)

@jit
def cc_follower_frames(p: Array) -> tuple[Array, Array]:
    """A 4C's ``N2 = G+(g2*) H-(h2*)`` (8, 8) and ``dN2`` (8, 8, 8) by its second dyad's
    eight frame parameters (:meth:`ClosedChain.matrices <solver.chains.protocol.ClosedChain.matrices>`):
    ``h2`` is the conjugate line frame, so ``h2*`` is the line frame itself."""
    g, dg = _line_frame(p[0:4])
    h, dh = _line_frame(p[4:8])
    return cc_frame_product(g * DQ_CONJ, dg * DQ_CONJ, h, dh)

@jit
def _cc_point(M: Array, x: Array, alpha: float, a: float, target: Array, d: Array, d_x: Array,
              d_xx: Array, d_link: Array, D: Array, r: Array, J: Array, S: Array) -> float:
    """``|D - target|^2`` at joints ``x``, with ``d'`` and its derivatives, ``D = M d'``, the
    residual ``r`` and ``J = M d'_x^T`` (4, 8) written in place."""
    cc_dprime_into(x, alpha, a, d, d_x, d_xx, d_link, S)
    f = image_residual(M, d, target, D, r)
    for k in range(4):
        for i in range(8):
            acc = 0.0
            for j in range(8):
                acc += M[i, j] * d_x[k, j]
            J[k, i] = acc
    return f

@jit
def spatial_cc_warm_objective(params: Array, q: Array, joints: Array, sign: Array,
                              max_steps: int = NEWTON_MAX_STEPS) -> tuple[float, Array, Array, Array, Array, Array]:
    """``(f, grad (10,), joints (N, 4), sign (N,), D (N, 8), sqdist (N,))`` of a CC dyad with
    each location's nearest point refined from the warm ``joints`` (N, 4) at the warm ``sign``
    (N,), which it keeps.

    The refinement is :func:`solver.nearest.refine` of an open chain, row by row: damped Newton
    ``(H + mu I) dx = -g`` with ``g = 2 J r``, ``H = 2 (J J^T + sum_k r_k D_k'')``, ``mu``
    lifting ``H`` to positive definite, angle steps capped at 1 rad and halved until ``f``
    does not rise; the same stopping tests.  The gradient is the envelope theorem's
    ``2 sum_i r_i . dD_i/dp`` (frames through ``dM``, the dual link angle through ``d'``).
    """
    N = q.shape[0]
    M, dM = _cc_frames(params)
    alpha, a = params[8], params[9]
    d, d_x, d_xx, d_link = np.empty(8), np.empty((4, 8)), np.empty((4, 4, 8)), np.empty((2, 8))
    D, r, J = np.empty(8), np.empty(8), np.empty((4, 8))
    Dt, rt, Jt = np.empty(8), np.empty(8), np.empty((4, 8))
    dt, dt_x, dt_xx, dt_link = np.empty(8), np.empty((4, 8)), np.empty((4, 4, 8)), np.empty((2, 8))
    target = np.empty(8)
    rm = np.empty(8)
    S = np.empty((4, 4, 3, 4))  # S[i, j, l]: i + j <= 3
    g, H = np.empty(4), np.empty((4, 4))
    out_joints, out_D, sq = np.empty((N, 4)), np.empty((N, 8)), np.empty(N)
    grad = np.zeros(10)
    f_total = 0.0
    for n in range(N):
        for i in range(8):
            target[i] = sign[n] * q[n, i]
        x = joints[n].copy()
        f = _cc_point(M, x, alpha, a, target, d, d_x, d_xx, d_link, D, r, J, S)
        for _ in range(max_steps):
            for i in range(8):
                acc = 0.0
                for j in range(8):
                    acc += M[j, i] * r[j]
                rm[i] = acc  # M^T r: r . (M v) = rm . v
            for k in range(4):
                acc = 0.0
                for i in range(8):
                    acc += J[k, i] * r[i]
                g[k] = 2 * acc
                for l in range(k + 1):
                    acc = 0.0
                    for i in range(8):
                        acc += J[k, i] * J[l, i] + rm[i] * d_xx[k, l, i]
                    H[k, l] = H[l, k] = 2 * acc
            new = newton_step(H, g)
            big = max(abs(new[0]), abs(new[2]))
            if big > 1.0:
                new /= big
            tol = NEWTON_TOL * (1 + np.abs(x).max())
            predicted = -(g @ new)
            floor = NEWTON_RTOL * f + (1e-15 * (1 + np.abs(D).max())) ** 2
            if not (np.abs(new).max() > tol and predicted > floor):
                break
            moved = False
            for _ in range(MAX_HALVINGS):
                trial = x + new
                ft = _cc_point(M, trial, alpha, a, target, dt, dt_x, dt_xx, dt_link, Dt, rt, Jt, S)
                if ft <= f * (1 + 1e-14) + 1e-300:
                    x, f, moved = trial, ft, True
                    d[:] = dt
                    d_x[:] = dt_x
                    d_xx[:] = dt_xx
                    d_link[:] = dt_link
                    D[:] = Dt
                    r[:] = rt
                    J[:] = Jt
                    break
                new = new / 2
                if np.abs(new).max() <= tol:
                    break
            if not moved:
                break
        out_joints[n] = x
        out_D[n] = D
        sq[n] = f
        f_total += f
        for p in range(8):
            acc = 0.0
            for i in range(8):
                for j in range(8):
                    acc += r[i] * dM[p, i, j] * d[j]
            grad[p] += 2 * acc
        for l in range(2):
            acc = 0.0
            for i in range(8):
                for j in range(8):
                    acc += r[i] * M[i, j] * d_link[l, j]
            grad[8 + l] += 2 * acc
    return f_total, grad, out_joints, sign.copy(), out_D, sq

@jit
def spatial_cc_grid_distances(params: Array, grid: Array, q: Array,
                              full: bool = True) -> tuple[Array, Array, Array]:
    """:func:`solver.nearest.grid_distances` of a CC dyad: squared distances (G, N) from the
    grid's joints (G, 4) (slides zero) to the task ``q`` (N, 8), at the best signs (G, N) and
    the best slides (G, N, 2); without ``full`` the signs and slides come back empty, (0, N)
    and (0, N, 2): storing them took more than half the time of a global search's grid,
    which needs them at a few cells only.

    ``D`` is affine in the slides: ``D = D0 + d1 b1 + c1 b2`` with ``b1 = M (0, S_theta)`` and
    ``b2 = M (0, S_phi)``, so for a sign ``s`` the best slides solve the normal equations
    ``Gram (d1, c1) = s (b . q) - b . D0`` and leave ``|D0 - s q|^2 - rhs . sol``.

    By transference ``M = [[A, 0], [B, A]]`` with ``A`` orthogonal, so with ``Q = M^T q``,
    ``W = A^T B`` and ``e = W d_r + d_d`` (``D0 = (A d_r, A e)``): ``D0 . q = d' . Q``,
    ``|D0|^2 = |d_r|^2 + |e|^2``, ``b_k . q = S_k . Q_dual``, ``b_k . D0 = S_k . e`` and
    ``Gram = [[1, cos(alpha)], [cos(alpha), 1]] / 4`` whatever the joints.  It is singular
    only for parallel lines (twist 0 or pi), where the slides add up and its pseudo-inverse
    ``Gram / trace^2`` takes their least-norm split.
    """
    M, _ = _cc_frames(params)
    alpha, a = params[8], params[9]
    sa, ca = np.sin(alpha / 2), np.cos(alpha / 2)
    G, N = grid.shape[0], q.shape[0]
    kept = G if full else 0
    sq, sign, slides = np.empty((G, N)), np.empty((kept, N)), np.empty((kept, N, 2))
    qq = np.empty(N)
    Q = np.zeros((N, 8))  # M^T q
    for n in range(N):
        acc = 0.0
        for i in range(8):
            acc += q[n, i] * q[n, i]
            for j in range(8):
                Q[n, j] += M[i, j] * q[n, i]
        qq[n] = acc
    W = np.zeros((4, 4))  # A^T B
    for i in range(4):
        for j in range(4):
            for k in range(4):
                W[i, j] += M[k, i] * M[4 + k, j]
    g11 = g22 = 0.25
    g12 = 0.25 * (ca * ca - sa * sa)
    det = g11 * g22 - g12 * g12
    trace = g11 + g22
    if det > 1e-14 * trace * trace:
        i11, i12, i22 = g22 / det, -g12 / det, g11 / det
    else:
        i11, i12, i22 = g11 / (trace * trace), g12 / (trace * trace), g22 / (trace * trace)
    dr, dd, e = np.empty(4), np.empty(4), np.empty(4)
    for g in range(G):
        de, si = (grid[g, 0] - grid[g, 2]) / 2, (grid[g, 0] + grid[g, 2]) / 2
        cd, sd, cs, ss = np.cos(de), np.sin(de), np.cos(si), np.sin(si)
        dr[0], dr[1], dr[2], dr[3] = sa * cd, sa * sd, ca * ss, ca * cs
        dd[0], dd[1], dd[2], dd[3] = a * ca / 2 * cd, a * ca / 2 * sd, -a * sa / 2 * ss, -a * sa / 2 * cs
        # S_theta = (t0, t1, t2, t3), S_phi = (-t0, -t1, t2, t3)
        t0, t1, t2, t3 = -sa * sd / 2, sa * cd / 2, ca * cs / 2, -ca * ss / 2
        base = 0.0
        for i in range(4):  # e = W d_r + d_d: the dual part of A^T D0
            acc = dd[i]
            for j in range(4):
                acc += W[i, j] * dr[j]
            e[i] = acc
            base += dr[i] * dr[i] + acc * acc  # |D0|^2 = |d_r|^2 + |A e|^2
        lo, hi = t0 * e[0] + t1 * e[1], t2 * e[2] + t3 * e[3]
        bd1, bd2 = lo + hi, hi - lo
        y1, y2 = i11 * bd1 + i12 * bd2, i12 * bd1 + i22 * bd2  # Gram^-1 (b . D0)
        fixed = base - (bd1 * y1 + bd2 * y2)
        for n in range(N):
            Dq = (dr[0] * Q[n, 0] + dr[1] * Q[n, 1] + dr[2] * Q[n, 2] + dr[3] * Q[n, 3]
                  + dd[0] * Q[n, 4] + dd[1] * Q[n, 5] + dd[2] * Q[n, 6] + dd[3] * Q[n, 7])
            lo, hi = t0 * Q[n, 4] + t1 * Q[n, 5], t2 * Q[n, 6] + t3 * Q[n, 7]
            bq1, bq2 = lo + hi, hi - lo
            z1, z2 = i11 * bq1 + i12 * bq2, i12 * bq1 + i22 * bq2  # Gram^-1 (b . q)
            # rhs = s (b . q) - b . D0: its form splits into a part even and a part odd in s
            even = qq[n] + fixed - (bq1 * z1 + bq2 * z2)
            odd = 2 * Dq - 2 * (bq1 * y1 + bq2 * y2)
            plus = odd >= 0.0  # f(+1) = even - odd <= f(-1) = even + odd: +1 on a tie
            s = 1.0 if plus else -1.0
            best = even - abs(odd)
            if full:
                sign[g, n], slides[g, n, 0], slides[g, n, 1] = s, s * z1 - y1, s * z2 - y2
            sq[g, n] = max(best, 0.0)
    return sq, sign, slides


@jit
def spatial_cc_loop_objective(params: Array, q: Array, warm_joints: Array, warm_sign: Array,
                              best_joints: Array) -> tuple[float, Array, Array, Array, Array, Array]:
    """The CC dyad's loop objective (:mod:`solver.descent.compiled`): the refinement of the
    last evaluation's points."""
    return spatial_cc_warm_objective(params, q, warm_joints, warm_sign, NEWTON_MAX_STEPS)


_P10, _Q8 = np.linspace(0.1, 1.0, 10), np.array([[0.1, 0.2, 0.3, 0.9, 0.0, 0.1, 0.2, 0.0]])

WARM_UP = (
    (spatial_cc_warm_objective, (_P10, _Q8, np.zeros((1, 4)), np.ones(1), NEWTON_MAX_STEPS)),
    (spatial_cc_grid_distances, (_P10, read_only(np.zeros((2, 4))), _Q8, False)),
    (spatial_cc_grid_distances, (_P10, np.zeros((2, 4)), _Q8, True)),  # at chosen cells
)
"""This module's kernels with tiny arguments (:mod:`solver.warmup`)."""
