"""Compiled inner problem of the closed chains: the 4R (planar, spherical) and the 4C.

:func:`rotary_closed_refine` and :func:`spatial_closed_refine` are :func:`solver.inner.refine`
of a closed chain's rows, written as scalar loops for numba: the crank Newton with its
halvings, and for the rows that meet a dead point the walk along the circuit
(:func:`solver.inner._refine_circuit`), with the loop closure of
:class:`solver.chains.base.ClosedChain` solved per point.  In numpy each Newton step of a few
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

import numpy as np
from numpy.typing import NDArray

from solver.chains.base import DEAD_POINT_RATE, Manifold
from solver.inner import CIRCUIT_HALVINGS, MAX_HALVINGS, NEWTON_RTOL, NEWTON_TOL, Nearest
from solver.kernels import _cc_dprime, _image, _jit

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
    A, B, C = _abc(theta, K, c, L1, L2)
    return _phi_of(A, B, C, branch)


@_jit
def _abc(theta: float, K: Array, c: float, L1: float, L2: float) -> tuple[float, float, float]:
    """The closure ``A cos(phi) + B sin(phi) + C`` at crank ``theta``, from phi = 0, pi/2, pi."""
    f0 = _residual(theta, 0.0, K, c, L1, L2)
    f90 = _residual(theta, np.pi / 2, K, c, L1, L2)
    f180 = _residual(theta, np.pi, K, c, L1, L2)
    C = (f0 + f180) / 2
    return (f0 - f180) / 2, f90 - C, C


@_jit
def _phi_of(A: float, B: float, C: float, branch: float) -> tuple[float, bool, float]:
    """``phi = atan2(B, A) + branch acos(-C / rho)``: ``(phi, assembles, rho)``."""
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
    f = _image(M1, d, target, D, r)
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
"""The closed chains whose closure, circuits and gradient are compiled too."""

COMPILED_CLOSED = (*ROTARY_CLOSED, "spatial_4c")
"""Every closed chain whose refinement and grid are compiled."""


def _design_args(man: Manifold) -> tuple | None:
    """The arguments a closed chain's kernels take first: ``(M1, K, c)`` and the driving
    link, ``(L1, L2)`` (:meth:`PlanarFamily.link_factors`) for a 4R, ``(alpha, a)`` for a
    4C; None where the chain has no kernels, they are not compiled, or
    :data:`solver.kernels.ENABLED` is off."""
    from solver import kernels

    chain = man.chain
    if not (kernels.COMPILED and kernels.ENABLED) or chain.name not in COMPILED_CLOSED:
        return None
    M1 = np.ascontiguousarray(chain._mats(man)["M1"])
    if chain.name in ROTARY_CLOSED:
        return (M1, *chain._rotary_closure(man))
    mats = chain._mats(man)
    alpha, a = (float(v) for v in man.params[chain.n_dyad - 2 : chain.n_dyad])
    return M1, np.ascontiguousarray(mats["K"]), np.ascontiguousarray(mats["c"], dtype=np.float64), alpha, a


def closed_refine(man: Manifold, q: Array, joints: Array, sign: Array, branch: Array,
                  max_angle_step: float, max_steps: int) -> Nearest | None:
    """:func:`solver.inner.refine` of a closed chain, compiled; None as for :func:`_design_args`."""
    args = _design_args(man)
    if args is None:
        return None
    kernel = rotary_closed_refine if man.chain.name in ROTARY_CLOSED else spatial_closed_refine
    C = np.ascontiguousarray
    return Nearest(*kernel(*args, C(q, dtype=np.float64), C(joints, dtype=np.float64),
                           C(sign, dtype=np.float64), C(branch, dtype=np.float64),
                           float(max_angle_step), int(max_steps)))


@_jit
def rotary_closure_abc(K: Array, c: float, L1: float, L2: float, theta: Array) -> tuple[Array, Array, Array]:
    """:meth:`ClosedChain._closure_abc` of a rotary chain at crank angles ``theta`` (N,): the
    closure's ``A, B, C`` (N,) in ``A cos(phi) + B sin(phi) + C``, from phi = 0, pi/2, pi."""
    N = theta.shape[0]
    A, B, C = np.empty(N), np.empty(N), np.empty(N)
    for n in range(N):
        A[n], B[n], C[n] = _abc(theta[n], K, c, L1, L2)
    return A, B, C


