"""Compiled inner problem of the closed chains: the 4R (planar, spherical) and the 4C.

:func:`rotary_closed_refine` and :func:`spatial_closed_refine` are :func:`solver.nearest.refine`
of a closed chain's rows, written as scalar loops for numba: the crank Newton with its
halvings, and for the rows that meet a dead point the walk along the circuit
(:func:`solver.nearest._refine_circuit`), with the loop closure of
:class:`solver.chains.protocol.ClosedChain` solved per point.  In numpy each Newton step of a few
rows costs some two hundred small array calls; here it costs microseconds.  The grid's
distances are compiled for both kinds; the 4R's closure coefficients, circuit arcs and
gradient too.

The algebra is the reference's.  A 4R (``m = 1``) has open joints ``x = (theta, phi)``, the
driving dyad's ``d'(x) = (L1 cos(delta), L1 sin(delta), L2 sin(sigma), L2 cos(sigma))``,
``D = M1 d'`` and the closure ``F(x) = d'^T K d' - c``, which is
``A cos(phi) + B sin(phi) + C`` in phi (three samples fix it), so that
``phi = atan2(B, A) + branch acos(-C / rho)``; the crank derivatives follow from the implicit
function theorem, ``phi_theta = -F_theta / F_phi``.  A 4C (``m = 2``) has crank joints
``(theta, d1)`` and open joints ``(theta, d1, phi, c1)``: the real closure fixes phi as above,
the dual one (affine in ``c1``) the slide, and ``F_x`` is (2, 4).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from solver.chains.kernels import WarmUp, read_only
from solver.chains.protocol import ClosedChain, LoopKernels, Manifold, RotaryFamily
from solver.compiled_algebra import image_residual
from solver.jit import jit
from solver.shared import CIRCUIT_HALVINGS, DEAD_POINT_RATE, MAX_HALVINGS, NEWTON_RTOL, NEWTON_TOL, Array, Nearest


@jit
def _rotary_d(x0: float, x1: float, L1: float, L2: float, d: Array, d_x: Array, d_xx: Array) -> None:
    """``d'`` (4,), ``d'_x`` (2, 4) and ``d'_xx`` (2, 2, 4) at ``(theta, phi) = (x0, x1)``, in
    place (:func:`solver.kernels.rotary_dprime_rows` of one row)."""
    de, si = (x0 - x1) / 2, (x0 + x1) / 2
    cd, sd, cs, ss = np.cos(de), np.sin(de), np.cos(si), np.sin(si)
    d[0], d[1], d[2], d[3] = L1 * cd, L1 * sd, L2 * ss, L2 * cs
    t0, t1, t2, t3 = -L1 * sd / 2, L1 * cd / 2, L2 * cs / 2, -L2 * ss / 2
    d_x[0, 0], d_x[0, 1], d_x[0, 2], d_x[0, 3] = t0, t1, t2, t3
    d_x[1, 0], d_x[1, 1], d_x[1, 2], d_x[1, 3] = -t0, -t1, t2, t3
    for k in range(4):
        v = -0.25 * d[k]
        d_xx[0, 0, k] = d_xx[1, 1, k] = v
        d_xx[0, 1, k] = d_xx[1, 0, k] = v if k >= 2 else -v

@jit
def _residual(x0: float, x1: float, K: Array, c: float, L1: float, L2: float) -> float:
    """The closure ``F = d'^T K d' - c`` at ``(x0, x1)``."""
    de, si = (x0 - x1) / 2, (x0 + x1) / 2
    v0, v1, v2, v3 = L1 * np.cos(de), L1 * np.sin(de), L2 * np.sin(si), L2 * np.cos(si)
    f = 0.0
    for i in range(4):
        vi = v0 if i == 0 else v1 if i == 1 else v2 if i == 2 else v3
        f += vi * (K[i, 0] * v0 + K[i, 1] * v1 + K[i, 2] * v2 + K[i, 3] * v3)
    return f - c

@jit
def _solve_phi(theta: float, branch: float, K: Array, c: float, L1: float, L2: float) -> tuple[float, bool, float]:
    """``phi`` of :meth:`ClosedChain.open_joints` at crank ``theta`` on ``branch``: ``(phi,
    assembles, rho)``."""
    A, B, C = _abc(theta, K, c, L1, L2)
    return _phi_of(A, B, C, branch)

@jit
def _abc(theta: float, K: Array, c: float, L1: float, L2: float) -> tuple[float, float, float]:
    """The closure ``A cos(phi) + B sin(phi) + C`` at crank ``theta``, from phi = 0, pi/2, pi."""
    f0 = _residual(theta, 0.0, K, c, L1, L2)
    f90 = _residual(theta, np.pi / 2, K, c, L1, L2)
    f180 = _residual(theta, np.pi, K, c, L1, L2)
    C = (f0 + f180) / 2
    return (f0 - f180) / 2, f90 - C, C

@jit
def _phi_of(A: float, B: float, C: float, branch: float) -> tuple[float, bool, float]:
    """``phi = atan2(B, A) + branch acos(-C / rho)``: ``(phi, assembles, rho)``."""
    rho = np.hypot(A, B)
    ratio = -C / (rho if rho > 1e-300 else 1e-300)
    valid = abs(ratio) <= 1.0 and rho > 1e-14
    return np.arctan2(B, A) + branch * np.arccos(min(max(ratio, -1.0), 1.0)), valid, rho

@jit
def _half_phi(A: float, B: float, C: float, branch: float) -> tuple[float, float, bool]:
    """``(cos(phi / 2), sin(phi / 2), assembles)`` of :func:`_phi_of`'s ``phi``, by square roots.

    With ``phi = alpha + branch beta``, ``alpha = atan2(B, A)`` in ``(-pi, pi]`` and
    ``beta = acos(-C / rho)`` in ``[0, pi]``, both half angles lie in ``[-pi/2, pi/2]``:
    ``cos(alpha/2) = sqrt((1 + A/rho) / 2)``, ``sin(alpha/2) = sgn(B) sqrt((1 - A/rho) / 2)``
    (the sign of atan2's, zeros' signs included), ``cos(beta/2) = sqrt((1 - C/rho) / 2)`` and
    ``sin(beta/2) = sqrt((1 + C/rho) / 2)``; the angle-sum formulas give ``phi / 2``'s.  Four
    square roots where atan2, acos, cos and sin cost about twice as much (the grid's inner loop)."""
    rho = np.hypot(A, B)
    ratio = -C / (rho if rho > 1e-300 else 1e-300)
    valid = abs(ratio) <= 1.0 and rho > 1e-14
    if not valid:  # phi is :func:`_phi_of`'s clamped one, as the signs of such a row are
        phi = np.arctan2(B, A) + branch * np.arccos(min(max(ratio, -1.0), 1.0))
        return np.cos(phi / 2), np.sin(phi / 2), False
    ca = A / rho
    ca2, sa2 = np.sqrt(max(1.0 + ca, 0.0) / 2), math.copysign(np.sqrt(max(1.0 - ca, 0.0) / 2), B)
    cb2, sb2 = np.sqrt((1.0 + ratio) / 2), branch * np.sqrt((1.0 - ratio) / 2)
    return ca2 * cb2 - sa2 * sb2, sa2 * cb2 + ca2 * sb2, True

@jit
def _dot4(a: Array, b: Array) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]

