"""Compiled inner problem of the spatial 4C: the crank Newton and the circuit walk of
:func:`solver.nearest.refine` and the grid's distances, with the loop closure of
:class:`solver.chains.protocol.ClosedChain` solved per point (see
:mod:`solver.chains.rotary.loop_kernels` for the 4R's, of which this is the dual twin: crank
joints ``(theta, d1)``, open joints ``(theta, d1, phi, c1)``, the real closure fixing phi and
the dual one, affine in ``c1``, the slide).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from solver.chains.kernels import WarmUp, read_only
from solver.chains.protocol import ClosedChain, LoopKernels, Manifold
from solver.chains.rotary.loop_kernels import _phi_of, _residual_half, rotary_circuit_arcs, rotary_closure_abc
from solver.chains.spatial.dprime import cc_dprime_into
from solver.compiled_algebra import image_residual
from solver.jit import jit
from solver.shared import CIRCUIT_HALVINGS, DEAD_POINT_RATE, MAX_HALVINGS, NEWTON_RTOL, NEWTON_TOL, Array, Nearest


@jit
def _cc_d0(x0: float, x1: float, x2: float, x3: float, alpha: float, a: float, d: Array) -> None:
    """:func:`solver.chains.rotary.dprime.spatial_dprime` of order 0 at ``(theta, d1, phi, c1)``: the
    spherical ``d'`` and its dual part ``d1 S_theta + c1 S_phi + a S_alpha``, in place."""
    de, si = (x0 - x2) / 2, (x0 + x2) / 2
    cd, sd, cs, ss = np.cos(de), np.sin(de), np.cos(si), np.sin(si)
    sa, ca = np.sin(alpha / 2), np.cos(alpha / 2)
    # S(1, 0, 0) = turn * link; S(0, 1, 0) = the same with delta's pair negated.
    t0, t1, t2, t3 = -sd / 2 * sa, cd / 2 * sa, cs / 2 * ca, -ss / 2 * ca
    d[0], d[1], d[2], d[3] = cd * sa, sd * sa, ss * ca, cs * ca
    d[4] = x1 * t0 - x3 * t0 + a * cd * ca / 2
    d[5] = x1 * t1 - x3 * t1 + a * sd * ca / 2
    d[6] = x1 * t2 + x3 * t2 - a * ss * sa / 2
    d[7] = x1 * t3 + x3 * t3 - a * cs * sa / 2

@jit
def _form8(K: Array, u: Array, v: Array) -> float:
    """``u^T K v`` of 8-vectors."""
    acc = 0.0
    for i in range(8):
        if u[i] != 0.0:
            row = 0.0
            for j in range(8):
                row += K[i, j] * v[j]
            acc += u[i] * row
    return acc

@jit
def _cc_open(theta: float, d1: float, branch: float, K: Array, c: Array, alpha: float, a: float,
             x: Array, d: Array) -> bool:
    """:meth:`ClosedChain.open_joints` of a 4C: ``x = (theta, d1, phi, c1)`` in place, and
    whether it assembles.  The real closure fixes phi; the dual one, affine in ``c1``, the
    slide, where its slope (by transference the real closure's slope in phi) is not zero."""
    phi, valid, rho = _cc_phi(theta, d1, branch, K, c, alpha, a, d)
    return _cc_slide(theta, d1, phi, rho, K, c, alpha, a, x, d) and valid

@jit
def _cc_phi(theta: float, d1: float, branch: float, K: Array, c: Array, alpha: float, a: float,
            d: Array) -> tuple[float, bool, float]:
    """The 4C's phi from its real closure ``A cos(phi) + B sin(phi) + C``: ``(phi, assembles,
    rho)``; by transference it does not depend on the slides."""
    f = np.empty(3)
    for s in range(3):
        _cc_d0(theta, d1, s * np.pi / 2, 0.0, alpha, a, d)
        f[s] = _form8(K[0], d, d) - c[0]
    C = (f[0] + f[2]) / 2
    A, B = (f[0] - f[2]) / 2, f[1] - C
    rho = np.hypot(A, B)
    ratio = -C / (rho if rho > 1e-300 else 1e-300)
    valid = abs(ratio) <= 1.0 and rho > 1e-14
    return np.arctan2(B, A) + branch * np.arccos(min(max(ratio, -1.0), 1.0)), valid, rho

@jit
def _cc_slide(theta: float, d1: float, phi: float, rho: float, K: Array, c: Array, alpha: float,
              a: float, x: Array, d: Array) -> bool:
    """``x = (theta, d1, phi, c1)`` in place with the slide ``c1`` from the dual closure, which
    is affine in it; whether its slope allows a solution."""
    _cc_d0(theta, d1, phi, 0.0, alpha, a, d)
    F1 = _form8(K[1], d, d) - c[1]
    # d'_c1 is (0, S_phi): the dual part of the phi derivative's real part
    de, si = (theta - phi) / 2, (theta + phi) / 2
    sa, ca = np.sin(alpha / 2), np.cos(alpha / 2)
    dc = np.zeros(8)
    dc[4], dc[5] = np.sin(de) / 2 * sa, -np.cos(de) / 2 * sa
    dc[6], dc[7] = np.cos(si) / 2 * ca, -np.sin(si) / 2 * ca
    slope = 2 * _form8(K[1], d, dc)
    solvable = abs(slope) > 1e-10 * max(rho, 1e-300)
    x[0], x[1], x[2] = theta, d1, phi
    x[3] = -F1 / slope if solvable else 0.0
    return solvable

