"""Compiled nested objectives of the RR dyads: ``f``, its gradient and the nearest points in one call.

``rr_objective(params (5,), q (N, 4)) -> (f, grad (5,), joints (N, 2), sign (N,))`` is
:meth:`solver.synthesis.task.Problem.fun_grad` of a ``planar_rr`` or ``spherical_rr`` task in the
refined mode, written as scalar loops for numba: the frames ``M = G+(g) H-(h)`` and ``dM``
(:func:`solver.chains.protocol.frame_matrices`), the exact nearest points of
:mod:`solver.chains.rotary.exact` (its constants, its candidates, its polishing) and the envelope
gradient ``2 sum_i r_i . dD_i/dp``.  At ten locations the reference spends about a
millisecond per evaluation in numpy dispatch; these loops spend tens of microseconds.

One difference in method, not in result: the reference takes the candidates for ``sigma``
from the eigenvalues of the degree-12 polynomial's companion matrix (the real part of
every root), which costs more than the rest of the objective together even compiled.  Here
only the real roots are found, by isolating them between the real roots of the
polynomial's derivatives (degree 1, 2, ..., 12 in turn, each root bracketed where its
polynomial is monotone and taken by safeguarded Newton to full precision), once on
``|t| <= 1`` and once on the reversed polynomial for ``|t| > 1``.  Every minimum of
``f(sigma)`` is a sign change of ``f'`` and so of ``P`` (its square's factor), so it is a
real root; a complex root only adds a candidate that is not stationary.

Compilation (:mod:`solver.jit`): every kernel is ``numba.njit(cache=True)``, so a process compiles it once per
install and later processes load it from the cache; :func:`warm_kernels` does either on tiny
inputs and says how long it took.  Without numba, or with ``MOTIONSYNTH_NO_JIT=1``, the same
functions run as plain Python (slower than the numpy reference: :func:`objective_for` then
offers none, and the reference path is used), which is what the tests compare against.
"""

from __future__ import annotations

import numpy as np

from solver.chains.rotary.exact import (
    _SAMPLE_COS,
    _SAMPLE_SIN,
    _SAMPLES_TO_TAN_HALF,
    LEADING_FLOOR,
    P_SAMPLES,
    POLISH_SHORT_STEP,
    POLISH_STEPS,
    SIGMA_OFFSET,
)
from solver.compiled_algebra import GPLUS_SIGN, HMINUS_SIGN, matmul4, product_matrix, zy_rotation_kernel
from solver.jit import jit
from solver.shared import NEWTON_MAX_STEPS, Array

DEGREE = 12
"""Degree of ``P``'s polynomial in ``t = tan((sigma - SIGMA_OFFSET)/2)``."""

ROOT_ITERATIONS = 100
"""Safeguarded Newton steps per bracketed root at most (bisection alone needs about 55)."""

ROOT_TOLERANCE = 1e-13
"""A root of ``P`` in ``t`` is taken as found when Newton moves it less than this (``|t| <= 1``);
the polishing of ``f`` that follows takes ``sigma`` to full precision."""

NEAR_DOUBLE = 1e-9
"""A root of ``P``'s derivative where ``|P|`` is below this fraction of its rounding scale
is a candidate too: a double root, as far as rounding can tell (:func:`_real_roots`)."""

_Q = np.ascontiguousarray(_SAMPLES_TO_TAN_HALF)  # (16, 13)

_SIN = np.ascontiguousarray(_SAMPLE_SIN)

_COS = np.ascontiguousarray(_SAMPLE_COS)

@jit
def _frames(g: Array, dg: Array, h: Array, dh: Array, planar: bool) -> tuple[Array, Array]:
    """``M = G+(g) H-(h)`` and ``dM`` (5, 4, 4) of :func:`solver.chains.protocol.frame_matrices`."""
    Gp, Hm = product_matrix(g, GPLUS_SIGN, planar), product_matrix(h, HMINUS_SIGN, planar)
    dM = np.zeros((5, 4, 4))
    for p in range(2):
        dM[p] = matmul4(product_matrix(dg[p], GPLUS_SIGN, planar), Hm)
        dM[2 + p] = matmul4(Gp, product_matrix(dh[p], HMINUS_SIGN, planar))
    return matmul4(Gp, Hm), dM