@_jit
def rotary_closed_grid(M1: Array, K: Array, c: float, L1: float, L2: float, grid: Array,
                       branch: Array, q: Array) -> tuple[Array, Array]:
    """:func:`solver.inner._grid_distances` of a rotary closed chain: squared distances (G, N)
    from the crank angles ``grid`` (G, 1) on ``branch`` (G,) to the task ``q`` (N, 4), inf
    where the chain does not assemble, at the best signs (G, N):
    ``|D - s q|^2 = |D|^2 + |q|^2 - 2 |D . q|``."""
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
    abc = np.empty((G, 3))
    for g in range(G):
        if twice and g >= half:
            abc[g] = abc[g - half]
        else:
            abc[g, 0], abc[g, 1], abc[g, 2] = _abc(grid[g, 0], K, c, L1, L2)
    for g in range(G):
        theta = grid[g, 0]
        phi, valid, _ = _phi_of(abc[g, 0], abc[g, 1], abc[g, 2], branch[g])
        de, si = (theta - phi) / 2, (theta + phi) / 2
        d[0], d[1], d[2], d[3] = L1 * np.cos(de), L1 * np.sin(de), L2 * np.sin(si), L2 * np.cos(si)
        for i in range(4):
            D[i] = M1[i, 0] * d[0] + M1[i, 1] * d[1] + M1[i, 2] * d[2] + M1[i, 3] * d[3]
        DD = _dot4(D, D)
        for n in range(N):
            Dq = _dot4(D, q[n])
            sign[g, n] = 1.0 if Dq >= 0 else -1.0
            sq[g, n] = max(DD + qq[n] - 2 * abs(Dq), 0.0) if valid else np.inf
    return sq, sign


def closed_grid_distances(man: Manifold, grid: Array, branch: Array,
                          q: Array) -> tuple[Array, Array, Array | None] | None:
    """:func:`solver.inner._grid_distances` of a closed chain, compiled, ``(sq, sign,
    slides)``; None as for :func:`_design_args`."""
    args = _design_args(man)
    if args is None:
        return None
    C = np.ascontiguousarray
    rows = (C(grid, dtype=np.float64), C(branch, dtype=np.float64), C(q, dtype=np.float64))
    if man.chain.name in ROTARY_CLOSED:
        return (*rotary_closed_grid(*args, *rows), None)
    return spatial_closed_grid(*args, *rows)


@_jit
def _disc(theta: float, K: Array, c: float, L1: float, L2: float) -> float:
    """``A^2 + B^2 - C^2`` at crank ``theta``: positive where the loop closes."""
    A, B, C = _abc(theta, K, c, L1, L2)
    return A * A + B * B - C * C


@_jit
def rotary_circuit_arcs(K: Array, c: float, L1: float, L2: float) -> tuple[Array, Array]:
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


@_jit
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
                Dp[i] = dN2[p - 5, i, 0] * D[0] + dN2[p - 5, i, 1] * D[1] + dN2[p - 5, i, 2] * D[2] + dN2[p - 5, i, 3] * D[3]
            out[n, p] = -lam * 2 * _dot4(Pe, Dp)
        out[n, 9] = lam * dc
    return out


def closed_gradient(man: Manifold, joints: Array, branch: Array, r: Array) -> Array | None:
    """:meth:`ClosedChain._sqdist_gradient` of a rotary closed chain, compiled, (N, 10);
    None as for :func:`closed_refine`."""
    from solver import kernels

    chain = man.chain
    if not (kernels.COMPILED and kernels.ENABLED) or chain.name not in ROTARY_CLOSED:
        return None
    mats = chain._mats(man)
    K, c, L1, L2 = chain._rotary_closure(man)
    _, _, dL1, dL2 = chain.family.link_factors(man.params[chain.n_dyad - 1 : chain.n_dyad])
    C = np.ascontiguousarray
    return rotary_closed_gradient(
        C(mats["M1"]), C(mats["dM1"]), K, c, L1, L2, dL1, dL2, C(mats["Q"][0]), C(mats["N2"]),
        C(mats["dN2"]), C(chain.family.link_P[0]), float(mats["dc"][0, 0]),
        C(joints, dtype=np.float64).reshape(-1, 1), C(branch, dtype=np.float64), C(r, dtype=np.float64))