@jit
def _inv2(A: Array, out: Array) -> None:
    det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    if det == 0.0:  # underflow of a regularised dead point: an infinite rate, as numpy's
        det = 1e-300
    out[0, 0], out[0, 1] = A[1, 1] / det, -A[0, 1] / det
    out[1, 0], out[1, 1] = -A[1, 0] / det, A[0, 0] / det

@jit
def _cc_crank_point(theta: float, d1: float, branch: float, M1: Array, K: Array, c: Array,
                    alpha: float, a: float, target: Array, D: Array, r: Array, Dj: Array,
                    Djj: Array, w: tuple) -> tuple[float, bool]:
    """:meth:`ClosedChain._evaluate` of order 2 at one 4C crank ``(theta, d1)``: ``D``, ``r``
    (8,), ``D_j`` (2, 8), ``D_jj`` (2, 2, 8) in place (zero where not valid); returns
    ``(|r|^2, valid)``.  ``w`` is :func:`_cc_scratch`."""
    x, d, d_x, d_xx, d_link, S, Kd, F_x, F_xx, X, dd = w
    valid = _cc_open(theta, d1, branch, K, c, alpha, a, x, d)
    cc_dprime_into(x, alpha, a, d, d_x, d_xx, d_link, S)
    for e in range(2):
        for i in range(8):
            acc = 0.0
            for j in range(8):
                acc += K[e, i, j] * d[j]
            Kd[e, i] = acc
        for p in range(4):
            F_x[e, p] = 2 * (Kd[e] @ d_x[p])
            for q in range(p + 1):
                v = 2 * (_form8(K[e], d_x[p], d_x[q]) + Kd[e] @ d_xx[p, q])
                F_xx[e, p, q] = F_xx[e, q, p] = v
    Fphi, Fth, inv = np.empty((2, 2)), np.empty((2, 2)), np.empty((2, 2))
    for e in range(2):
        for k in range(2):
            Fphi[e, k] = F_x[e, 2 + k] if valid else (1.0 if e == k else 0.0)
            Fth[e, k] = F_x[e, k]
    if abs(Fphi[0, 0] * Fphi[1, 1] - Fphi[0, 1] * Fphi[1, 0]) < 1e-300:  # a dead point
        Fphi[0, 0] += 1e-150
        Fphi[1, 1] += 1e-150
    _inv2(Fphi, inv)
    X[:] = 0.0  # open joints by crank joints: (I; phi_theta)
    X[0, 0] = X[1, 1] = 1.0
    big = 0.0
    for cc in range(2):
        for k in range(2):
            X[2 + cc, k] = -(inv[cc, 0] * Fth[0, k] + inv[cc, 1] * Fth[1, k])
            big = max(big, abs(X[2 + cc, k]))
    f = image_residual(M1, d, target, D, r)
    finite = True
    for k in range(2):  # D_j = M1 (X^T d'_x)
        for j in range(8):
            dd[j] = X[0, k] * d_x[0, j] + X[1, k] * d_x[1, j] + X[2, k] * d_x[2, j] + X[3, k] * d_x[3, j]
        for i in range(8):
            acc = 0.0
            for j in range(8):
                acc += M1[i, j] * dd[j]
            Dj[k, i] = acc
            finite = finite and np.isfinite(acc)
    T = np.empty(2)
    for k in range(2):
        for l in range(k + 1):
            for e in range(2):  # T_e = X_k^T F_xx,e X_l
                acc = 0.0
                for p in range(4):
                    for q in range(4):
                        acc += F_xx[e, p, q] * X[p, k] * X[q, l]
                T[e] = acc
            pt0 = -(inv[0, 0] * T[0] + inv[0, 1] * T[1])
            pt1 = -(inv[1, 0] * T[0] + inv[1, 1] * T[1])
            for j in range(8):
                acc = d_x[2, j] * pt0 + d_x[3, j] * pt1
                for p in range(4):
                    for q in range(4):
                        acc += d_xx[p, q, j] * X[p, k] * X[q, l]
                dd[j] = acc
            for i in range(8):
                acc = 0.0
                for j in range(8):
                    acc += M1[i, j] * dd[j]
                Djj[k, l, i] = Djj[l, k, i] = acc
                finite = finite and np.isfinite(acc)
    valid = valid and finite and big < DEAD_POINT_RATE
    if not valid:
        Dj[:] = 0.0
        Djj[:] = 0.0
    return f, valid

@jit
def _cc_scratch() -> tuple:
    """Room for ``x`` (4,), ``d'`` (8,), ``d'_x`` (4, 8), ``d'_xx`` (4, 4, 8), ``d'_link``
    (2, 8), ``S``, ``K d'`` (2, 8), ``F_x`` (2, 4), ``F_xx`` (2, 4, 4), ``X`` (4, 2), a row (8,)."""
    return (np.empty(4), np.empty(8), np.empty((4, 8)), np.empty((4, 4, 8)), np.empty((2, 8)),
            np.empty((4, 4, 3, 4)), np.empty((2, 8)), np.empty((2, 4)), np.empty((2, 4, 4)),
            np.empty((4, 2)), np.empty(8))