@jit
def _planar_frames(p: Array) -> tuple[Array, Array, Array]:
    """``M``, ``dM`` and the link factors ``(L1, L2, dL1, dL2)`` of a planar RR dyad
    (:class:`solver.chains.planar.family.PlanarFamily`)."""
    g = np.array([p[0] / 2, p[1] / 2, 0.0, 1.0])
    h = np.array([p[2] / 2, p[3] / 2, 0.0, 1.0])
    dg = np.zeros((2, 4))
    dg[0, 0], dg[1, 1] = 0.5, 0.5
    M, dM = _frames(g, dg, h, dg, True)
    return M, dM, np.array([p[4] / 2, 1.0, 0.5, 0.0])

@jit
def _spherical_frames(p: Array) -> tuple[Array, Array, Array]:
    """``M``, ``dM`` and the link factors of a spherical RR dyad
    (:class:`solver.chains.spherical.family.SphericalFamily`: ``h`` is a conjugate)."""
    g, dg = zy_rotation_kernel(p[0], p[1])
    h, dh = zy_rotation_kernel(p[2], p[3])
    conj = np.array([-1.0, -1.0, -1.0, 1.0])
    h, dh = h * conj, dh * conj
    M, dM = _frames(g, dg, h, dh, False)
    s, c = np.sin(p[4] / 2), np.cos(p[4] / 2)
    return M, dM, np.array([s, c, c / 2, -s / 2])

@jit
def _reduced(sigma: float, b: Array, qr: Array, h: float, L2: float) -> tuple[float, float, float, float, float]:
    """``f``, ``f'``, ``f''`` and ``c`` of :meth:`solver.chains.rotary.exact._ReducedPlanar.f` at one
    ``sigma``; ``b = L2 B'`` (4,) row-major, ``qr = (q12', q34')``."""
    s, co = np.sin(sigma), np.cos(sigma)
    c1 = b[0] * s + b[1] * co - qr[0]
    c2 = b[2] * s + b[3] * co - qr[1]
    dc1, dc2 = b[0] * co - b[1] * s, b[2] * co - b[3] * s
    rho = np.sqrt(c1 * c1 + c2 * c2)
    safe = max(rho, 1e-300)
    gap = h - rho
    drho = (c1 * dc1 + c2 * dc2) / safe
    ddrho = (dc1 * dc1 + dc2 * dc2 - c1 * (c1 + qr[0]) - c2 * (c2 + qr[1]) - drho * drho) / safe
    r3, r4 = L2 * s - qr[2], L2 * co - qr[3]
    f = gap * gap + r3 * r3 + r4 * r4
    df = -2 * gap * drho - 2 * L2 * (co * qr[2] - s * qr[3])
    ddf = 2 * drho * drho - 2 * gap * ddrho + 2 * L2 * (s * qr[2] + co * qr[3])
    return f, df, ddf, c1, c2

@jit
def _horner(c: Array, k: int, x: float) -> tuple[float, float]:
    """The polynomial ``c[:k + 1]`` (highest power first) and its derivative at ``x``."""
    p, dp = c[0], 0.0
    for j in range(1, k + 1):
        dp = dp * x + p
        p = p * x + c[j]
    return p, dp

@jit
def _taylor_guess(table: Array, k: int, end: float, p: float, side: float) -> float:
    """Where the quadratic Taylor model of the degree-``k`` polynomial at ``end`` (its value
    ``p``) first vanishes going ``side`` (+1 or -1); NaN where it does not.  Bracket ends
    are roots of the derivative, where a Newton step from the end is undefined."""
    dp = _horner(table[k - 1], k - 1, end)[0] * side
    a = 0.5 * _horner(table[k - 2], k - 2, end)[0]
    if a == 0.0:
        return end - side * p / dp if dp != 0.0 else np.nan
    disc = dp * dp - 4 * a * p
    if disc < 0.0:
        return np.nan
    root = np.sqrt(disc)
    q = -0.5 * (dp + (root if dp >= 0 else -root))  # the stable pair of roots: q / a, p / q
    d1 = q / a
    d2 = p / q if q != 0.0 else np.nan
    d = min(d1 if d1 > 0 else np.inf, d2 if d2 > 0 else np.inf)
    return end + side * d if d < np.inf else np.nan