@jit
def _form(K: Array, a: Array, b: Array) -> float:
    """``a^T K b`` of 4-vectors."""
    acc = 0.0
    for i in range(4):
        acc += a[i] * (K[i, 0] * b[0] + K[i, 1] * b[1] + K[i, 2] * b[2] + K[i, 3] * b[3])
    return acc

@jit
def _scale(K: Array, c: float, d: Array) -> float:
    """:meth:`ClosedChain.closure_scale`: ``|d'|^T |K| |d'| + |c|``."""
    acc = 0.0
    for i in range(4):
        for j in range(4):
            acc += abs(d[i]) * abs(K[i, j]) * abs(d[j])
    return acc + abs(c)

@jit
def _closure_partials(K: Array, c: float, d: Array, d_x: Array, d_xx: Array, F_x: Array, F_xx: Array) -> float:
    """``F`` with ``F_x`` (2,) and ``F_xx`` (2, 2) written in place, from ``d'`` and its
    partials: ``F_x = 2 d'^T K d'_x`` and ``F_xx = 2 (d'_x^T K d'_x + d'^T K d'_xx)``."""
    for a in range(2):
        F_x[a] = 2 * _form(K, d, d_x[a])
        for b in range(2):
            F_xx[a, b] = 2 * (_form(K, d_x[a], d_x[b]) + _form(K, d, d_xx[a, b]))
    return _form(K, d, d) - c

_Scratch = tuple[Array, Array, Array, Array, Array]
"""What :func:`_scratch` makes: ``d'``, ``d'_x``, ``d'_xx``, ``F_x``, ``F_xx``."""


@jit
def _scratch() -> _Scratch:
    """Room for ``d'`` (4,), ``d'_x`` (2, 4), ``d'_xx`` (2, 2, 4), ``F_x`` (2,), ``F_xx`` (2, 2)."""
    return np.empty(4), np.empty((2, 4)), np.empty((2, 2, 4)), np.empty(2), np.empty((2, 2))