@jit
def _cc_partials(x: Array, K: Array, c: Array, alpha: float, a: float, F: Array, F_x: Array,
                 F_xx: Array, scale: Array, w: tuple) -> None:
    """``d'`` and its partials at open joints ``x`` (4,) into ``w``, and the closure ``F``
    (2,), ``F_x`` (2, 4), ``F_xx`` (2, 4, 4) and :meth:`ClosedChain.closure_scale` (2,)."""
    _, d, d_x, d_xx, d_link, S, Kd, _, _, _, _ = w
    cc_dprime_into(x, alpha, a, d, d_x, d_xx, d_link, S)
    for e in range(2):
        acc_s = 0.0
        for i in range(8):
            acc = 0.0
            for j in range(8):
                acc += K[e, i, j] * d[j]
                acc_s += abs(d[i]) * abs(K[e, i, j]) * abs(d[j])
            Kd[e, i] = acc
        F[e] = Kd[e] @ d - c[e]
        scale[e] = acc_s + abs(c[e])
        for p in range(4):
            F_x[e, p] = 2 * (Kd[e] @ d_x[p])
            for q in range(p + 1):
                F_xx[e, p, q] = F_xx[e, q, p] = 2 * (_form8(K[e], d_x[p], d_x[q]) + Kd[e] @ d_xx[p, q])

@jit
def _cc_circuit_point(x: Array, M1: Array, K: Array, c: Array, alpha: float, a: float, target: Array,
                      D: Array, r: Array, D_x: Array, D_xx: Array, F_x: Array, F_xx: Array,
                      w: tuple) -> float:
    """:meth:`ClosedChain.on_circuit` of a 4C at open joints ``x`` (4,): ``D``, ``r`` (8,),
    ``D_x`` (4, 8), ``D_xx`` (4, 4, 8), ``F_x``, ``F_xx`` in place; returns ``|r|^2``."""
    F, scale = np.empty(2), np.empty(2)
    _cc_partials(x, K, c, alpha, a, F, F_x, F_xx, scale, w)
    _, d, d_x, d_xx, _, _, _, _, _, _, _ = w
    f = image_residual(M1, d, target, D, r)
    for i in range(8):
        for p in range(4):
            D_x[p, i] = M1[i] @ d_x[p]
            for q in range(p + 1):
                D_xx[p, q, i] = D_xx[q, p, i] = M1[i] @ d_xx[p, q]
    return f

@jit
def _cc_project(y: Array, K: Array, c: Array, alpha: float, a: float, w: tuple) -> bool:
    """:meth:`ClosedChain.project` of one 4C point ``y`` (4,), in place: four minimum-norm
    Newton steps ``y <- y - F_x^T (F_x F_x^T)^-1 F``; whether it closed."""
    F, F_x, F_xx, scale = np.empty(2), np.empty((2, 4)), np.empty((2, 4, 4)), np.empty(2)
    G, Gi = np.empty((2, 2)), np.empty((2, 2))
    for _ in range(4):
        _cc_partials(y, K, c, alpha, a, F, F_x, F_xx, scale, w)
        if abs(F[0]) < 1e-14 * scale[0] and abs(F[1]) < 1e-14 * scale[1]:
            break
        for e in range(2):
            for k in range(2):
                G[e, k] = F_x[e] @ F_x[k] + (1e-300 if e == k else 0.0)
        _inv2(G, Gi)
        l0 = Gi[0, 0] * F[0] + Gi[0, 1] * F[1]
        l1 = Gi[1, 0] * F[0] + Gi[1, 1] * F[1]
        for p in range(4):
            y[p] -= F_x[0, p] * l0 + F_x[1, p] * l1
    _cc_partials(y, K, c, alpha, a, F, F_x, F_xx, scale, w)
    return (abs(F[0]) < 1e-13 * scale[0] and abs(F[1]) < 1e-13 * scale[1]
            and np.isfinite(y[0]) and np.isfinite(y[1]) and np.isfinite(y[2]) and np.isfinite(y[3]))