# -- the spatial 4C: two constraints, joints (theta, d1), open joints (theta, d1, phi, c1) ---------
@_jit
def _cc_d0(x0: float, x1: float, x2: float, x3: float, alpha: float, a: float, d: Array) -> None:
    """:func:`solver.chains.zxz.spatial_dprime` of order 0 at ``(theta, d1, phi, c1)``: the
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


@_jit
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


@_jit
def _cc_open(theta: float, d1: float, branch: float, K: Array, c: Array, alpha: float, a: float,
             x: Array, d: Array) -> bool:
    """:meth:`ClosedChain.open_joints` of a 4C: ``x = (theta, d1, phi, c1)`` in place, and
    whether it assembles.  The real closure fixes phi; the dual one, affine in ``c1``, the
    slide, where its slope (by transference the real closure's slope in phi) is not zero."""
    phi, valid, rho = _cc_phi(theta, d1, branch, K, c, alpha, a, d)
    return _cc_slide(theta, d1, phi, rho, K, c, alpha, a, x, d) and valid


@_jit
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


@_jit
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


@_jit
def _inv2(A: Array, out: Array) -> None:
    det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    if det == 0.0:  # underflow of a regularised dead point: an infinite rate, as numpy's
        det = 1e-300
    out[0, 0], out[0, 1] = A[1, 1] / det, -A[0, 1] / det
    out[1, 0], out[1, 1] = -A[1, 0] / det, A[0, 0] / det


@_jit
def _cc_crank_point(theta: float, d1: float, branch: float, M1: Array, K: Array, c: Array,
                    alpha: float, a: float, target: Array, D: Array, r: Array, Dj: Array,
                    Djj: Array, w: tuple) -> tuple[float, bool]:
    """:meth:`ClosedChain._evaluate` of order 2 at one 4C crank ``(theta, d1)``: ``D``, ``r``
    (8,), ``D_j`` (2, 8), ``D_jj`` (2, 2, 8) in place (zero where not valid); returns
    ``(|r|^2, valid)``.  ``w`` is :func:`_cc_scratch`."""
    x, d, d_x, d_xx, d_link, S, Kd, F_x, F_xx, X, dd = w
    valid = _cc_open(theta, d1, branch, K, c, alpha, a, x, d)
    _cc_dprime(x, alpha, a, d, d_x, d_xx, d_link, S)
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
    f = _image(M1, d, target, D, r)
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


@_jit
def _cc_scratch() -> tuple:
    """Room for ``x`` (4,), ``d'`` (8,), ``d'_x`` (4, 8), ``d'_xx`` (4, 4, 8), ``d'_link``
    (2, 8), ``S``, ``K d'`` (2, 8), ``F_x`` (2, 4), ``F_xx`` (2, 4, 4), ``X`` (4, 2), a row (8,)."""
    return (np.empty(4), np.empty(8), np.empty((4, 8)), np.empty((4, 4, 8)), np.empty((2, 8)),
            np.empty((4, 4, 3, 4)), np.empty((2, 8)), np.empty((2, 4)), np.empty((2, 4, 4)),
            np.empty((4, 2)), np.empty(8))


@_jit
def _cc_partials(x: Array, K: Array, c: Array, alpha: float, a: float, F: Array, F_x: Array,
                 F_xx: Array, scale: Array, w: tuple) -> None:
    """``d'`` and its partials at open joints ``x`` (4,) into ``w``, and the closure ``F``
    (2,), ``F_x`` (2, 4), ``F_xx`` (2, 4, 4) and :meth:`ClosedChain.closure_scale` (2,)."""
    _, d, d_x, d_xx, d_link, S, Kd, _, _, _, _ = w
    _cc_dprime(x, alpha, a, d, d_x, d_xx, d_link, S)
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


@_jit
def _cc_circuit_point(x: Array, M1: Array, K: Array, c: Array, alpha: float, a: float, target: Array,
                      D: Array, r: Array, D_x: Array, D_xx: Array, F_x: Array, F_xx: Array,
                      w: tuple) -> float:
    """:meth:`ClosedChain.on_circuit` of a 4C at open joints ``x`` (4,): ``D``, ``r`` (8,),
    ``D_x`` (4, 8), ``D_xx`` (4, 4, 8), ``F_x``, ``F_xx`` in place; returns ``|r|^2``."""
    F, scale = np.empty(2), np.empty(2)
    _cc_partials(x, K, c, alpha, a, F, F_x, F_xx, scale, w)
    _, d, d_x, d_xx, _, _, _, _, _, _, _ = w
    f = _image(M1, d, target, D, r)
    for i in range(8):
        for p in range(4):
            D_x[p, i] = M1[i] @ d_x[p]
            for q in range(p + 1):
                D_xx[p, q, i] = D_xx[q, p, i] = M1[i] @ d_xx[p, q]
    return f


@_jit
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


@_jit
def _cc_walk(theta: float, d1: float, branch: float, sign: float, q: Array, M1: Array, K: Array,
             c: Array, alpha: float, a: float, max_angle_step: float, max_steps: int,
             D_out: Array, joints_out: Array) -> tuple[float, float, float]:
    """:func:`solver.inner._refine_circuit` of one 4C point: ``(sign, sqdist, branch)``, with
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


@_jit
def spatial_closed_refine(M1: Array, K: Array, c: Array, alpha: float, a: float, q: Array,
                          joints: Array, sign: Array, branch: Array, max_angle_step: float,
                          max_steps: int) -> tuple[Array, Array, Array, Array, Array]:
    """:func:`solver.inner.refine` of a 4C's rows: ``(joints (N, 2), sign (N,), D (N, 8),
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


@_jit
def spatial_closed_grid(M1: Array, K: Array, c: Array, alpha: float, a: float, grid: Array,
                        branch: Array, q: Array) -> tuple[Array, Array, Array]:
    """:func:`solver.inner._grid_distances` of a 4C: squared distances (G, N) from the crank
    angles of ``grid`` (G, 2) (slides zero) on ``branch`` (G,) to ``q`` (N, 8), inf where the
    chain does not assemble, at the best signs (G, N) and slides (G, N, 1).

    ``D`` is affine in the slide ``d1``, ``D = D0 + d1 b`` with ``b = D(1) - D0``: for a sign
    ``s`` the best slide is ``(s b.q - b.D0) / b.b``, which leaves
    ``|D0 - s q|^2 - (s b.q - b.D0)^2 / b.b``."""
    G, N = grid.shape[0], q.shape[0]
    sq, sign, slides = np.empty((G, N)), np.empty((G, N)), np.empty((G, N, 1))
    qq = np.empty(N)
    for n in range(N):
        qq[n] = q[n] @ q[n]
    x, d = np.empty(4), np.empty(8)
    D0, B = np.empty(8), np.empty(8)
    for gi in range(G):
        phi, valid, rho = _cc_phi(grid[gi, 0], 0.0, branch[gi], K, c, alpha, a, d)
        valid = _cc_slide(grid[gi, 0], 0.0, phi, rho, K, c, alpha, a, x, d) and valid
        _cc_d0(x[0], x[1], x[2], x[3], alpha, a, d)
        for i in range(8):
            D0[i] = M1[i] @ d
        _cc_slide(grid[gi, 0], 1.0, phi, rho, K, c, alpha, a, x, d)
        _cc_d0(x[0], x[1], x[2], x[3], alpha, a, d)
        for i in range(8):
            B[i] = M1[i] @ d - D0[i]
        gram = 1.0 / (B @ B + 1e-300)
        base0 = D0 @ D0
        Bd = B @ D0
        for n in range(N):
            Dq, Bq = D0 @ q[n], B @ q[n]
            best, best_s, best_sol = np.inf, 1.0, 0.0
            for s in (1.0, -1.0):
                rhs = s * Bq - Bd
                sol = gram * rhs
                v = base0 + qq[n] - 2 * s * Dq - rhs * sol
                if s > 0 or v < best:
                    best, best_s, best_sol = v, s, sol
            sign[gi, n], slides[gi, n, 0] = best_s, best_sol
            sq[gi, n] = max(best, 0.0) if valid else np.inf
    return sq, sign, slides


@_jit
def best_circuit(sq: Array, labels: Array, n_labels: int) -> int:
    """:func:`solver.inner._one_circuit`'s choice: of the circuits ``0 .. n_labels - 1`` that
    label some grid rows (``labels`` (G,), -1 for none), the one whose rows' least distances
    (over rows that assemble, columns of ``sq`` (G, N)) sum smallest; the first on a tie, -1
    where no row is labelled."""
    G, N = sq.shape
    mins = np.full((n_labels, N), np.inf)
    present = np.zeros(n_labels, dtype=np.bool_)
    for g in range(G):
        label = labels[g]
        if label < 0:
            continue
        present[label] = True
        if not np.isfinite(sq[g, 0]):
            continue
        for n in range(N):
            if sq[g, n] < mins[label, n]:
                mins[label, n] = sq[g, n]
    best, best_sum = -1, np.inf
    for label in range(n_labels):
        if present[label]:
            total = mins[label].sum()
            if best < 0 or total < best_sum:
                best, best_sum = label, total
    return best