@jit
def _monotone_root(table: Array, k: int, lo: float, hi: float, p_lo: float, p_hi: float) -> float:
    """The root of the degree-``k`` polynomial ``table[k]`` in ``[lo, hi]``, where it is
    monotone and changes sign from ``p_lo`` to ``p_hi``: Newton steps from the Taylor guess
    at the nearer end (:func:`_taylor_guess`), bisection where one would leave the bracket."""
    c = table[k]
    near_lo = abs(p_lo) < abs(p_hi)
    x = _taylor_guess(table, k, lo if near_lo else hi, p_lo if near_lo else p_hi,
                      1.0 if near_lo else -1.0)
    if not lo < x < hi:
        x = lo - p_lo * (hi - lo) / (p_hi - p_lo)
        if not lo < x < hi:
            x = 0.5 * (lo + hi)
    for _ in range(ROOT_ITERATIONS):
        p, dp = _horner(c, k, x)
        if p == 0.0:
            return x
        if (p > 0.0) == (p_lo > 0.0):
            lo = x
        else:
            hi = x
        if dp != 0.0:
            step = -p / dp
            if abs(step) <= ROOT_TOLERANCE:  # converged (before the bracket test: at
                return x + step  # the root, x + step may round onto an end)
            if lo < x + step < hi:
                x = x + step
                continue
        x = 0.5 * (lo + hi)
        if hi - lo <= ROOT_TOLERANCE:
            return x
    return x

@jit
def _real_roots(c: Array, out: Array, start: int) -> int:
    """The real roots in ``[-1, 1]`` of the degree-12 polynomial ``c`` (13,), and its
    numerically double ones, written to ``out[start:]``; returns how many.

    The roots of the ``(12 - k)``-th derivative (degree ``k``) split ``[-1, 1]`` into
    intervals where the ``(11 - k)``-th is monotone, each holding at most one of its roots.
    Two roots closer than ``c``'s rounding resolves (a narrow basin at a large task scale)
    show no sign change; the root of the derivative between them is kept instead where
    ``|c|`` there is below :data:`NEAR_DOUBLE` of its rounding scale ``sum |c_i| |t|^i``
    (the companion matrix's eigenvalues give such a pair as two close roots).
    """
    table = np.zeros((DEGREE + 1, DEGREE + 1))  # row k: the derivative of degree k
    table[DEGREE] = c
    for k in range(DEGREE, 0, -1):
        for j in range(k):
            table[k - 1, j] = table[k, j] * (k - j)
    prev = np.empty(DEGREE)
    cur = np.empty(DEGREE)
    double = np.empty(DEGREE)
    n_double = 0
    m = 0
    if table[1, 0] != 0.0:
        r = -table[1, 1] / table[1, 0]
        if -1.0 <= r <= 1.0:
            prev[0] = r
            m = 1
    for k in range(2, DEGREE + 1):
        n = 0
        lo = -1.0
        p_lo = _horner(table[k], k, lo)[0]
        if p_lo == 0.0:
            cur[n] = lo
            n += 1
        for i in range(m + 1):
            hi = prev[i] if i < m else 1.0
            p_hi = _horner(table[k], k, hi)[0]
            if p_hi == 0.0:
                if n == 0 or cur[n - 1] != hi:
                    cur[n] = hi
                    n += 1
            elif p_lo != 0.0 and (p_lo > 0.0) != (p_hi > 0.0):
                cur[n] = _monotone_root(table, k, lo, hi, p_lo, p_hi)
                n += 1
            if k == DEGREE and i < m and p_hi != 0.0:
                size = 0.0
                for j in range(DEGREE + 1):
                    size = size * abs(hi) + abs(c[j])
                if abs(p_hi) <= NEAR_DOUBLE * size:
                    double[n_double] = hi
                    n_double += 1
            lo, p_lo = hi, p_hi
        prev, cur, m = cur, prev, n
    for i in range(m):
        out[start + i] = prev[i]
    for i in range(n_double):
        out[start + m + i] = double[i]
    return m + n_double