@jit
def _cc_walk(theta: float, d1: float, branch: float, sign: float, q: Array, M1: Array, K: Array,
             c: Array, alpha: float, a: float, max_angle_step: float, max_steps: int,
             D_out: Array, joints_out: Array) -> tuple[float, float, float]:
    """:func:`solver.nearest._refine_circuit` of one 4C point: ``(sign, sqdist, branch)``, with
    its crank joints (2,) and ``D`` (8,) in ``joints_out`` and ``D_out``.

    Newton in the circuit's tangent plane: ``u = -(T^T L T + mu I)^-1 T^T g`` with ``T`` (4, 2)
    the null space of ``F_x`` (from its SVD), ``L = H - lam . F_xx`` and ``lam`` the
    least-squares multipliers of ``g = F_x^T lam``; each trial is projected back."""
    w = _cc_scratch()
    target = sign * q
    x = np.empty(4)
    ok = _cc_open(theta, d1, branch, K, c, alpha, a, x, w[1])
    D, r, D_x, D_xx = np.empty(8), np.empty(8), np.empty((4, 8)), np.empty((4, 4, 8))
    F_x, F_xx = np.empty((2, 4)), np.empty((2, 4, 4))
    Dt, rt, Dt_x, Dt_xx = np.empty(8), np.empty(8), np.empty((4, 8)), np.empty((4, 4, 8))
    Ft_x, Ft_xx = np.empty((2, 4)), np.empty((2, 4, 4))
    g, L, G, Gi = np.empty(4), np.empty((4, 4)), np.empty((2, 2)), np.empty((2, 2))
    T, gt, Ht, dx, y = np.empty((4, 2)), np.empty(2), np.empty((2, 2)), np.empty(4), np.empty(4)
    f = _cc_circuit_point(x, M1, K, c, alpha, a, target, D, r, D_x, D_xx, F_x, F_xx, w)
    if not ok:
        f = np.inf
    for _ in range(max_steps if ok else 0):
        for p in range(4):
            g[p] = 2 * (D_x[p] @ r)
        for e in range(2):
            for k in range(2):
                G[e, k] = F_x[e] @ F_x[k] + (1e-300 if e == k else 0.0)
        _inv2(G, Gi)
        b0, b1 = F_x[0] @ g, F_x[1] @ g
        lam0, lam1 = Gi[0, 0] * b0 + Gi[0, 1] * b1, Gi[1, 0] * b0 + Gi[1, 1] * b1
        for p in range(4):
            for q_ in range(4):
                L[p, q_] = 2 * (D_x[p] @ D_x[q_] + D_xx[p, q_] @ r) - lam0 * F_xx[0, p, q_] - lam1 * F_xx[1, p, q_]
        _, _, Vt = np.linalg.svd(F_x)
        for p in range(4):
            T[p, 0], T[p, 1] = Vt[2, p], Vt[3, p]
        for k in range(2):
            gt[k] = T[0, k] * g[0] + T[1, k] * g[1] + T[2, k] * g[2] + T[3, k] * g[3]
            for l in range(2):
                acc = 0.0
                for p in range(4):
                    for q_ in range(4):
                        acc += T[p, k] * L[p, q_] * T[q_, l]
                Ht[k, l] = acc
        lo = (Ht[0, 0] + Ht[1, 1]) / 2 - np.hypot((Ht[0, 0] - Ht[1, 1]) / 2, Ht[0, 1])
        scale = max(abs(Ht[0, 0]), abs(Ht[0, 1]), abs(Ht[1, 0]), abs(Ht[1, 1])) + 1e-300
        mu = 1e-8 * scale - lo if lo < 1e-10 * scale else 0.0
        a00, a11 = Ht[0, 0] + mu, Ht[1, 1] + mu
        det = a00 * a11 - Ht[0, 1] * Ht[1, 0]
        if not det > 0.0:
            break
        u0 = -(a11 * gt[0] - Ht[0, 1] * gt[1]) / det
        u1 = -(a00 * gt[1] - Ht[1, 0] * gt[0]) / det
        for p in range(4):
            dx[p] = T[p, 0] * u0 + T[p, 1] * u1
        big = max(abs(dx[0]), abs(dx[2]))  # the angles theta and phi
        shrink = min(1.0, max_angle_step / max(big, 1e-300))
        dx *= shrink
        u0, u1 = u0 * shrink, u1 * shrink
        tol = NEWTON_TOL * (1 + np.abs(x).max())
        predicted = -(gt[0] * u0 + gt[1] * u1)
        floor = NEWTON_RTOL * f + (1e-15 * (1 + np.abs(D).max())) ** 2
        if not (np.abs(dx).max() > tol and predicted > floor):
            break
        moved = False
        for _ in range(CIRCUIT_HALVINGS):
            y[:] = x + dx
            closes = _cc_project(y, K, c, alpha, a, w)
            # A projection that moves farther than half the step has left this circuit.
            off = np.abs(y - x - dx).max() > 0.5 * np.abs(dx).max()
            ft = _cc_circuit_point(y, M1, K, c, alpha, a, target, Dt, rt, Dt_x, Dt_xx, Ft_x, Ft_xx, w)
            if closes and not off and np.isfinite(ft) and ft <= f * (1 + 1e-14) + 1e-300:
                x[:], f, moved = y, ft, True
                D[:], r[:], D_x[:], D_xx[:], F_x[:], F_xx[:] = Dt, rt, Dt_x, Dt_xx, Ft_x, Ft_xx
                break
            dx /= 2
            if np.abs(dx).max() <= tol:
                break
        if not moved:
            break
    # The branch whose phi at these crank joints is the walked one's.
    xp, xm = np.empty(4), np.empty(4)
    _cc_open(x[0], x[1], 1.0, K, c, alpha, a, xp, w[1])
    _cc_open(x[0], x[1], -1.0, K, c, alpha, a, xm, w[1])
    gap_p = abs(np.arctan2(np.sin(xp[2] - x[2]), np.cos(xp[2] - x[2])))
    gap_m = abs(np.arctan2(np.sin(xm[2] - x[2]), np.cos(xm[2] - x[2])))
    br = 1.0 if gap_p <= gap_m else -1.0
    xb = xp if br > 0 else xm
    d = w[1]
    _cc_d0(xb[0], xb[1], xb[2], xb[3], alpha, a, d)
    dot = 0.0
    for i in range(8):
        D_out[i] = M1[i] @ d
        dot += D_out[i] * D[i]
    joints_out[0], joints_out[1] = x[0], x[1]
    # The walk is on the double cover of the joints: once round phi it carries -D.
    return sign * (-1.0 if dot < 0 else 1.0), f, br

