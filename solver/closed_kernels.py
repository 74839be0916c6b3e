"""Compiled inner refinement of the rotary closed chains (planar and spherical 4R).

:func:`rotary_closed_refine` is :func:`solver.inner.refine` of a 4R's rows, written as scalar
loops for numba: the crank-angle Newton with its halvings, and for the rows that meet a
dead point the walk along the circuit (:func:`solver.inner._refine_circuit`), with the loop
closure of :class:`solver.chains.base.ClosedChain` solved per point.  In numpy each Newton
step of a few rows costs some two hundred small array calls; here it costs microseconds.

The algebra is the reference's, with ``m = 1``: open joints ``x = (theta, phi)``, the
driving dyad's ``d'(x) = (L1 cos(delta), L1 sin(delta), L2 sin(sigma), L2 cos(sigma))``,
``D = M1 d'`` and the closure ``F(x) = d'^T K d' - c``, which is
``A cos(phi) + B sin(phi) + C`` in phi (three samples fix it), so that
``phi = atan2(B, A) + branch acos(-C / rho)``.  The crank derivatives follow from the
implicit function theorem, ``phi_theta = -F_theta / F_phi``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from solver.chains.base import DEAD_POINT_RATE, Manifold
from solver.inner import CIRCUIT_HALVINGS, MAX_HALVINGS, NEWTON_RTOL, NEWTON_TOL, Nearest
from solver.kernels import _jit

Array = NDArray[np.float64]


@_jit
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


@_jit
def _residual(x0: float, x1: float, K: Array, c: float, L1: float, L2: float) -> float:
    """The closure ``F = d'^T K d' - c`` at ``(x0, x1)``."""
    de, si = (x0 - x1) / 2, (x0 + x1) / 2
    v0, v1, v2, v3 = L1 * np.cos(de), L1 * np.sin(de), L2 * np.sin(si), L2 * np.cos(si)
    f = 0.0
    for i in range(4):
        vi = v0 if i == 0 else v1 if i == 1 else v2 if i == 2 else v3
        f += vi * (K[i, 0] * v0 + K[i, 1] * v1 + K[i, 2] * v2 + K[i, 3] * v3)
    return f - c


@_jit
def _solve_phi(theta: float, branch: float, K: Array, c: float, L1: float, L2: float) -> tuple[float, bool, float]:
    """``phi`` of :meth:`ClosedChain.open_joints` at crank ``theta`` on ``branch``: ``(phi,
    assembles, rho)``."""
    f0 = _residual(theta, 0.0, K, c, L1, L2)
    f90 = _residual(theta, np.pi / 2, K, c, L1, L2)
    f180 = _residual(theta, np.pi, K, c, L1, L2)
    C = (f0 + f180) / 2
    A, B = (f0 - f180) / 2, f90 - C
    rho = np.hypot(A, B)
    ratio = -C / (rho if rho > 1e-300 else 1e-300)
    valid = abs(ratio) <= 1.0 and rho > 1e-14
    return np.arctan2(B, A) + branch * np.arccos(min(max(ratio, -1.0), 1.0)), valid, rho


@_jit
def _dot4(a: Array, b: Array) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]


@_jit
def _form(K: Array, a: Array, b: Array) -> float:
    """``a^T K b`` of 4-vectors."""
    acc = 0.0
    for i in range(4):
        acc += a[i] * (K[i, 0] * b[0] + K[i, 1] * b[1] + K[i, 2] * b[2] + K[i, 3] * b[3])
    return acc


@_jit
def _scale(K: Array, c: float, d: Array) -> float:
    """:meth:`ClosedChain.closure_scale`: ``|d'|^T |K| |d'| + |c|``."""
    acc = 0.0
    for i in range(4):
        for j in range(4):
            acc += abs(d[i]) * abs(K[i, j]) * abs(d[j])
    return acc + abs(c)


@_jit
def _closure_partials(K: Array, c: float, d: Array, d_x: Array, d_xx: Array, F_x: Array, F_xx: Array) -> float:
    """``F`` with ``F_x`` (2,) and ``F_xx`` (2, 2) written in place, from ``d'`` and its
    partials: ``F_x = 2 d'^T K d'_x`` and ``F_xx = 2 (d'_x^T K d'_x + d'^T K d'_xx)``."""
    for a in range(2):
        F_x[a] = 2 * _form(K, d, d_x[a])
        for b in range(2):
            F_xx[a, b] = 2 * (_form(K, d_x[a], d_x[b]) + _form(K, d, d_xx[a, b]))
    return _form(K, d, d) - c


@_jit
def _scratch() -> tuple[Array, Array, Array, Array, Array]:
    """Room for ``d'`` (4,), ``d'_x`` (2, 4), ``d'_xx`` (2, 2, 4), ``F_x`` (2,), ``F_xx`` (2, 2)."""
    return np.empty(4), np.empty((2, 4)), np.empty((2, 2, 4)), np.empty(2), np.empty((2, 2))