@jit
def _crank_point(theta: float, branch: float, M1: Array, K: Array, c: float, L1: float, L2: float,
                 target: Array, D: Array, r: Array, Dj: Array, Djj: Array, w: _Scratch) -> tuple[float, bool]:
    """:meth:`ClosedChain._evaluate` of order 2 at one crank angle: ``D``, ``r = D - target``,
    ``D_j`` and ``D_jj`` (4,) in place (zero where not valid); returns ``(|r|^2, valid)``.
    ``w`` is :func:`_scratch`."""
    phi, valid, _ = _solve_phi(theta, branch, K, c, L1, L2)
    d, d_x, d_xx, F_x, F_xx = w
    _rotary_d(theta, phi, L1, L2, d, d_x, d_xx)
    _closure_partials(K, c, d, d_x, d_xx, F_x, F_xx)
    F_phi = F_x[1] if valid else 1.0
    if abs(F_phi) < 1e-300:  # a dead point: dphi/dtheta is infinite there
        F_phi += 1e-150
    pt = -F_x[0] / F_phi
    phi_tt = -(F_xx[0, 0] + 2 * pt * F_xx[0, 1] + pt * pt * F_xx[1, 1]) / F_phi
    f = 0.0
    finite = True
    for i in range(4):
        acc = acc_j = acc_jj = 0.0
        for j in range(4):
            acc += M1[i, j] * d[j]
            acc_j += M1[i, j] * (d_x[0, j] + pt * d_x[1, j])
            acc_jj += M1[i, j] * (d_xx[0, 0, j] + 2 * pt * d_xx[0, 1, j] + pt * pt * d_xx[1, 1, j]
                                  + d_x[1, j] * phi_tt)
        D[i], Dj[i], Djj[i] = acc, acc_j, acc_jj
        r[i] = acc - target[i]
        f += r[i] * r[i]
        finite = finite and np.isfinite(acc_j) and np.isfinite(acc_jj)
    valid = valid and finite and abs(pt) < DEAD_POINT_RATE
    if not valid:
        Dj[:] = 0.0
        Djj[:] = 0.0
    return f, valid

@jit
def _circuit_point(x0: float, x1: float, M1: Array, K: Array, c: float, L1: float, L2: float,
                   target: Array, D: Array, r: Array, D_x: Array, D_xx: Array, F_x: Array,
                   F_xx: Array, w: _Scratch) -> float:
    """:meth:`ClosedChain.on_circuit` at open joints ``(x0, x1)``: ``D``, ``r``, ``D_x`` (2, 4),
    ``D_xx`` (2, 2, 4), ``F_x`` (2,), ``F_xx`` (2, 2) in place; returns ``|r|^2``."""
    d, d_x, d_xx = w[0], w[1], w[2]
    _rotary_d(x0, x1, L1, L2, d, d_x, d_xx)
    _closure_partials(K, c, d, d_x, d_xx, F_x, F_xx)
    f = image_residual(M1, d, target, D, r)
    for i in range(4):
        for a in range(2):
            acc = 0.0
            for j in range(4):
                acc += M1[i, j] * d_x[a, j]
            D_x[a, i] = acc
            for b in range(2):
                acc = 0.0
                for j in range(4):
                    acc += M1[i, j] * d_xx[a, b, j]
                D_xx[a, b, i] = acc
    return f

@jit
def _project(x0: float, x1: float, K: Array, c: float, L1: float, L2: float,
             w: _Scratch) -> tuple[float, float, bool]:
    """:meth:`ClosedChain.project` of one point: four minimum-norm Newton steps onto ``F = 0``."""
    d, d_x, d_xx, F_x, F_xx = w
    for _ in range(4):
        _rotary_d(x0, x1, L1, L2, d, d_x, d_xx)
        F = _closure_partials(K, c, d, d_x, d_xx, F_x, F_xx)
        if abs(F) < 1e-14 * _scale(K, c, d):
            break
        G = F_x[0] * F_x[0] + F_x[1] * F_x[1] + 1e-300
        x0 -= F_x[0] * F / G
        x1 -= F_x[1] * F / G
    _rotary_d(x0, x1, L1, L2, d, d_x, d_xx)
    F = _form(K, d, d) - c
    return x0, x1, abs(F) < 1e-13 * _scale(K, c, d) and np.isfinite(x0) and np.isfinite(x1)

@jit
def _damped(H: float, g: float) -> float:
    """``-g / (H + mu)``, ``mu`` lifting ``H`` to ``1e-8 |H|`` where it is below ``1e-10 |H|``."""
    scale = abs(H) + 1e-300
    mu = 1e-8 * scale - H if H < 1e-10 * scale else 0.0
    return -g / (H + mu)