@jit
def spatial_closed_refine(M1: Array, K: Array, c: Array, alpha: float, a: float, q: Array,
                          joints: Array, sign: Array, branch: Array, max_angle_step: float,
                          max_steps: int) -> tuple[Array, Array, Array, Array, Array]:
    """:func:`solver.nearest.refine` of a 4C's rows: ``(joints (N, 2), sign (N,), D (N, 8),
    sqdist (N,), branch (N,))`` from crank ``joints`` (N, 2) = ``(theta, d1)`` at ``sign``
    and ``branch`` (N,).

    ``M1`` (8, 8) is the driving dyad's frame matrix, ``K`` (2, 8, 8) and ``c`` (2,) the
    closure's forms, ``(alpha, a)`` the driving link.  Per row: ``(H + mu I) dx = -g`` with
    ``g = 2 D_j r``, ``H = 2 (D_j D_j^T + D_jj . r)``, ``mu`` lifting ``H`` to positive definite,
    the angle step capped at ``max_angle_step`` and halved until the distance does not rise;
    a row whose trial cannot be assembled has met a dead point and walks on along the
    circuit instead (:func:`_cc_walk`), which is kept where it ends nearer.
    """
    N = q.shape[0]
    out_j, out_s, out_D = joints.copy(), sign.copy(), np.empty((N, 8))
    sq, out_b = np.empty(N), branch.copy()
    walked, walked_j = np.empty(8), np.empty(2)
    w = _cc_scratch()
    D, r, Dj, Djj = np.empty(8), np.empty(8), np.empty((2, 8)), np.empty((2, 2, 8))
    Dt, rt, Djt, Djjt = np.empty(8), np.empty(8), np.empty((2, 8)), np.empty((2, 2, 8))
    target, g, H = np.empty(8), np.empty(2), np.empty((2, 2))
    for n in range(N):
        for i in range(8):
            target[i] = sign[n] * q[n, i]
        b = branch[n]
        x0, x1 = joints[n, 0], joints[n, 1]
        f, valid = _cc_crank_point(x0, x1, b, M1, K, c, alpha, a, target, D, r, Dj, Djj, w)
        if not valid:
            f = np.inf  # a start that cannot be assembled never wins
        edge = False
        for _ in range(max_steps if valid else 0):
            for k in range(2):
                g[k] = 2 * (Dj[k] @ r)
                for l in range(2):
                    H[k, l] = 2 * (Dj[k] @ Dj[l] + Djj[k, l] @ r)
            lo = (H[0, 0] + H[1, 1]) / 2 - np.hypot((H[0, 0] - H[1, 1]) / 2, H[0, 1])
            scale = max(abs(H[0, 0]), abs(H[0, 1]), abs(H[1, 0]), abs(H[1, 1])) + 1e-300
            mu = 1e-8 * scale - lo if lo < 1e-10 * scale else 0.0
            a00, a11 = H[0, 0] + mu, H[1, 1] + mu
            det = a00 * a11 - H[0, 1] * H[1, 0]
            if not det > 0.0:  # H + mu I is positive definite, but for underflow
                break
            s0 = -(a11 * g[0] - H[0, 1] * g[1]) / det
            s1 = -(a00 * g[1] - H[1, 0] * g[0]) / det
            cap = min(1.0, max_angle_step / max(abs(s0), 1e-300))  # the angle's step only
            s0, s1 = s0 * cap, s1 * cap
            tol = NEWTON_TOL * (1 + max(abs(x0), abs(x1)))
            predicted = -(g[0] * s0 + g[1] * s1)
            floor = NEWTON_RTOL * f + (1e-15 * (1 + np.abs(D).max())) ** 2
            if not (max(abs(s0), abs(s1)) > tol and predicted > floor):
                break
            moved = False
            for _ in range(MAX_HALVINGS):
                ft, vt = _cc_crank_point(x0 + s0, x1 + s1, b, M1, K, c, alpha, a, target, Dt, rt, Djt, Djjt, w)
                if not vt:
                    edge = True  # a dead point: the caller walks on past it
                    break
                if ft <= f * (1 + 1e-14) + 1e-300:
                    x0, x1, f, moved = x0 + s0, x1 + s1, ft, True
                    D[:], r[:], Dj[:], Djj[:] = Dt, rt, Djt, Djjt
                    break
                s0, s1 = s0 / 2, s1 / 2
                if max(abs(s0), abs(s1)) <= tol:
                    break
            if not moved or edge:
                break
        out_j[n, 0], out_j[n, 1], sq[n] = x0, x1, f
        out_D[n] = D
        if edge and np.isfinite(f):
            s, fw, bw = _cc_walk(x0, x1, b, sign[n], q[n], M1, K, c, alpha, a, max_angle_step,
                                 max_steps, walked, walked_j)
            if fw < f:
                out_j[n], out_s[n], sq[n], out_b[n] = walked_j, s, fw, bw
                out_D[n] = walked
    return out_j, out_s, out_D, sq, out_b