@jit
def _sigma_roots(coef: Array, out: Array) -> int:
    """The real roots of ``P`` from its coefficients ``coef`` (DEGREE + 1,) in ``t = tan(psi / 2)``,
    written to ``out`` as angles ``sigma = SIGMA_OFFSET + psi``; returns how many.

    ``P`` is solved on ``|t| <= 1`` and, reversed, on ``|u| <= 1`` with ``u = 1/t``, so every
    root lies in a bounded interval; a vanishing leading coefficient is floored at
    ``LEADING_FLOOR`` of the largest (a root at infinity is a root ``u = 0`` of the reversed
    half).  ``coef`` is changed in place.
    """
    scale = 1e-300
    for i in range(DEGREE + 1):
        scale = max(scale, abs(coef[i]))
    if not abs(coef[0]) > LEADING_FLOOR * scale:
        coef[0] = LEADING_FLOOR * scale
    halves = np.empty((2, DEGREE + 1))  # t on |t| <= 1, then u = 1/t on |u| <= 1
    for i in range(DEGREE + 1):
        halves[0, i], halves[1, DEGREE - i] = coef[i], coef[i]
    n = 0
    for half in range(2):
        m = _real_roots(halves[half], out, n)
        for i in range(n, n + m):
            out[i] = SIGMA_OFFSET + (2 * np.arctan(out[i]) if half == 0 else np.pi - 2 * np.arctan(out[i]))
        n += m
    return n


@jit
def _planar_sigma_candidates(b: Array, qr: Array, h: float, L2: float, out: Array) -> int:
    """Candidates for ``sigma`` (:meth:`solver.chains.rotary.exact._ReducedPlanar.candidates`): the
    real roots of ``P`` and the rotation term's minimum, written to ``out``; returns how many."""
    coef = np.zeros(DEGREE + 1)
    for j in range(P_SAMPLES):
        s, co = _SIN[j], _COS[j]
        c1 = b[0] * s + b[1] * co - qr[0]
        c2 = b[2] * s + b[3] * co - qr[1]
        X = 2 * (c1 * (b[0] * co - b[1] * s) + c2 * (b[2] * co - b[3] * s))
        dr = -2 * L2 * (co * qr[2] - s * qr[3])
        P = (c1 * c1 + c2 * c2) * (X + dr) ** 2 - h * h * X * X
        for i in range(DEGREE + 1):
            coef[i] += P * _Q[j, i]
    n = _sigma_roots(coef, out)
    out[n] = np.arctan2(L2 * qr[2], L2 * qr[3])
    return n + 1

@jit
def _polish(sigma: float, state: Array, b: Array, qr: Array, h: float, L2: float, steps: int) -> float:
    """:func:`solver.chains.rotary.exact._polish` of one candidate; ``state`` (5,) is updated in place."""
    for _ in range(steps):
        f, df, ddf = state[0], state[1], state[2]
        step = -df / ddf if ddf > 0 else 0.0
        step = min(max(step, -0.1), 0.1)
        t = _reduced(sigma + step, b, qr, h, L2)
        short = abs(step) < POLISH_SHORT_STEP
        if t[0] < f or (short and abs(t[1]) < abs(df)):
            sigma = sigma + step
            for i in range(5):
                state[i] = t[i]
    return sigma

@jit
def _planar_half_angles(M: Array, link: Array, q: Array) -> tuple[Array, Array]:
    """``(delta, sigma)`` (N,) of :func:`solver.chains.rotary.exact.planar_rr_nearest`."""
    N = q.shape[0]
    L1, L2 = link[0], link[1]
    h = abs(L1)
    flip = -np.sign(L1)
    b = np.empty(4)  # L2 A^T B, row-major
    for i in range(2):
        for j in range(2):
            b[2 * i + j] = L2 * (M[0, i] * M[0, 2 + j] + M[1, i] * M[1, 2 + j])
    delta, sigma = np.empty(N), np.empty(N)
    cand = np.empty(4 * DEGREE + 1)  # per half: roots and double roots, then the rotation's
    qr = np.empty(4)
    state = np.empty(5)
    best_state = np.empty(5)
    for n in range(N):
        for j in range(2):
            qr[j] = q[n, 0] * M[0, j] + q[n, 1] * M[1, j]  # q12 A
            qr[2 + j] = q[n, 2] * M[2, 2 + j] + q[n, 3] * M[3, 2 + j]  # q34 C
        k = _planar_sigma_candidates(b, qr, h, L2, cand)
        best, best_f = 0.0, np.inf
        # Pass k takes the best candidate one more step (candidates in one basin tie in f
        # to rounding; f' tells them apart).  One call site of _polish: numba inlines each.
        for i in range(k + 1):
            if i < k:
                x = cand[i]
                t = _reduced(x, b, qr, h, L2)
                for j in range(5):
                    state[j] = t[j]
            else:
                x = best
                state[:] = best_state
            x = _polish(x, state, b, qr, h, L2, POLISH_STEPS if i < k else 1)
            if i == k:
                sigma[n] = x
                delta[n] = np.arctan2(flip * state[4], flip * state[3])
            elif i == 0 or state[0] < best_f or (np.isnan(state[0]) and not np.isnan(best_f)):
                best, best_f = x, state[0]  # np.argmin's choice: the first least, or first NaN
                best_state[:] = state
    return delta, sigma