@jit
def _walk_circuit(theta: float, branch: float, sign: float, q: Array, M1: Array, K: Array,
                  c: float, L1: float, L2: float, max_angle_step: float,
                  max_steps: int, D_out: Array) -> tuple[float, float, float, float]:
    """:func:`solver.nearest._refine_circuit` of one point: ``(theta, sign, sqdist, branch)``
    with its ``D`` in ``D_out``."""
    target = sign * q
    phi, ok, _ = _solve_phi(theta, branch, K, c, L1, L2)
    x0, x1 = theta, phi
    w = _scratch()
    D, r, D_x, D_xx = np.empty(4), np.empty(4), np.empty((2, 4)), np.empty((2, 2, 4))
    F_x, F_xx = np.empty(2), np.empty((2, 2))
    Dt, rt, Dt_x, Dt_xx = np.empty(4), np.empty(4), np.empty((2, 4)), np.empty((2, 2, 4))
    Ft_x, Ft_xx = np.empty(2), np.empty((2, 2))
    g, H = np.empty(2), np.empty((2, 2))
    f = _circuit_point(x0, x1, M1, K, c, L1, L2, target, D, r, D_x, D_xx, F_x, F_xx, w)
    if not ok:
        f = np.inf
    for _ in range(max_steps):
        for a in range(2):
            g[a] = 2 * _dot4(D_x[a], r)
            for b in range(2):
                H[a, b] = 2 * (_dot4(D_x[a], D_x[b]) + _dot4(D_xx[a, b], r))
        G = F_x[0] * F_x[0] + F_x[1] * F_x[1] + 1e-300
        lam = (F_x[0] * g[0] + F_x[1] * g[1]) / G
        norm = max(np.hypot(F_x[0], F_x[1]), 1e-300)
        t0, t1 = -F_x[1] / norm, F_x[0] / norm  # the circuit's tangent
        gt = t0 * g[0] + t1 * g[1]
        Ht = 0.0
        for a in range(2):
            ta = t0 if a == 0 else t1
            for b in range(2):
                tb = t0 if b == 0 else t1
                Ht += ta * (H[a, b] - lam * F_xx[a, b]) * tb
        u = _damped(Ht, gt)
        dx0, dx1 = t0 * u, t1 * u
        big = max(abs(dx0), abs(dx1))
        shrink = min(1.0, max_angle_step / max(big, 1e-300))
        dx0, dx1, u = dx0 * shrink, dx1 * shrink, u * shrink
        tol = NEWTON_TOL * (1 + max(abs(x0), abs(x1)))
        predicted = -gt * u
        floor = NEWTON_RTOL * f + (1e-15 * (1 + np.abs(D).max())) ** 2
        if not (np.isfinite(f) and max(abs(dx0), abs(dx1)) > tol and predicted > floor):
            break
        moved = False
        for _ in range(CIRCUIT_HALVINGS):
            y0, y1, closes = _project(x0 + dx0, x1 + dx1, K, c, L1, L2, w)
            # A projection that moves farther than half the step has left this circuit.
            off = max(abs(y0 - x0 - dx0), abs(y1 - x1 - dx1)) > 0.5 * max(abs(dx0), abs(dx1))
            ft = _circuit_point(y0, y1, M1, K, c, L1, L2, target, Dt, rt, Dt_x, Dt_xx, Ft_x, Ft_xx, w)
            if closes and not off and np.isfinite(ft) and ft <= f * (1 + 1e-14) + 1e-300:
                x0, x1, f, moved = y0, y1, ft, True
                D[:], r[:], D_x[:], D_xx[:], F_x[:], F_xx[:] = Dt, rt, Dt_x, Dt_xx, Ft_x, Ft_xx
                break
            dx0, dx1 = dx0 / 2, dx1 / 2
            if max(abs(dx0), abs(dx1)) <= tol:
                break
        if not moved:
            break
    # The branch whose phi at this crank angle is the walked one's.
    plus, _, _ = _solve_phi(x0, 1.0, K, c, L1, L2)
    minus, _, _ = _solve_phi(x0, -1.0, K, c, L1, L2)
    gap_p = abs(np.arctan2(np.sin(plus - x1), np.cos(plus - x1)))
    gap_m = abs(np.arctan2(np.sin(minus - x1), np.cos(minus - x1)))
    br = 1.0 if gap_p <= gap_m else -1.0
    d, d_x, d_xx = w[0], w[1], w[2]
    _rotary_d(x0, plus if br > 0 else minus, L1, L2, d, d_x, d_xx)
    dot = 0.0
    for i in range(4):
        acc = 0.0
        for j in range(4):
            acc += M1[i, j] * d[j]
        D_out[i] = acc
        dot += acc * D[i]
    # The walk is on the double cover of the joints (d' has half angles): once round phi
    # it carries -D, the same displacement for the other sign.
    return x0, sign * (-1.0 if dot < 0 else 1.0), f, br