@jit
def spatial_closed_grid(M1: Array, K: Array, c: Array, alpha: float, a: float, grid: Array,
                        branch: Array, q: Array) -> tuple[Array, Array, Array]:
    """:func:`solver.nearest.grid_distances` of a 4C: squared distances (G, N) from the crank
    angles of ``grid`` (G, 2) (slides zero) on ``branch`` (G,) to ``q`` (N, 8), inf where the
    chain does not assemble, at the best signs (G, N) and slides (G, N, 1).

    The real closure is a spherical 4R's in the real block of ``K[0]`` (link factors
    ``(sin(alpha/2), cos(alpha/2))``): its ``A, B, C`` come from the half angles of theta by
    the angle-sum formulas, once an angle for both branches (as
    :func:`solver.chains.rotary.loop_kernels.rotary_closed_grid`), and phi's half angles give
    ``d'`` without more sines.  The dual closure has no dual-by-dual block (the frames'
    matrices are block lower triangular and ``link_P[1]`` pairs real with dual parts), so it
    is affine in the dual part ``w + d1 S_theta + c1 S_phi`` of ``d'``: ``F1 = F0 + d1 u + c1 v``
    with ``v`` the slope in ``c1``, and ``D`` is affine in the slide ``d1``,
    ``D = D0 + d1 b`` with ``b = M1 (0, S_theta - (u / v) S_phi)``.  For a sign ``s`` the best
    slide is ``(s b.q - b.D0) / b.b``, which leaves ``|D0 - s q|^2 - (s b.q - b.D0)^2 / b.b``.

    By transference ``M1 = [[A, 0], [B, A]]`` with ``A`` orthogonal, so with ``Q = M1^T q`` and
    ``e = A^T B d_r + d_d``: ``D0 . q = d' . Q``, ``|D0|^2 = |d_r|^2 + |e|^2``, ``b . q = s' . Q_d``,
    ``b . D0 = s' . e`` and ``b . b = |s'|^2`` for ``b = M1 (0, s')``, as for the CC dyad
    (:func:`solver.chains.spatial.dyad_kernels.spatial_cc_grid_distances`).
    """
    G, N = grid.shape[0], q.shape[0]
    sq, sign, slides = np.empty((G, N)), np.empty((G, N)), np.empty((G, N, 1))
    sa, ca = np.sin(alpha / 2), np.cos(alpha / 2)
    K0 = np.ascontiguousarray(K[0, :4, :4])
    Krr, Krd = K[1, :4, :4], K[1, :4, 4:]
    qq, Qm = np.empty(N), np.zeros((N, 8))  # |q|^2, M1^T q
    for n in range(N):
        qq[n] = q[n] @ q[n]
        for i in range(8):
            for j in range(8):
                Qm[n, j] += M1[i, j] * q[n, i]
    W = np.zeros((4, 4))  # A^T B
    for i in range(4):
        for j in range(4):
            for k in range(4):
                W[i, j] += M1[k, i] * M1[4 + k, j]
    half = G // 2
    twice = G % 2 == 0
    for g in range(half):
        twice = twice and grid[g, 0] == grid[half + g, 0]
    abc = np.empty((G, 5))  # A, B, C, cos(theta / 2), sin(theta / 2)
    r2 = np.sqrt(0.5)
    for g in range(G):
        if twice and g >= half:
            abc[g] = abc[g - half]
            continue
        ch, sh = np.cos(grid[g, 0] / 2), np.sin(grid[g, 0] / 2)
        f0 = _residual_half(ch, sh, ch, sh, K0, c[0], sa, ca)  # phi = 0
        f90 = _residual_half((ch + sh) * r2, (sh - ch) * r2, (ch - sh) * r2, (sh + ch) * r2, K0, c[0], sa, ca)
        f180 = _residual_half(sh, -ch, -sh, ch, K0, c[0], sa, ca)
        C = (f0 + f180) / 2
        abc[g, 0], abc[g, 1], abc[g, 2], abc[g, 3], abc[g, 4] = (f0 - f180) / 2, f90 - C, C, ch, sh
    dr, w, dd, e, st, sp, s_ = np.empty(4), np.empty(4), np.empty(4), np.empty(4), np.empty(4), np.empty(4), np.empty(4)
    Kd = np.empty(4)
    for g in range(G):
        phi, valid, rho = _phi_of(abc[g, 0], abc[g, 1], abc[g, 2], branch[g])
        ch, sh = abc[g, 3], abc[g, 4]
        cp, sp_ = np.cos(phi / 2), np.sin(phi / 2)
        # delta = (theta - phi) / 2, sigma = (theta + phi) / 2
        cd, sd = ch * cp + sh * sp_, sh * cp - ch * sp_
        cs, ss = ch * cp - sh * sp_, sh * cp + ch * sp_
        dr[0], dr[1], dr[2], dr[3] = sa * cd, sa * sd, ca * ss, ca * cs
        w[0], w[1], w[2], w[3] = a * cd * ca / 2, a * sd * ca / 2, -a * ss * sa / 2, -a * cs * sa / 2
        st[0], st[1], st[2], st[3] = -sd / 2 * sa, cd / 2 * sa, cs / 2 * ca, -ss / 2 * ca  # S_theta
        sp[0], sp[1], sp[2], sp[3] = -st[0], -st[1], st[2], st[3]  # S_phi
        for j in range(4):  # d_r^T K1_rd
            acc = 0.0
            for i in range(4):
                acc += dr[i] * Krd[i, j]
            Kd[j] = acc
        F0 = Kd @ w * 2 - c[1]
        for i in range(4):
            for j in range(4):
                F0 += dr[i] * Krr[i, j] * dr[j]
        u, v = 2 * (Kd @ st), 2 * (Kd @ sp)
        solvable = bool(abs(v) > 1e-10 * max(rho, 1e-300))
        c1, rate = (-F0 / v, u / v) if solvable else (0.0, 0.0)
        base0 = 0.0
        for i in range(4):
            dd[i] = w[i] + c1 * sp[i]
            s_[i] = st[i] - rate * sp[i]
        for i in range(4):
            e[i] = dd[i] + W[i, 0] * dr[0] + W[i, 1] * dr[1] + W[i, 2] * dr[2] + W[i, 3] * dr[3]
            base0 += dr[i] * dr[i] + e[i] * e[i]
        gram = 1.0 / (s_ @ s_ + 1e-300)
        Bd = s_ @ e
        valid = valid and solvable
        for n in range(N):
            Dq = (dr[0] * Qm[n, 0] + dr[1] * Qm[n, 1] + dr[2] * Qm[n, 2] + dr[3] * Qm[n, 3]
                  + dd[0] * Qm[n, 4] + dd[1] * Qm[n, 5] + dd[2] * Qm[n, 6] + dd[3] * Qm[n, 7])
            Bq = s_[0] * Qm[n, 4] + s_[1] * Qm[n, 5] + s_[2] * Qm[n, 6] + s_[3] * Qm[n, 7]
            best, best_s, best_sol = np.inf, 1.0, 0.0
            for s in (1.0, -1.0):
                rhs = s * Bq - Bd
                sol = gram * rhs
                val = base0 + qq[n] - 2 * s * Dq - rhs * sol
                if s > 0 or val < best:
                    best, best_s, best_sol = val, s, sol
            sign[g, n], slides[g, n, 0] = best_s, best_sol
            sq[g, n] = max(best, 0.0) if valid else np.inf
    return sq, sign, slides