SCAN_SAMPLES = 32
"""Samples of ``f(sigma)`` per location in the outer loop's scan (:func:`_planar_scan_half_angles`)."""

SCAN_STEPS = 40
"""Safeguarded Newton steps per scanned minimum at most (quadratic convergence takes ~6)."""

_SCAN = SIGMA_OFFSET + 2 * np.pi * np.arange(SCAN_SAMPLES) / SCAN_SAMPLES
_SCAN_SIN, _SCAN_COS = np.sin(_SCAN), np.cos(_SCAN)

_SCAN_STEP = np.pi / SCAN_SAMPLES  # half a sample spacing: a Newton step never leaves its basin's cell

@jit
def _scan_minimum(sigma: float, state: Array, b: Array, qr: Array, h: float, L2: float) -> float:
    """The local minimum of ``f(sigma)`` downhill of a sample: Newton steps where ``f'' > 0``,
    steepest steps elsewhere, each at most half a sample spacing and halved until ``f``
    falls; ``state`` (5,) holds ``_reduced`` there and is updated in place."""
    for _ in range(SCAN_STEPS):
        f, df, ddf = state[0], state[1], state[2]
        step = -df / ddf if ddf > 0 else -_SCAN_STEP * np.sign(df)
        step = min(max(step, -_SCAN_STEP), _SCAN_STEP)
        if abs(step) < 1e-15:
            break
        for _ in range(30):
            t = _reduced(sigma + step, b, qr, h, L2)
            if t[0] < f or (abs(step) < POLISH_SHORT_STEP and abs(t[1]) < abs(df)):
                break
            step *= 0.5
        else:
            break
        sigma = sigma + step
        for i in range(5):
            state[i] = t[i]
        if abs(step) < 1e-13:
            break
    return sigma