@jit
def rotary_closed_refine(M1: Array, K: Array, c: float, L1: float, L2: float, q: Array,
                         joints: Array, sign: Array, branch: Array, max_angle_step: float,
                         max_steps: int) -> tuple[Array, Array, Array, Array, Array]:
    """:func:`solver.nearest.refine` of a planar or spherical 4R's rows: ``(joints (N, 1), sign
    (N,), D (N, 4), sqdist (N,), branch (N,))`` from crank ``joints`` (N, 1) at ``sign`` and
    ``branch`` (N,).

    ``M1`` (4, 4) is the driving dyad's frame matrix, ``K`` (4, 4) and ``c`` the closure's
    form, ``(L1, L2)`` its link factors (:meth:`PlanarFamily.link_factors`).  Per row: damped
    Newton on the crank angle, ``dx = -g / (H + mu)`` with ``g = 2 D_j . r`` and
    ``H = 2 (D_j . D_j + D_jj . r)``, steps capped at ``max_angle_step`` and halved until the
    distance does not rise; a row whose trial cannot be assembled has met a dead point and
    walks on along the circuit instead, which is kept where it ends nearer.
    """
    N = q.shape[0]
    out_j, out_s, out_D = joints.copy(), sign.copy(), np.empty((N, 4))
    sq, out_b = np.empty(N), branch.copy()
    w = _scratch()
    D, r, Dj, Djj = np.empty(4), np.empty(4), np.empty(4), np.empty(4)
    Dt, rt, Djt, Djjt = np.empty(4), np.empty(4), np.empty(4), np.empty(4)
    target, walked = np.empty(4), np.empty(4)
    for n in range(N):
        for i in range(4):
            target[i] = sign[n] * q[n, i]
        b = branch[n]
        x = joints[n, 0]
        f, valid = _crank_point(x, b, M1, K, c, L1, L2, target, D, r, Dj, Djj, w)
        if not valid:
            f = np.inf  # a start that cannot be assembled never wins
        edge = False
        for _ in range(max_steps):
            g = 2 * _dot4(Dj, r)
            H = 2 * (_dot4(Dj, Dj) + _dot4(Djj, r))
            new = _damped(H, g)
            new *= min(1.0, max_angle_step / max(abs(new), 1e-300))
            tol = NEWTON_TOL * (1 + abs(x))
            floor = NEWTON_RTOL * f + (1e-15 * (1 + np.abs(D).max())) ** 2
            if not (abs(new) > tol and -g * new > floor):
                break
            moved = False
            for _ in range(MAX_HALVINGS):
                ft, vt = _crank_point(x + new, b, M1, K, c, L1, L2, target, Dt, rt, Djt, Djjt, w)
                if not vt:
                    edge = True  # a dead point: the walk below goes on past it
                    break
                if ft <= f * (1 + 1e-14) + 1e-300:
                    x, f, moved = x + new, ft, True
                    D[:], r[:], Dj[:], Djj[:] = Dt, rt, Djt, Djjt
                    break
                new /= 2
                if abs(new) <= tol:
                    break
            if not moved or edge:
                break
        out_j[n, 0], sq[n] = x, f
        out_D[n] = D
        if edge and np.isfinite(f):
            theta, s, fw, bw = _walk_circuit(x, b, sign[n], q[n], M1, K, c, L1, L2,
                                             max_angle_step, max_steps, walked)
            if fw < f:
                out_j[n, 0], out_s[n], sq[n], out_b[n] = theta, s, fw, bw
                out_D[n] = walked
    return out_j, out_s, out_D, sq, out_b

@jit
def rotary_closure_abc(K: Array, c: float, L1: float, L2: float, theta: Array) -> tuple[Array, Array, Array]:
    """:meth:`ClosedChain._closure_abc` of a rotary chain at crank angles ``theta`` (N,): the
    closure's ``A, B, C`` (N,) in ``A cos(phi) + B sin(phi) + C``, from phi = 0, pi/2, pi."""
    N = theta.shape[0]
    A, B, C = np.empty(N), np.empty(N), np.empty(N)
    for n in range(N):
        A[n], B[n], C[n] = _abc(theta[n], K, c, L1, L2)
    return A, B, C

@jit
def _residual_half(cd: float, sd: float, cs: float, ss: float, K: Array, c: float, L1: float, L2: float) -> float:
    """The closure ``F = d'^T K d' - c`` from the cosines and sines of ``d'``'s half angles
    ``delta`` and ``sigma``."""
    v0, v1, v2, v3 = L1 * cd, L1 * sd, L2 * ss, L2 * cs
    f = 0.0
    for i in range(4):
        vi = v0 if i == 0 else v1 if i == 1 else v2 if i == 2 else v3
        f += vi * (K[i, 0] * v0 + K[i, 1] * v1 + K[i, 2] * v2 + K[i, 3] * v3)
    return f - c