@_jit
def _crank_point(theta: float, branch: float, M1: Array, K: Array, c: float, L1: float, L2: float,
                 target: Array, D: Array, r: Array, Dj: Array, Djj: Array, w: Array) -> tuple[float, bool]:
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


@_jit
def _circuit_point(x0: float, x1: float, M1: Array, K: Array, c: float, L1: float, L2: float,
                   target: Array, D: Array, r: Array, D_x: Array, D_xx: Array, F_x: Array,
                   F_xx: Array, w: Array) -> float:
    """:meth:`ClosedChain.on_circuit` at open joints ``(x0, x1)``: ``D``, ``r``, ``D_x`` (2, 4),
    ``D_xx`` (2, 2, 4), ``F_x`` (2,), ``F_xx`` (2, 2) in place; returns ``|r|^2``."""
    d, d_x, d_xx = w[0], w[1], w[2]
    _rotary_d(x0, x1, L1, L2, d, d_x, d_xx)
    _closure_partials(K, c, d, d_x, d_xx, F_x, F_xx)
    f = 0.0
    for i in range(4):
        acc = 0.0
        for j in range(4):
            acc += M1[i, j] * d[j]
        D[i] = acc
        r[i] = acc - target[i]
        f += r[i] * r[i]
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


@_jit
def _project(x0: float, x1: float, K: Array, c: float, L1: float, L2: float,
             w: Array) -> tuple[float, float, bool]:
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


@_jit
def _damped(H: float, g: float) -> float:
    """``-g / (H + mu)``, ``mu`` lifting ``H`` to ``1e-8 |H|`` where it is below ``1e-10 |H|``."""
    scale = abs(H) + 1e-300
    mu = 1e-8 * scale - H if H < 1e-10 * scale else 0.0
    return -g / (H + mu)


@_jit
def _walk_circuit(theta: float, branch: float, sign: float, q: Array, M1: Array, K: Array,
                  c: float, L1: float, L2: float, max_angle_step: float,
                  max_steps: int, D_out: Array) -> tuple[float, float, float, float]:
    """:func:`solver.inner._refine_circuit` of one point: ``(theta, sign, sqdist, branch)``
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


@_jit
def rotary_closed_refine(M1: Array, K: Array, c: float, L1: float, L2: float, q: Array,
                         joints: Array, sign: Array, branch: Array, max_angle_step: float,
                         max_steps: int) -> tuple[Array, Array, Array, Array, Array]:
    """:func:`solver.inner.refine` of a planar or spherical 4R's rows: ``(joints (N, 1), sign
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


ROTARY_CLOSED = ("planar_4r", "spherical_4r")
"""The closed chains whose refinement :func:`closed_refine` compiles."""


def closed_refine(man: Manifold, q: Array, joints: Array, sign: Array, branch: Array,
                  max_angle_step: float, max_steps: int) -> Nearest | None:
    """:func:`solver.inner.refine` of a rotary closed chain, compiled; None for other chains,
    or where the kernels are not compiled or :data:`solver.kernels.ENABLED` is off."""
    from solver import kernels

    chain = man.chain
    if not (kernels.COMPILED and kernels.ENABLED) or chain.name not in ROTARY_CLOSED:
        return None
    mats = chain._mats(man)
    L1, L2, _, _ = chain.family.link_factors(man.params[chain.n_dyad - 1 : chain.n_dyad])
    out = rotary_closed_refine(
        np.ascontiguousarray(mats["M1"]), np.ascontiguousarray(mats["K"][0]), float(mats["c"][0]),
        L1, L2, np.ascontiguousarray(q, dtype=np.float64),
        np.ascontiguousarray(joints, dtype=np.float64).reshape(-1, 1),
        np.ascontiguousarray(sign, dtype=np.float64), np.ascontiguousarray(branch, dtype=np.float64),
        float(max_angle_step), int(max_steps))
    return Nearest(*out)


@_jit
def rotary_closure_abc(K: Array, c: float, L1: float, L2: float, theta: Array) -> tuple[Array, Array, Array]:
    """:meth:`ClosedChain._closure_abc` of a rotary chain at crank angles ``theta`` (N,): the
    closure's ``A, B, C`` (N,) in ``A cos(phi) + B sin(phi) + C``, from phi = 0, pi/2, pi."""
    N = theta.shape[0]
    A, B, C = np.empty(N), np.empty(N), np.empty(N)
    for n in range(N):
        f0 = _residual(theta[n], 0.0, K, c, L1, L2)
        f90 = _residual(theta[n], np.pi / 2, K, c, L1, L2)
        f180 = _residual(theta[n], np.pi, K, c, L1, L2)
        C[n] = (f0 + f180) / 2
        A[n], B[n] = (f0 - f180) / 2, f90 - C[n]
    return A, B, C