@jit
def _lagrange_row(theta: float, d1: float, branch: float, M1: Array, K: Array, c: Array, alpha: float,
                  a: float, Q: Array, N2: Array, P: Array, r: Array, w: tuple, D: Array, y: Array,
                  z: Array) -> tuple[float, float]:
    """One row of :func:`spatial_closed_gradient`'s Lagrange form, in place: ``d'`` and
    ``d'_link`` in the scratch ``w`` (:func:`_cc_scratch`), ``D = M1 d'`` (8,), and the
    covectors ``y = 2 r - lam . 2 Q D`` and ``z = -lam . 2 P N2 D`` (8,) that ``dD/dp`` and
    ``dN2/dp D`` meet, with ``lam = (F_x F_x^T)^-1 F_x g`` and ``g = 2 D_x r``."""
    x, d, d_x, d_xx, d_link, S, Kd = w[0], w[1], w[2], w[3], w[4], w[5], w[6]
    _cc_open(theta, d1, branch, K, c, alpha, a, x, d)
    cc_dprime_into(x, alpha, a, d, d_x, d_xx, d_link, S)
    e = np.empty(8)
    for i in range(8):
        acc = 0.0
        for j in range(8):
            acc += M1[i, j] * d[j]
        D[i] = acc
    for i in range(8):
        acc = 0.0
        for j in range(8):
            acc += N2[i, j] * D[j]
        e[i] = acc
    for k in range(2):
        for i in range(8):
            acc = 0.0
            for j in range(8):
                acc += K[k, i, j] * d[j]
            Kd[k, i] = acc
    rm = np.zeros(8)  # M1^T r: r . (M1 v) = rm . v
    for i in range(8):
        for j in range(8):
            rm[j] += M1[i, j] * r[i]
    g, F_x = np.empty(4), np.empty((2, 4))
    for p in range(4):
        g[p] = 2 * (rm @ d_x[p])
        for k in range(2):
            F_x[k, p] = 2 * (Kd[k] @ d_x[p])
    G, Gi = np.empty((2, 2)), np.empty((2, 2))
    for k in range(2):
        for l in range(2):
            G[k, l] = F_x[k] @ F_x[l] + (1e-300 if k == l else 0.0)
    _inv2(G, Gi)
    b0, b1 = F_x[0] @ g, F_x[1] @ g
    lam0, lam1 = Gi[0, 0] * b0 + Gi[0, 1] * b1, Gi[1, 0] * b0 + Gi[1, 1] * b1
    for i in range(8):
        qd0 = qd1 = pe0 = pe1 = 0.0
        for j in range(8):
            qd0 += Q[0, i, j] * D[j]
            qd1 += Q[1, i, j] * D[j]
            pe0 += P[0, i, j] * e[j]
            pe1 += P[1, i, j] * e[j]
        y[i] = 2 * r[i] - 2 * (lam0 * qd0 + lam1 * qd1)
        z[i] = -2 * (lam0 * pe0 + lam1 * pe1)
    return lam0, lam1


@jit
def spatial_closed_gradient(M1: Array, dM1: Array, K: Array, c: Array, alpha: float, a: float, Q: Array,
                            N2: Array, dN2: Array, P: Array, dc: Array, joints: Array, branch: Array,
                            r: Array, rows: bool) -> Array:
    """:meth:`ClosedChain._sqdist_gradient` of a 4C: ``d|D_i - s_i q_i|^2 / dp`` (N, 20) at
    crank ``joints`` (N, 2) on ``branch`` (N,) with residuals ``r`` (N, 8); without ``rows``
    their sum over the rows, (1, 20).

    Lagrange's form, ``2 r^T dD/dp - lam^T dF/dp`` at fixed open joints ``x = (theta, d1,
    phi, c1)``, with ``lam = (F_x F_x^T)^-1 F_x g`` (2,) and ``g = 2 D_x r`` (4,): ``dD/dp`` is
    ``dM1 d'`` for the driving frames (``dM1`` (8, 8, 8)) and ``M1 d'_link`` for its dual link
    angle; ``dF_e/dp`` is ``2 (Q_e D) . dD/dp`` for the driving dyad, ``2 (P_e e) . (dN2 D)``
    with ``e = N2 D`` for the follower's frames, and ``-dc[e]`` (``dc`` (2, 2)) for its link.
    ``K``, ``Q`` and ``P`` (2, 8, 8) are the closure's forms, ``c`` (2,) its values.  So a
    frame parameter's term is ``y^T dM1_p d'`` (:func:`_lagrange_row`), and the sum over the
    rows contracts ``dM1`` once with ``sum y d'^T`` (and ``dN2`` with ``sum z D^T``).
    """
    N = joints.shape[0]
    out = np.zeros((N if rows else 1, 20))
    w = _cc_scratch()
    d, d_link = w[1], w[4]
    D, y, z = np.empty(8), np.empty(8), np.empty(8)
    Yd, ZD = np.zeros((8, 8)), np.zeros((8, 8))  # sum y d'^T, sum z D^T
    for n in range(N):
        lam0, lam1 = _lagrange_row(joints[n, 0], joints[n, 1], branch[n], M1, K, c, alpha, a, Q, N2, P,
                                   r[n], w, D, y, z)
        row = n if rows else 0
        for l in range(2):
            acc = 0.0
            for i in range(8):
                for j in range(8):
                    acc += y[i] * M1[i, j] * d_link[l, j]
            out[row, 8 + l] += acc
            out[row, 18 + l] += lam0 * dc[0, l] + lam1 * dc[1, l]
        if rows:
            for p in range(8):
                acc = acc2 = 0.0
                for i in range(8):
                    for j in range(8):
                        acc += y[i] * dM1[p, i, j] * d[j]
                        acc2 += z[i] * dN2[p, i, j] * D[j]
                out[n, p], out[n, 10 + p] = acc, acc2
        else:
            for i in range(8):
                for j in range(8):
                    Yd[i, j] += y[i] * d[j]
                    ZD[i, j] += z[i] * D[j]
    if not rows:
        for p in range(8):
            acc = acc2 = 0.0
            for i in range(8):
                for j in range(8):
                    acc += dM1[p, i, j] * Yd[i, j]
                    acc2 += dN2[p, i, j] * ZD[i, j]
            out[0, p], out[0, 10 + p] = acc, acc2
    return out