@jit
def rotary_closed_grid(M1: Array, K: Array, c: float, L1: float, L2: float, grid: Array,
                       branch: Array, q: Array) -> tuple[Array, Array]:
    """:func:`solver.nearest.grid_distances` of a rotary closed chain: squared distances (G, N)
    from the crank angles ``grid`` (G, 1) on ``branch`` (G,) to the task ``q`` (N, 4), inf
    where the chain does not assemble, at the best signs (G, N):
    ``|D - s q|^2 = |D|^2 + |q|^2 - 2 |D . q|``.

    The half angles' cosines and sines come from those of ``theta / 2`` and ``phi / 2`` by
    the angle-sum formulas (the closure's three samples at phi = 0, pi/2, pi too), and
    those of ``phi / 2`` by square roots (:func:`_half_phi`): two sines and cosines an angle
    and four square roots a row, where :func:`_abc` and ``d'`` take sixteen trigonometric
    calls; the same numbers as :meth:`ClosedChain._evaluate`'s to rounding."""
    G, N = grid.shape[0], q.shape[0]
    sq, sign = np.empty((G, N)), np.empty((G, N))
    qq = np.empty(N)
    for n in range(N):
        qq[n] = _dot4(q[n], q[n])
    d, D = np.empty(4), np.empty(4)
    # The usual grid is one crank circle on each branch: the closure at each angle serves both.
    half = G // 2
    twice = G % 2 == 0
    for g in range(half):
        twice = twice and grid[g, 0] == grid[half + g, 0]
    abc = np.empty((G, 5))  # A, B, C, cos(theta / 2), sin(theta / 2)
    r = np.sqrt(0.5)
    for g in range(G):
        if twice and g >= half:
            abc[g] = abc[g - half]
            continue
        ch, sh = np.cos(grid[g, 0] / 2), np.sin(grid[g, 0] / 2)
        f0 = _residual_half(ch, sh, ch, sh, K, c, L1, L2)  # phi = 0
        f90 = _residual_half((ch + sh) * r, (sh - ch) * r, (ch - sh) * r, (sh + ch) * r, K, c, L1, L2)
        f180 = _residual_half(sh, -ch, -sh, ch, K, c, L1, L2)
        C = (f0 + f180) / 2
        abc[g, 0], abc[g, 1], abc[g, 2], abc[g, 3], abc[g, 4] = (f0 - f180) / 2, f90 - C, C, ch, sh
    for g in range(G):
        cp, sp, valid = _half_phi(abc[g, 0], abc[g, 1], abc[g, 2], branch[g])
        ch, sh = abc[g, 3], abc[g, 4]
        # delta = (theta - phi) / 2, sigma = (theta + phi) / 2
        d[0], d[1] = L1 * (ch * cp + sh * sp), L1 * (sh * cp - ch * sp)
        d[2], d[3] = L2 * (sh * cp + ch * sp), L2 * (ch * cp - sh * sp)
        for i in range(4):
            D[i] = M1[i, 0] * d[0] + M1[i, 1] * d[1] + M1[i, 2] * d[2] + M1[i, 3] * d[3]
        DD = _dot4(D, D)
        for n in range(N):
            Dq = _dot4(D, q[n])
            sign[g, n] = 1.0 if Dq >= 0 else -1.0
            sq[g, n] = max(DD + qq[n] - 2 * abs(Dq), 0.0) if valid else np.inf
    return sq, sign

@jit
def _disc(theta: float, K: Array, c: float, L1: float, L2: float) -> float:
    """``A^2 + B^2 - C^2`` at crank ``theta``: positive where the loop closes."""
    A, B, C = _abc(theta, K, c, L1, L2)
    return A * A + B * B - C * C

@jit
def rotary_circuit_arcs(K: Array, c: float, L1: float, L2: float) -> tuple[Array, NDArray[np.bool_]]:
    """:meth:`ClosedChain.circuit_arcs` of a rotary chain: the sorted crank angles (r,) where
    ``disc`` changes sign and whether each arc (max(r, 1),) assembles.  The five Fourier
    coefficients of ``disc`` come from eight samples by a direct DFT, its roots on the unit
    circle from those of ``z^2 disc``."""
    samples = np.empty(8)
    for j in range(8):
        samples[j] = _disc(2 * np.pi * j / 8, K, c, L1, L2)
    coeffs = np.empty(5, dtype=np.complex128)
    for slot, k in enumerate((2, 1, 0, 7, 6)):  # z^4 .. z^0
        acc = 0j
        for j in range(8):
            acc += samples[j] * np.exp(-2j * np.pi * j * k / 8)
        coeffs[slot] = acc / 8
    scale = np.abs(coeffs).max()
    angles = np.empty(4)
    r = 0
    if scale > 0:
        lead = 0
        while np.abs(coeffs[lead]) == 0:  # np.roots drops zero leading coefficients
            lead += 1
        for z in np.roots(coeffs[lead:]):
            if abs(abs(z) - 1) < 1e-6:
                angles[r] = np.rint((np.angle(z) % (2 * np.pi)) * 1e12) / 1e12
                r += 1
    ends = np.unique(angles[:r])
    R = ends.size
    assembles = np.empty(max(R, 1), dtype=np.bool_)
    if R == 0:
        assembles[0] = _disc(0.0, K, c, L1, L2) > 0  # numpy's mids: one zero
    for i in range(R):
        lo = ends[i - 1] - 2 * np.pi if i == 0 else ends[i - 1]
        assembles[i] = _disc((lo + ends[i]) / 2, K, c, L1, L2) > 0
    return ends, assembles