@jit
def _planar_scan_half_angles(M: Array, link: Array, q: Array, warm: Array) -> tuple[Array, Array]:
    """``(delta, sigma)`` (N,) of the outer loop: :func:`_planar_half_angles` with the
    degree-12 root isolation replaced by a scan of ``f`` at :data:`SCAN_SAMPLES` angles,
    every sampled local minimum taken downhill to convergence (:func:`_scan_minimum`).

    About eleven times cheaper (8 against 92 microseconds at ten locations), and the same
    point wherever no basin of ``f(sigma)`` is narrower than about two samples: it missed the
    nearest point at 58 of 30000 random locations (scales 1e-3 to 1e3, designs of
    ``sample_dyad``), and it can never find a nearer point than the exact search.  So the outer
    loop uses it, and every reported objective the exact search (:func:`planar_rr_objective`),
    whose challenge at the end of each descent resumes it where the scan missed a basin.

    ``warm`` (N, 2 k) holds ``k`` joints of each location at earlier designs (NaN: none), each
    taken downhill too from the ``sigma`` it stands for (``(theta + phi)/2`` or that plus pi,
    as wrapping the joints shifts it by pi: the nearer of the two), so the loop keeps
    following a basin that the samples no longer resolve.  Without that a basin narrower than two samples comes and goes
    as the design moves, ``f`` jumps, and line searches fail: 6 of 16 pool descents of the
    paper's planar_4r task stopped unconverged.
    """
    N = q.shape[0]
    L1, L2 = link[0], link[1]
    h = abs(L1)
    flip = -np.sign(L1)
    b = np.empty(4)
    for i in range(2):
        for j in range(2):
            b[2 * i + j] = L2 * (M[0, i] * M[0, 2 + j] + M[1, i] * M[1, 2 + j])
    delta, sigma = np.empty(N), np.empty(N)
    qr = np.empty(4)
    fs = np.empty(SCAN_SAMPLES)
    state = np.empty(5)
    for n in range(N):
        for j in range(2):
            qr[j] = q[n, 0] * M[0, j] + q[n, 1] * M[1, j]
            qr[2 + j] = q[n, 2] * M[2, 2 + j] + q[n, 3] * M[3, 2 + j]
        for j in range(SCAN_SAMPLES):
            s, co = _SCAN_SIN[j], _SCAN_COS[j]
            c1 = b[0] * s + b[1] * co - qr[0]
            c2 = b[2] * s + b[3] * co - qr[1]
            gap = h - np.sqrt(c1 * c1 + c2 * c2)
            r3, r4 = L2 * s - qr[2], L2 * co - qr[3]
            fs[j] = gap * gap + r3 * r3 + r4 * r4
        best_f, best, best_c1, best_c2 = np.inf, np.nan, 0.0, 0.0
        for j in range(SCAN_SAMPLES + warm.shape[1] // 2):
            if j < SCAN_SAMPLES:
                if not (fs[j] <= fs[j - 1] and fs[j] <= fs[(j + 1) % SCAN_SAMPLES]):
                    continue
                x0 = _SCAN[j]
            else:
                c = 2 * (j - SCAN_SAMPLES)
                if c > 0 and warm[n, c] == warm[n, c - 2] and warm[n, c + 1] == warm[n, c - 1]:
                    continue  # the same warm point twice
                x0 = 0.5 * (warm[n, c] + warm[n, c + 1])
                if not np.isfinite(x0):
                    continue
                # sigma is (theta + phi)/2 or that plus pi; the point's own is the nearer one
                if _reduced(x0 + np.pi, b, qr, h, L2)[0] < _reduced(x0, b, qr, h, L2)[0]:
                    x0 += np.pi
            t = _reduced(x0, b, qr, h, L2)
            for i in range(5):
                state[i] = t[i]
            x = _scan_minimum(x0, state, b, qr, h, L2)
            if state[0] < best_f:
                best_f, best, best_c1, best_c2 = state[0], x, state[3], state[4]
        sigma[n] = best
        delta[n] = np.arctan2(flip * best_c2, flip * best_c1)
    return delta, sigma

@jit
def _spherical_half_angles(M: Array, link: Array, q: Array) -> tuple[Array, Array]:
    """``(delta, sigma)`` (N,) of :func:`solver.chains.rotary.exact.spherical_rr_nearest`."""
    N = q.shape[0]
    L1, L2 = link[0], link[1]
    delta, sigma = np.empty(N), np.empty(N)
    for n in range(N):
        p = np.zeros(4)  # M^T q
        for j in range(4):
            for i in range(4):
                p[j] += q[n, i] * M[i, j]
        delta[n] = np.arctan2(L1 * p[1], L1 * p[0])
        sigma[n] = np.arctan2(L2 * p[2], L2 * p[3])
    return delta, sigma

@jit
def _objective(M: Array, dM: Array, link: Array, q: Array, delta: Array,
               sigma: Array) -> tuple[float, Array, Array, Array, Array, Array]:
    """``f``, the envelope gradient, joints, signs, ``D`` (N, 4) and squared distances (N,) at
    half angles (N,) (:func:`solver.chains.rotary.exact._finish`, then
    :meth:`solver.synthesis.task.Problem.fun_grad`)."""
    N = q.shape[0]
    joints = np.empty((N, 2))
    sign = np.empty(N)
    out_D, sq = np.empty((N, 4)), np.zeros(N)
    grad = np.zeros(5)
    f = 0.0
    two_pi = 2 * np.pi
    d, dl, D, r = np.empty(4), np.empty(4), np.empty(4), np.empty(4)
    for n in range(N):
        th = (sigma[n] + delta[n]) % two_pi
        ph = (sigma[n] - delta[n]) % two_pi
        joints[n, 0], joints[n, 1] = th, ph
        de, si = (th - ph) / 2, (th + ph) / 2
        cd, sd, cs, ss = np.cos(de), np.sin(de), np.cos(si), np.sin(si)
        d[0], d[1], d[2], d[3] = link[0] * cd, link[0] * sd, link[1] * ss, link[1] * cs
        dl[0], dl[1], dl[2], dl[3] = link[2] * cd, link[2] * sd, link[3] * ss, link[3] * cs
        dot = 0.0
        for i in range(4):
            D[i] = M[i, 0] * d[0] + M[i, 1] * d[1] + M[i, 2] * d[2] + M[i, 3] * d[3]
            dot += D[i] * q[n, i]
        s = 1.0 if dot >= 0 else -1.0
        sign[n] = s
        for i in range(4):
            r[i] = D[i] - s * q[n, i]
            sq[n] += r[i] * r[i]
            out_D[n, i] = D[i]
        f += sq[n]
        for p in range(4):
            acc = 0.0
            for i in range(4):
                acc += r[i] * (dM[p, i, 0] * d[0] + dM[p, i, 1] * d[1] + dM[p, i, 2] * d[2] + dM[p, i, 3] * d[3])
            grad[p] += 2 * acc
        acc = 0.0
        for i in range(4):
            acc += r[i] * (M[i, 0] * dl[0] + M[i, 1] * dl[1] + M[i, 2] * dl[2] + M[i, 3] * dl[3])
        grad[4] += 2 * acc
    return f, grad, joints, sign, out_D, sq

@jit
def rr_exact(spherical: bool, params: Array, q: Array) -> tuple[float, Array, Array, Array, Array, Array]:
    """``(f, grad (5,), joints (N, 2), sign (N,), D (N, 4), sqdist (N,))`` of an RR dyad,
    planar or (``spherical``) spherical, at the task ``q`` (N, 4), from the exact nearest
    points."""
    if spherical:
        M, dM, link = _spherical_frames(params)
        delta, sigma = _spherical_half_angles(M, link, q)
    else:
        M, dM, link = _planar_frames(params)
        delta, sigma = _planar_half_angles(M, link, q)
    return _objective(M, dM, link, q, delta, sigma)

@jit
def planar_rr_warm_objective(params: Array, q: Array, joints: Array, sign: Array,
                             max_steps: int = 0) -> tuple[float, Array, Array, Array, Array, Array]:
    """``(f, grad (5,), joints (N, 2), sign (N,), D (N, 4), sqdist (N,))`` of the outer loop:
    :func:`planar_rr_objective` with the scan of :func:`_planar_scan_half_angles`, which also
    takes each location's warm joints downhill, ``joints`` (N, 2 k) holding ``k`` of them
    (``sign`` and ``max_steps`` are the warm interface's, unused: the sign follows the
    point)."""
    M, dM, link = _planar_frames(params)
    delta, sigma = _planar_scan_half_angles(M, link, q, joints)
    return _objective(M, dM, link, q, delta, sigma)


@jit
def planar_rr_exact(params: Array, q: Array) -> tuple[float, Array, Array, Array, Array, Array]:
    """:func:`rr_exact` of a planar RR dyad: ``(f, grad (5,), joints (N, 2), sign (N,), D (N, 4),
    sqdist (N,))`` at the task ``q`` (N, 4)."""
    return rr_exact(False, params, q)


@jit
def spherical_rr_exact(params: Array, q: Array) -> tuple[float, Array, Array, Array, Array, Array]:
    """:func:`rr_exact` of a spherical RR dyad."""
    return rr_exact(True, params, q)


@jit
def planar_rr_loop_objective(params: Array, q: Array, warm_joints: Array, warm_sign: Array,
                             best_joints: Array) -> tuple[float, Array, Array, Array, Array, Array]:
    """The planar RR dyad's loop objective (:mod:`solver.descent.compiled`): the scan from the
    last and the least evaluation's points (N, 2) each."""
    N, k = warm_joints.shape
    both = np.empty((N, 2 * k))
    both[:, :k] = warm_joints
    both[:, k:] = best_joints
    return planar_rr_warm_objective(params, q, both, warm_sign, NEWTON_MAX_STEPS)


@jit
def spherical_rr_loop_objective(params: Array, q: Array, warm_joints: Array, warm_sign: Array,
                                best_joints: Array) -> tuple[float, Array, Array, Array, Array, Array]:
    """The spherical RR dyad's loop objective: its exact nearest points (no warm start)."""
    return rr_exact(True, params, q)


_P5, _Q4 = np.array([0.1, 0.2, 0.3, 0.4, 0.5]), np.array([[0.1, 0.2, 0.3, 0.9]])

WARM_UP = (
    (rr_exact, (False, _P5, _Q4)),
    (rr_exact, (True, _P5, _Q4)),
    (planar_rr_exact, (_P5, _Q4)),
    (spherical_rr_exact, (_P5, _Q4)),
    (planar_rr_warm_objective, (_P5, _Q4, np.zeros((1, 2)), np.ones(1), 0)),
)
"""This module's kernels with tiny arguments (:mod:`solver.warmup`); the chains add their
compiled descents."""