def _real_closure(K: Array, c: Array, alpha: float) -> tuple[Array, float, float, float]:
    """The 4C's real closure as a spherical 4R's, ``(K, c, L1, L2)`` of
    :mod:`solver.chains.rotary.loop_kernels`: ``K[0]`` lives in the real block alone (the
    frames' matrices are block lower triangular, ``link_P[0]`` reads the real part), and the
    real part of ``d'`` is the spherical one of link factors ``(sin(alpha/2), cos(alpha/2))``."""
    return np.ascontiguousarray(K[0, :4, :4]), float(c[0]), float(np.sin(alpha / 2)), float(np.cos(alpha / 2))


class SpatialLoopKernels(LoopKernels):
    """The compiled kernels of a spatial 4C: its refinement, grid, closure, circuits and
    gradient, with its whole loop objective and descent where given
    (:mod:`solver.chains.spatial.loop_objective`) and their warm-up calls."""

    def __init__(self, objective: Callable[..., Any] | None = None, descent: Callable[..., Any] | None = None,
                 warm_up: tuple[WarmUp, ...] = ()) -> None:
        self.objective, self.descent = objective, descent
        one, q8 = np.ones(1), np.array([[0.1, 0.2, 0.3, 0.9, 0.0, 0.1, 0.2, 0.0]])
        eye, K2 = np.eye(8), np.stack([np.eye(8)] * 2)
        d3 = np.zeros((8, 8, 8))
        self.warm_up = (
            (spatial_closed_refine, (eye, K2, np.ones(2), 0.5, 0.1, q8, np.zeros((1, 2)), one, one, 1.0, 1)),
            (spatial_closed_grid, (eye, K2, np.ones(2), 0.5, 0.1, read_only(np.zeros((1, 2))),
                                   read_only(one), q8)),
            (spatial_closed_gradient, (eye, d3, K2, np.ones(2), 0.5, 0.1, K2, eye, d3, K2, np.eye(2),
                                       np.zeros((1, 2)), one, q8, True)),
            *warm_up,
        )

    @staticmethod
    def _design(man: Manifold[ClosedChain]) -> tuple[Array, Array, Array, float, float]:
        """``(M1, K, c)`` and the driving dyad's dual link angle ``(alpha, a)``."""
        chain = man.chain
        mats = chain.matrices(man)
        alpha, a = (float(v) for v in man.params[chain.n_dyad - 2 : chain.n_dyad])
        return (np.ascontiguousarray(mats["M1"]), np.ascontiguousarray(mats["K"]),
                np.ascontiguousarray(mats["c"], dtype=np.float64), alpha, a)

    def refine(self, man: Manifold[ClosedChain], q: Array, joints: Array, sign: Array, branch: Array,
               max_angle_step: float, max_steps: int) -> Nearest:
        C = np.ascontiguousarray
        return Nearest(*spatial_closed_refine(*self._design(man), C(q, dtype=np.float64), C(joints, dtype=np.float64),
                                              C(sign, dtype=np.float64), C(branch, dtype=np.float64),
                                              float(max_angle_step), int(max_steps)))

    def grid_distances(self, man: Manifold[ClosedChain], grid: Array, branch: Array,
                       q: Array) -> tuple[Array, Array, Array | None]:
        C = np.ascontiguousarray
        sq, sign, slides = spatial_closed_grid(*self._design(man), C(grid, dtype=np.float64),
                                               C(branch, dtype=np.float64), C(q, dtype=np.float64))
        return sq, sign, slides

    def closure_abc(self, man: Manifold[ClosedChain], x: Array) -> tuple[Array, Array, Array]:
        _, K, c, alpha, _ = self._design(man)
        return rotary_closure_abc(*_real_closure(K, c, alpha), np.ascontiguousarray(x[:, 0], dtype=np.float64))

    def circuit_arcs(self, man: Manifold[ClosedChain]) -> tuple[Array, NDArray[np.bool_]]:
        _, K, c, alpha, _ = self._design(man)
        return rotary_circuit_arcs(*_real_closure(K, c, alpha))

    def sqdist_gradient(self, man: Manifold[ClosedChain], joints: Array, branch: Array, r: Array) -> Array:
        chain = man.chain
        mats = chain.matrices(man)
        M1, K, c, alpha, a = self._design(man)
        C = np.ascontiguousarray
        return spatial_closed_gradient(
            M1, C(mats["dM1"][:8]), K, c, alpha, a, C(mats["Q"]), C(mats["N2"]), C(mats["dN2"][:8]),
            C(chain.dyad2.family.link_P), C(mats["dc"], dtype=np.float64), C(joints, dtype=np.float64),
            C(branch, dtype=np.float64), C(r, dtype=np.float64), True)