@jit
def rotary_closed_gradient(M1: Array, dM1: Array, K: Array, c: float, L1: float, L2: float,
                           dL1: float, dL2: float, Q: Array, N2: Array, dN2: Array, P: Array,
                           dc: float, joints: Array, branch: Array, r: Array) -> Array:
    """:meth:`ClosedChain._sqdist_gradient` of a rotary chain: ``d|D_i - s_i q_i|^2 / dp``
    (N, 10) at crank ``joints`` (N, 1) on ``branch`` (N,) with residuals ``r`` (N, 4).

    Lagrange's form, ``2 r^T dD/dp - lam dF/dp`` at fixed open joints, with
    ``lam = F_x . g / |F_x|^2`` and ``g = 2 D_x r``: ``dD/dp`` is ``dM1 d'`` for the driving
    frames and ``M1 d'_link`` for its link; ``dF/dp`` is ``2 (Q D) . dD/dp`` for the driving
    dyad, ``2 (P e) . (dN2 D)`` with ``e = N2 D`` for the follower, ``-dc`` for its link.
    """
    N = joints.shape[0]
    out = np.empty((N, 10))
    d, d_x, d_xx = np.empty(4), np.empty((2, 4)), np.empty((2, 2, 4))
    d_link, D, QD, Pe, Dx = np.empty(4), np.empty(4), np.empty(4), np.empty(4), np.empty(4)
    Dp, e = np.empty(4), np.empty(4)
    for n in range(N):
        theta = joints[n, 0]
        phi, _, _ = _solve_phi(theta, branch[n], K, c, L1, L2)
        _rotary_d(theta, phi, L1, L2, d, d_x, d_xx)
        de, si = (theta - phi) / 2, (theta + phi) / 2
        d_link[0], d_link[1] = dL1 * np.cos(de), dL1 * np.sin(de)
        d_link[2], d_link[3] = dL2 * np.sin(si), dL2 * np.cos(si)
        for i in range(4):
            D[i] = M1[i, 0] * d[0] + M1[i, 1] * d[1] + M1[i, 2] * d[2] + M1[i, 3] * d[3]
        for i in range(4):
            QD[i] = Q[i, 0] * D[0] + Q[i, 1] * D[1] + Q[i, 2] * D[2] + Q[i, 3] * D[3]
            e[i] = N2[i, 0] * D[0] + N2[i, 1] * D[1] + N2[i, 2] * D[2] + N2[i, 3] * D[3]
        for i in range(4):
            Pe[i] = P[i, 0] * e[0] + P[i, 1] * e[1] + P[i, 2] * e[2] + P[i, 3] * e[3]
        rn = r[n]
        g0 = g1 = F0 = F1 = 0.0
        for a in range(2):
            for i in range(4):
                Dx[i] = M1[i, 0] * d_x[a, 0] + M1[i, 1] * d_x[a, 1] + M1[i, 2] * d_x[a, 2] + M1[i, 3] * d_x[a, 3]
            ga, Fa = 2 * _dot4(Dx, rn), 2 * _form(K, d, d_x[a])
            if a == 0:
                g0, F0 = ga, Fa
            else:
                g1, F1 = ga, Fa
        lam = (F0 * g0 + F1 * g1) / (F0 * F0 + F1 * F1 + 1e-300)
        for p in range(5):
            for i in range(4):
                if p == 4:  # the driving link enters through d' only
                    Dp[i] = M1[i, 0] * d_link[0] + M1[i, 1] * d_link[1] + M1[i, 2] * d_link[2] + M1[i, 3] * d_link[3]
                else:
                    Dp[i] = dM1[p, i, 0] * d[0] + dM1[p, i, 1] * d[1] + dM1[p, i, 2] * d[2] + dM1[p, i, 3] * d[3]
            out[n, p] = 2 * _dot4(rn, Dp) - lam * 2 * _dot4(QD, Dp)
        for p in range(5, 9):
            for i in range(4):
                Dp[i] = (dN2[p - 5, i, 0] * D[0] + dN2[p - 5, i, 1] * D[1] + dN2[p - 5, i, 2] * D[2]
                         + dN2[p - 5, i, 3] * D[3])
            out[n, p] = -lam * 2 * _dot4(Pe, Dp)
        out[n, 9] = lam * dc
    return out


class RotaryLoopKernels(LoopKernels):
    """The compiled kernels of a planar or spherical 4R, for its family's link factors, with its
    whole loop objective and descent where given (:mod:`solver.chains.rotary.loop_objective`)
    and their warm-up calls."""

    def __init__(self, family: RotaryFamily, objective: Callable[..., Any] | None = None,
                 descent: Callable[..., Any] | None = None, warm_up: tuple[WarmUp, ...] = ()) -> None:
        self.family = family
        self.objective, self.descent = objective, descent
        eye, one = np.eye(4), np.ones(1)
        q4 = np.array([[0.1, 0.2, 0.3, 0.9]])
        branch = read_only(one)
        self.warm_up = (
            (rotary_closed_refine, (eye, eye, 0.1, 0.5, 1.0, q4, np.zeros((1, 1)), one, one, 1.0, 1)),
            (rotary_closure_abc, (eye, 0.1, 0.5, 1.0, np.zeros(1))),
            (rotary_closed_grid, (eye, eye, 0.1, 0.5, 1.0, read_only(np.zeros((1, 1))), branch, q4)),
            (rotary_circuit_arcs, (eye, 0.1, 0.5, 1.0)),
            (rotary_closed_gradient, (eye, np.zeros((5, 4, 4)), eye, 0.1, 0.5, 1.0, 0.5, 0.0, eye, eye,
                                      np.zeros((5, 4, 4)), eye, 0.1, np.zeros((1, 1)), one, q4)),
            *warm_up,
        )

    def _closure(self, man: Manifold[ClosedChain]) -> tuple[Array, float, float, float]:
        """``(K, c, L1, L2)`` of the closure ``d'^T K d' - c``, as the kernels take them."""
        chain = man.chain
        mats = chain.matrices(man)
        L1, L2, _, _ = self.family.link_factors(man.params[chain.n_dyad - 1 : chain.n_dyad])
        return np.ascontiguousarray(mats["K"][0]), float(mats["c"][0]), L1, L2

    def _design(self, man: Manifold[ClosedChain]) -> tuple[Array, Array, float, float, float]:
        return (np.ascontiguousarray(man.chain.matrices(man)["M1"]), *self._closure(man))

    def refine(self, man: Manifold[ClosedChain], q: Array, joints: Array, sign: Array, branch: Array,
               max_angle_step: float, max_steps: int) -> Nearest:
        C = np.ascontiguousarray
        return Nearest(*rotary_closed_refine(*self._design(man), C(q, dtype=np.float64), C(joints, dtype=np.float64),
                                             C(sign, dtype=np.float64), C(branch, dtype=np.float64),
                                             float(max_angle_step), int(max_steps)))

    def grid_distances(self, man: Manifold[ClosedChain], grid: Array, branch: Array,
                       q: Array) -> tuple[Array, Array, Array | None]:
        C = np.ascontiguousarray
        sq, sign = rotary_closed_grid(*self._design(man), C(grid, dtype=np.float64), C(branch, dtype=np.float64),
                                      C(q, dtype=np.float64))
        return sq, sign, None

    def closure_abc(self, man: Manifold[ClosedChain], x: Array) -> tuple[Array, Array, Array]:
        return rotary_closure_abc(*self._closure(man), np.ascontiguousarray(x[:, 0], dtype=np.float64))

    def circuit_arcs(self, man: Manifold[ClosedChain]) -> tuple[Array, NDArray[np.bool_]]:
        return rotary_circuit_arcs(*self._closure(man))

    def sqdist_gradient(self, man: Manifold[ClosedChain], joints: Array, branch: Array, r: Array) -> Array:
        """The Lagrange-form gradient (N, n_params); the driven dyad's own ``P`` and link:
        a slider dyad has no link (``dc`` empty), so its chain has no link column."""
        chain = man.chain
        mats = chain.matrices(man)
        K, c, L1, L2 = self._closure(man)
        _, _, dL1, dL2 = self.family.link_factors(man.params[chain.n_dyad - 1 : chain.n_dyad])
        dc = float(mats["dc"][0, 0]) if mats["dc"].size else 0.0
        C = np.ascontiguousarray
        return rotary_closed_gradient(
            C(mats["M1"]), C(mats["dM1"]), K, c, L1, L2, dL1, dL2, C(mats["Q"][0]), C(mats["N2"]),
            C(mats["dN2"]), C(chain.dyad2.family.link_P[0]), dc,
            C(joints, dtype=np.float64).reshape(-1, 1), C(branch, dtype=np.float64), C(r, dtype=np.float64),
        )[:, : chain.n_params]
