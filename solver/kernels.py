"""Compiled nested objectives of the RR dyads: ``f``, its gradient and the nearest points in one call.

``rr_objective(params (5,), q (N, 4)) -> (f, grad (5,), joints (N, 2), sign (N,))`` is
:meth:`solver.problem.Problem.fun_grad` of a ``planar_rr`` or ``spherical_rr`` task in the
refined mode, written as scalar loops for numba: the frames ``M = G+(g) H-(h)`` and ``dM``
(:func:`solver.chains.base.frame_matrices`), the exact nearest points of
:mod:`solver.closed_form` (its constants, its candidates, its polishing) and the envelope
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

import os
import time
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from solver.inner import MAX_HALVINGS, NEWTON_MAX_STEPS, NEWTON_RTOL, NEWTON_TOL, Nearest
from solver.jit import COMPILED, jit as _jit
from solver.outer import DONE, EVALUATE, F, ITERATED, ITERATION, LAST, bfgs_begin, bfgs_tell, new_state
from solver.closed_form import (LEADING_FLOOR, P_SAMPLES, POLISH_SHORT_STEP, POLISH_STEPS,
                                SIGMA_OFFSET, _SAMPLE_COS, _SAMPLE_SIN, _SAMPLES_TO_TAN_HALF)

Array = NDArray[np.float64]
Kernel = Callable[[Array, Array], tuple[float, Array, Array, Array]]

ENABLED = True
"""Whether :func:`objective_for` offers the kernels (a switch for benches and tests)."""

LOOP_ENABLED = True
"""Whether :func:`descent_for` offers the compiled outer loop (a switch for benches and
tests: off, the compiled objectives are driven by :func:`solver.outer.bfgs`)."""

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

_GPLUS_INDEX = np.array([[3, 2, 1, 0], [2, 3, 0, 1], [1, 0, 3, 2], [0, 1, 2, 3]])
_GPLUS_SIGN = np.array([[1, -1, 1, 1], [1, 1, -1, 1], [-1, 1, 1, 1], [-1, -1, -1, 1]], dtype=np.float64)
_HMINUS_SIGN = np.array([[1, 1, -1, 1], [-1, 1, 1, 1], [1, -1, 1, 1], [-1, -1, -1, 1]], dtype=np.float64)
_Q = np.ascontiguousarray(_SAMPLES_TO_TAN_HALF)  # (16, 13)
_SIN = np.ascontiguousarray(_SAMPLE_SIN)
_COS = np.ascontiguousarray(_SAMPLE_COS)


# -- frames ---------------------------------------------------------------------------------------
@_jit
def _product_matrix(g: Array, signs: Array, planar: bool) -> Array:
    """``G+(g)`` (``signs = _GPLUS_SIGN``) or ``H-(g)`` (``_HMINUS_SIGN``) of :mod:`solver.algebra`;
    the planar algebra's has its lower-left block zeroed."""
    out = np.empty((4, 4))
    for i in range(4):
        for j in range(4):
            out[i, j] = 0.0 if (planar and i >= 2 and j < 2) else signs[i, j] * g[_GPLUS_INDEX[i, j]]
    return out


@_jit
def _matmul4(a: Array, b: Array) -> Array:
    out = np.zeros((4, 4))
    for i in range(4):
        for k in range(4):
            for j in range(4):
                out[i, j] += a[i, k] * b[k, j]
    return out


@_jit
def _frames(g: Array, dg: Array, h: Array, dh: Array, planar: bool) -> tuple[Array, Array]:
    """``M = G+(g) H-(h)`` and ``dM`` (5, 4, 4) of :func:`solver.chains.base.frame_matrices`."""
    Gp, Hm = _product_matrix(g, _GPLUS_SIGN, planar), _product_matrix(h, _HMINUS_SIGN, planar)
    dM = np.zeros((5, 4, 4))
    for p in range(2):
        dM[p] = _matmul4(_product_matrix(dg[p], _GPLUS_SIGN, planar), Hm)
        dM[2 + p] = _matmul4(Gp, _product_matrix(dh[p], _HMINUS_SIGN, planar))
    return _matmul4(Gp, Hm), dM


@_jit
def _zy_rotation(lam: float, beta: float) -> tuple[Array, Array]:
    """:func:`solver.chains.spherical.zy_rotation`."""
    cl, sl = np.cos(lam / 2), np.sin(lam / 2)
    cb, sb = np.cos(beta / 2), np.sin(beta / 2)
    q = np.array([-sl * sb, cl * sb, sl * cb, cl * cb])
    dq = np.empty((2, 4))
    dq[0, 0], dq[0, 1], dq[0, 2], dq[0, 3] = -cl * sb / 2, -sl * sb / 2, cl * cb / 2, -sl * cb / 2
    dq[1, 0], dq[1, 1], dq[1, 2], dq[1, 3] = -sl * cb / 2, cl * cb / 2, -sl * sb / 2, -cl * sb / 2
    return q, dq


@_jit
def _planar_frames(p: Array) -> tuple[Array, Array, Array]:
    """``M``, ``dM`` and the link factors ``(L1, L2, dL1, dL2)`` of a planar RR dyad
    (:class:`solver.chains.planar.PlanarFamily`)."""
    g = np.array([p[0] / 2, p[1] / 2, 0.0, 1.0])
    h = np.array([p[2] / 2, p[3] / 2, 0.0, 1.0])
    dg = np.zeros((2, 4))
    dg[0, 0], dg[1, 1] = 0.5, 0.5
    M, dM = _frames(g, dg, h, dg, True)
    return M, dM, np.array([p[4] / 2, 1.0, 0.5, 0.0])


@_jit
def _spherical_frames(p: Array) -> tuple[Array, Array, Array]:
    """``M``, ``dM`` and the link factors of a spherical RR dyad
    (:class:`solver.chains.spherical.SphericalFamily`: ``h`` is a conjugate)."""
    g, dg = _zy_rotation(p[0], p[1])
    h, dh = _zy_rotation(p[2], p[3])
    conj = np.array([-1.0, -1.0, -1.0, 1.0])
    h, dh = h * conj, dh * conj
    M, dM = _frames(g, dg, h, dh, False)
    s, c = np.sin(p[4] / 2), np.cos(p[4] / 2)
    return M, dM, np.array([s, c, c / 2, -s / 2])


# -- the reduced planar problem -------------------------------------------------------------------
@_jit
def _reduced(sigma: float, b: Array, qr: Array, h: float, L2: float) -> tuple[float, float, float, float, float]:
    """``f``, ``f'``, ``f''`` and ``c`` of :meth:`solver.closed_form._ReducedPlanar.f` at one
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


@_jit
def _horner(c: Array, k: int, x: float) -> tuple[float, float]:
    """The polynomial ``c[:k + 1]`` (highest power first) and its derivative at ``x``."""
    p, dp = c[0], 0.0
    for j in range(1, k + 1):
        dp = dp * x + p
        p = p * x + c[j]
    return p, dp


@_jit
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


@_jit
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


@_jit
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


@_jit
def _planar_sigma_candidates(b: Array, qr: Array, h: float, L2: float, out: Array) -> int:
    """Candidates for ``sigma`` (:meth:`solver.closed_form._ReducedPlanar.candidates`): the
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
    out[n] = np.arctan2(L2 * qr[2], L2 * qr[3])
    return n + 1


@_jit
def _polish(sigma: float, state: Array, b: Array, qr: Array, h: float, L2: float, steps: int) -> float:
    """:func:`solver.closed_form._polish` of one candidate; ``state`` (5,) is updated in place."""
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


@_jit
def _planar_half_angles(M: Array, link: Array, q: Array) -> tuple[Array, Array]:
    """``(delta, sigma)`` (N,) of :func:`solver.closed_form.planar_rr_nearest`."""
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
            elif i == 0 or state[0] < best_f or np.isnan(state[0]) and not np.isnan(best_f):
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


@_jit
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


@_jit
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


@_jit
def _spherical_half_angles(M: Array, link: Array, q: Array) -> tuple[Array, Array]:
    """``(delta, sigma)`` (N,) of :func:`solver.closed_form.spherical_rr_nearest`."""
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


# -- the objective --------------------------------------------------------------------------------
@_jit
def _objective(M: Array, dM: Array, link: Array, q: Array, delta: Array,
               sigma: Array) -> tuple[float, Array, Array, Array, Array, Array]:
    """``f``, the envelope gradient, joints, signs, ``D`` (N, 4) and squared distances (N,) at
    half angles (N,) (:func:`solver.closed_form._finish`, then
    :meth:`solver.problem.Problem.fun_grad`)."""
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


@_jit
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


@_jit
def planar_rr_objective(params: Array, q: Array) -> tuple[float, Array, Array, Array]:
    """``(f, grad (5,), joints (N, 2), sign (N,))`` of a planar RR dyad at the task ``q`` (N, 4)."""
    f, grad, joints, sign, _, _ = rr_exact(False, params, q)
    return f, grad, joints, sign


@_jit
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


@_jit
def spherical_rr_objective(params: Array, q: Array) -> tuple[float, Array, Array, Array]:
    """``(f, grad (5,), joints (N, 2), sign (N,))`` of a spherical RR dyad at the task ``q`` (N, 4)."""
    f, grad, joints, sign, _, _ = rr_exact(True, params, q)
    return f, grad, joints, sign


# -- the spatial CC dyad: the outer loop's warm refinement -----------------------------------------
_DQ_CONJ = np.array([-1.0, -1.0, -1.0, 1.0, -1.0, -1.0, -1.0, 1.0])
_PHI_SIGN = np.array([-1.0, -1.0, 1.0, 1.0])


@_jit
def _dq_matrix(g: Array, signs: Array) -> Array:
    """``G+(g)`` or ``H-(g)`` (8, 8) of a dual quaternion: ``[[P(g_r), 0], [P(g_d), P(g_r)]]``."""
    out = np.zeros((8, 8))
    r = _product_matrix(g[:4], signs, False)
    d = _product_matrix(g[4:], signs, False)
    for i in range(4):
        for j in range(4):
            out[i, j] = out[4 + i, 4 + j] = r[i, j]
            out[4 + i, j] = d[i, j]
    return out


@_jit
def _matmul(a: Array, b: Array) -> Array:
    n = a.shape[0]
    out = np.zeros((n, n))
    for i in range(n):
        for k in range(n):
            if a[i, k] != 0.0:
                for j in range(n):
                    out[i, j] += a[i, k] * b[k, j]
    return out


@_jit
def _line_frame(p: Array) -> tuple[Array, Array]:
    """``g = R(lam, beta) T(px, py, 0)`` (8,) and ``dg`` (4, 8) of
    :meth:`solver.chains.spatial.SpatialFamily.frame_fixed`."""
    r, dr = _zy_rotation(p[0], p[1])
    R = np.zeros(8)
    R[:4] = r
    T = np.zeros(8)
    T[3], T[4], T[5] = 1.0, p[2] / 2, p[3] / 2
    dg = np.zeros((4, 8))
    dT = np.zeros((2, 8))
    dT[0, 4] = dT[1, 5] = 0.5
    RG = _dq_matrix(R, _GPLUS_SIGN)
    g = RG @ T
    for k in range(2):
        dR = np.zeros(8)
        dR[:4] = dr[k]
        dg[k] = _dq_matrix(dR, _GPLUS_SIGN) @ T
        dg[2 + k] = RG @ dT[k]
    return g, dg


@_jit
def _cc_frames(p: Array) -> tuple[Array, Array]:
    """``M = G+(g) H-(h)`` (8, 8) and ``dM`` (8, 8, 8) by the eight frame parameters
    (:func:`solver.chains.base.frame_matrices`; ``h`` is the conjugate line frame)."""
    g, dg = _line_frame(p[0:4])
    h, dh = _line_frame(p[4:8])
    h, dh = h * _DQ_CONJ, dh * _DQ_CONJ
    Gp, Hm = _dq_matrix(g, _GPLUS_SIGN), _dq_matrix(h, _HMINUS_SIGN)
    dM = np.empty((8, 8, 8))
    for k in range(4):
        dM[k] = _matmul(_dq_matrix(dg[k], _GPLUS_SIGN), Hm)
        dM[4 + k] = _matmul(Gp, _dq_matrix(dh[k], _HMINUS_SIGN))
    return _matmul(Gp, Hm), dM


@_jit
def _cc_dprime(x: Array, alpha: float, a: float, d: Array, d_x: Array, d_xx: Array, d_link: Array,
               S: Array) -> None:
    """:func:`solver.chains.zxz.spatial_dprime` of order 2 at joints ``x`` (4,), written into
    ``d`` (8,), ``d_x`` (4, 8), ``d_xx`` (4, 4, 8) and ``d_link`` (2, 8).

    ``S(i, j, l)`` is the spherical ``d'`` differentiated ``i`` times by theta, ``j`` by phi and
    ``l`` by alpha: ``angle[i + j] * link[l] * PHI_SIGN^j``; the dual part of a derivative is
    ``d1 S(i+1, j, l) + c1 S(i, j+1, l) + a S(i, j, l+1)``.  ``S`` (4, 4, 3, 4) is scratch.
    """
    de, si = (x[0] - x[2]) / 2, (x[0] + x[2]) / 2
    cd, sd, cs, ss = np.cos(de), np.sin(de), np.cos(si), np.sin(si)
    angle = np.empty((4, 4))  # by theta^n: base, turn, -base/4, -turn/4
    angle[0, 0], angle[0, 1], angle[0, 2], angle[0, 3] = cd, sd, ss, cs
    angle[1, 0], angle[1, 1], angle[1, 2], angle[1, 3] = -sd / 2, cd / 2, cs / 2, -ss / 2
    for k in range(4):
        angle[2, k] = -angle[0, k] / 4
        angle[3, k] = -angle[1, k] / 4
    sa, ca = np.sin(alpha / 2), np.cos(alpha / 2)
    link = np.empty((3, 4))
    link[0, 0], link[0, 1], link[0, 2], link[0, 3] = sa, sa, ca, ca
    link[1, 0], link[1, 1], link[1, 2], link[1, 3] = ca / 2, ca / 2, -sa / 2, -sa / 2
    for k in range(4):
        link[2, k] = -link[0, k] / 4
    for i in range(4):
        for j in range(4 - i):
            for l in range(3):
                for k in range(4):
                    S[i, j, l, k] = angle[i + j, k] * link[l, k] * (_PHI_SIGN[k] if j % 2 else 1.0)
    d1, c1 = x[1], x[3]
    d_x[:] = 0.0
    d_xx[:] = 0.0
    d_link[:] = 0.0
    for k in range(4):
        d[k] = S[0, 0, 0, k]
        d[4 + k] = d1 * S[1, 0, 0, k] + c1 * S[0, 1, 0, k] + a * S[0, 0, 1, k]
        # theta (0) and phi (2) raise an index; d1 (1) and c1 (3) pick a dual term
        d_x[0, k], d_x[2, k] = S[1, 0, 0, k], S[0, 1, 0, k]
        d_x[0, 4 + k] = d1 * S[2, 0, 0, k] + c1 * S[1, 1, 0, k] + a * S[1, 0, 1, k]
        d_x[2, 4 + k] = d1 * S[1, 1, 0, k] + c1 * S[0, 2, 0, k] + a * S[0, 1, 1, k]
        d_x[1, 4 + k], d_x[3, 4 + k] = S[1, 0, 0, k], S[0, 1, 0, k]
        d_link[0, k] = S[0, 0, 1, k]
        d_link[0, 4 + k] = d1 * S[1, 0, 1, k] + c1 * S[0, 1, 1, k] + a * S[0, 0, 2, k]
        d_link[1, 4 + k] = S[0, 0, 1, k]
        for p in range(2):
            for q in range(2):
                i, j = 2 - p - q, p + q  # theta^(2-p-q) phi^(p+q) of (theta, phi)[p], [q]
                d_xx[2 * p, 2 * q, k] = S[i, j, 0, k]
                d_xx[2 * p, 2 * q, 4 + k] = d1 * S[i + 1, j, 0, k] + c1 * S[i, j + 1, 0, k] + a * S[i, j, 1, k]
            # an angle then a slide: the slide's term raised by the angle
            for q in range(2):
                i, j = (1 - p) + (1 - q), p + q
                d_xx[2 * p, 2 * q + 1, 4 + k] = d_xx[2 * q + 1, 2 * p, 4 + k] = S[i, j, 0, k]


@_jit
def rotary_dprime_rows(x: Array, L1: float, L2: float, dL1: float,
                       dL2: float) -> tuple[Array, Array, Array, Array]:
    """:func:`solver.chains.zxz.rotary_dprime` of order 2 at joints ``x`` (M, 2), row by row:
    ``d`` (M, 4), ``d_x`` (M, 2, 4), ``d_link`` (M, 1, 4), ``d_xx`` (M, 2, 2, 4).

    ``d = (L1 cos(delta), L1 sin(delta), L2 sin(sigma), L2 cos(sigma))``; by theta each
    half-angle pair turns a quarter and halves, by phi too with delta's pair negated."""
    M = x.shape[0]
    d, d_x = np.empty((M, 4)), np.empty((M, 2, 4))
    d_link, d_xx = np.empty((M, 1, 4)), np.empty((M, 2, 2, 4))
    for m in range(M):
        de, si = (x[m, 0] - x[m, 1]) / 2, (x[m, 0] + x[m, 1]) / 2
        cd, sd, cs, ss = np.cos(de), np.sin(de), np.cos(si), np.sin(si)
        d[m, 0], d[m, 1], d[m, 2], d[m, 3] = L1 * cd, L1 * sd, L2 * ss, L2 * cs
        t0, t1, t2, t3 = -L1 * sd / 2, L1 * cd / 2, L2 * cs / 2, -L2 * ss / 2
        d_x[m, 0, 0], d_x[m, 0, 1], d_x[m, 0, 2], d_x[m, 0, 3] = t0, t1, t2, t3
        d_x[m, 1, 0], d_x[m, 1, 1], d_x[m, 1, 2], d_x[m, 1, 3] = -t0, -t1, t2, t3
        d_link[m, 0, 0], d_link[m, 0, 1], d_link[m, 0, 2], d_link[m, 0, 3] = dL1 * cd, dL1 * sd, dL2 * ss, dL2 * cs
        for k in range(4):
            v = -0.25 * d[m, k]
            d_xx[m, 0, 0, k] = d_xx[m, 1, 1, k] = v
            d_xx[m, 0, 1, k] = d_xx[m, 1, 0, k] = v * _PHI_SIGN[k]
    return d, d_x, d_link, d_xx


@_jit
def spatial_dprime_rows(x: Array, alpha: float, a: float) -> tuple[Array, Array, Array, Array]:
    """:func:`solver.chains.zxz.spatial_dprime` of order 2 at joints ``x`` (M, 4), row by row:
    ``d`` (M, 8), ``d_x`` (M, 4, 8), ``d_link`` (M, 2, 8), ``d_xx`` (M, 4, 4, 8)."""
    M = x.shape[0]
    d, d_x = np.empty((M, 8)), np.empty((M, 4, 8))
    d_link, d_xx = np.empty((M, 2, 8)), np.empty((M, 4, 4, 8))
    S = np.empty((4, 4, 3, 4))
    for m in range(M):
        _cc_dprime(x[m], alpha, a, d[m], d_x[m], d_xx[m], d_link[m], S)
    return d, d_x, d_link, d_xx


@_jit
def _image(M: Array, d: Array, target: Array, D: Array, r: Array) -> float:
    """``D = M d`` and ``r = D - target`` in place; returns ``|r|^2``."""
    f = 0.0
    for i in range(M.shape[0]):
        acc = 0.0
        for j in range(M.shape[1]):
            acc += M[i, j] * d[j]
        D[i] = acc
        r[i] = acc - target[i]
        f += r[i] * r[i]
    return f


@_jit
def _cc_point(M: Array, x: Array, alpha: float, a: float, target: Array, d: Array, d_x: Array,
              d_xx: Array, d_link: Array, D: Array, r: Array, J: Array, S: Array) -> float:
    """``|D - target|^2`` at joints ``x``, with ``d'`` and its derivatives, ``D = M d'``, the
    residual ``r`` and ``J = M d'_x^T`` (4, 8) written in place."""
    _cc_dprime(x, alpha, a, d, d_x, d_xx, d_link, S)
    f = _image(M, d, target, D, r)
    for k in range(4):
        for i in range(8):
            acc = 0.0
            for j in range(8):
                acc += M[i, j] * d_x[k, j]
            J[k, i] = acc
    return f


@_jit
def _cholesky_solve(H: Array, g: Array, shift: float) -> Array | None:
    """``(H - shift I)^-1 g`` by Cholesky, or None where ``H - shift I`` is not positive
    definite (a pivot is not positive)."""
    n = H.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        acc = H[j, j] - shift
        for k in range(j):
            acc -= L[j, k] * L[j, k]
        if not acc > 0.0:
            return None
        L[j, j] = np.sqrt(acc)
        for i in range(j + 1, n):
            acc = H[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = acc / L[j, j]
    y = np.empty(n)
    for i in range(n):
        acc = g[i]
        for k in range(i):
            acc -= L[i, k] * y[k]
        y[i] = acc / L[i, i]
    for i in range(n - 1, -1, -1):
        acc = y[i]
        for k in range(i + 1, n):
            acc -= L[k, i] * y[k]
        y[i] = acc / L[i, i]
    return y


@_jit
def _newton_step(H: Array, g: Array) -> Array:
    """``-(H + mu I)^-1 g`` with :func:`solver.inner.refine`'s ``mu``: 0 where the smallest
    eigenvalue of ``H`` is at least ``t = 1e-10 max|H|``, else ``1e-8 max|H| - lambda_min``.
    ``H - t I`` has a Cholesky factor exactly when ``lambda_min > t``, so the eigenvalues are
    computed only where it has none."""
    scale = np.abs(H).max() + 1e-300
    if _cholesky_solve(H, g, 1e-10 * scale) is not None:
        x = _cholesky_solve(H, g, 0.0)  # H's pivots are above those of H - t I
        if x is not None:
            return -x
    lo = np.linalg.eigvalsh(H)[0]
    Hm = H.copy()
    if lo < 1e-10 * scale:
        for k in range(H.shape[0]):
            Hm[k, k] += 1e-8 * scale - lo
    return -np.linalg.solve(Hm, g)


@_jit
def spatial_cc_warm_objective(params: Array, q: Array, joints: Array, sign: Array,
                              max_steps: int = NEWTON_MAX_STEPS) -> tuple[float, Array, Array, Array, Array, Array]:
    """``(f, grad (10,), joints (N, 4), sign (N,), D (N, 8), sqdist (N,))`` of a CC dyad with
    each location's nearest point refined from the warm ``joints`` (N, 4) at the warm ``sign``
    (N,), which it keeps.

    The refinement is :func:`solver.inner.refine` of an open chain, row by row: damped Newton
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
            new = _newton_step(H, g)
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


@_jit
def spatial_cc_grid_distances(params: Array, grid: Array, q: Array,
                              full: bool = True) -> tuple[Array, Array, Array]:
    """:func:`solver.inner._grid_distances` of a CC dyad: squared distances (G, N) from the
    grid's joints (G, 4) (slides zero) to the task ``q`` (N, 8), at the best signs (G, N) and
    the best slides (G, N, 2); without ``full`` the signs and slides come back empty, (0, N)
    and (0, N, 2): storing them took more than half the time of a global search's grid,
    which needs them at a few cells only.

    ``D`` is affine in the slides: ``D = D0 + d1 b1 + c1 b2`` with ``b1 = M (0, S_theta)`` and
    ``b2 = M (0, S_phi)``, so for a sign ``s`` the best slides solve the normal equations
    ``Gram (d1, c1) = s (b . q) - b . D0`` and leave ``|D0 - s q|^2 - rhs . sol``.

    By transference ``M = [[A, 0], [B, A]]`` with ``A`` orthogonal, so with ``Q = M^T q``,
    ``W = A^T B`` and ``e = W d_r + d_d`` (``D0 = (A d_r, A e)``): ``D0 . q = d' . Q``,
    ``|D0|^2 = |d_r|^2 + |e|^2``, ``b_k . q = S_k . Q_dual``, ``b_k . D0 = S_k . e`` and ``Gram = [[1, cos(alpha)], [cos(alpha), 1]] / 4`` whatever the joints.  It is singular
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


@_jit
def torus_basin_cells(sq: Array, n: int, k: int) -> Array:
    """:func:`solver.inner._basin_cells` of an ``n x n`` grid periodic in both angles: for
    each point (column of ``sq`` (n*n, N)) its ``k`` least cells that are no larger than
    their four neighbours, least first (ties in grid order), padded with the least cell;
    shape (k, N).  Cells are visited in grid order with every point at once, so each step
    reads contiguous rows."""
    N = sq.shape[1]
    out = np.empty((k, N), dtype=np.int64)
    best_v = np.empty((k, N))
    count = np.zeros(N, dtype=np.int64)
    least = np.zeros(N, dtype=np.int64)
    least_v = np.full(N, np.inf)
    for i in range(n):
        up, down = ((i + 1) % n) * n, ((i + n - 1) % n) * n
        for j in range(n):
            c = i * n + j
            right, left = i * n + (j + 1) % n, i * n + (j + n - 1) % n
            for m in range(N):
                v = sq[c, m]
                if v < least_v[m]:
                    least[m], least_v[m] = c, v
                cm = count[m]
                if not (v < np.inf and (cm < k or v < best_v[k - 1, m])):
                    continue
                if v <= sq[up + j, m] and v <= sq[down + j, m] and v <= sq[right, m] and v <= sq[left, m]:
                    pos = cm if cm < k else k - 1
                    while pos > 0 and best_v[pos - 1, m] > v:  # insertion: ties keep grid order
                        best_v[pos, m] = best_v[pos - 1, m]
                        out[pos, m] = out[pos - 1, m]
                        pos -= 1
                    best_v[pos, m] = v
                    out[pos, m] = c
                    count[m] = min(cm + 1, k)
    for m in range(N):
        for pos in range(count[m], k):
            out[pos, m] = least[m]
    return out


@_jit
def gauss_newton_metric(T: Array, D_p: Array) -> Array:
    """The inverse Gauss-Newton Hessian of ``f`` from each nearest point's Jacobians, for
    :meth:`solver.problem.Problem.gauss_newton_inverse`.

    Parameters
    ----------
    T : ndarray, shape (N, n_joints, k)
        ``dD_i/djoints``.
    D_p : ndarray, shape (N, n_params, k)
        ``dD_i/dparams`` at fixed joints.

    Returns
    -------
    ndarray, shape (n_params, n_params)
        ``(2 sum_i J_i^T J_i + eps I)^-1`` with ``J_i = (I - T_i T_i^+) D_p,i^T`` (the part of
        ``dD/dparams`` normal to the manifold, which alone moves the distance) and
        ``eps = 1e-9 trace / n_params``; not finite where it cannot be formed.
    """
    N, p = D_p.shape[0], D_p.shape[1]
    H = np.zeros((p, p))
    for n in range(N):
        Tn = np.ascontiguousarray(T[n].T)  # (k, nj)
        A = np.ascontiguousarray(D_p[n].T)  # (k, p)
        J = A - Tn @ (np.linalg.pinv(Tn) @ A)
        H += J.T @ J
    H *= 2.0
    shift = 1e-9 * np.trace(H) / p
    for i in range(p):
        H[i, i] += shift
    if not np.all(np.isfinite(H)):
        return np.full((p, p), np.nan)
    return np.linalg.inv(H)


# -- the outer loop of the open chains, compiled ----------------------------------------------------
DESCENT_CHAINS = {"planar_rr": 0, "spherical_rr": 1, "spatial_cc": 2}
"""Chain name -> its code in :func:`compiled_descent`: the chains whose whole outer loop
runs compiled (:meth:`solver.problem.Problem.descend`)."""


@_jit
def _loop_objective(chain: int, params: Array, q: Array, warm_joints: Array, warm_sign: Array,
                    best_joints: Array) -> tuple[float, Array, Array, Array, Array, Array]:
    """``(f, grad, joints, sign, D, sqdist)`` of :meth:`solver.problem.Problem.fun_grad` in the
    outer loop: planar_rr's scan from the last and the least evaluation's points (N, 2) each,
    spatial_cc's refinement of the last one's, spherical_rr's exact nearest points."""
    if chain == 0:
        N, k = warm_joints.shape
        both = np.empty((N, 2 * k))
        both[:, :k] = warm_joints
        both[:, k:] = best_joints
        return planar_rr_warm_objective(params, q, both, warm_sign, NEWTON_MAX_STEPS)
    if chain == 2:
        return spatial_cc_warm_objective(params, q, warm_joints, warm_sign, NEWTON_MAX_STEPS)
    return rr_exact(True, params, q)


@_jit
def compiled_descent(chain: int, q: Array, state: Array, x: Array, g: Array, H: Array, d: Array,
                     trial: Array, trace: Array, warm: tuple, best: tuple, runaway_bound: float
                     ) -> tuple[int, tuple, tuple]:
    """Run an open chain's outer loop (:func:`solver.outer.bfgs_begin` and
    :func:`~solver.outer.bfgs_tell`) on its objective, :func:`_loop_objective`, in place.

    Parameters
    ----------
    chain : int
        :data:`DESCENT_CHAINS`' code.
    q : ndarray, shape (N, k)
    state, x, g, H, d, trial
        A descent from :func:`solver.outer.new_state`, advanced in place.
    trace : ndarray, shape (max_iterations + 1,)
        ``trace[i]`` is set to f after iteration ``i``.
    warm, best : tuple of ndarray
        ``(joints, sign, D, sqdist)`` of the last finite evaluation and of the least one,
        as :class:`solver.problem.Problem` keeps them; an infinite ``f`` changes neither.
    runaway_bound : float
        Return after an iteration whose ``max |x_i|`` exceeds it, for the caller's test
        of a runaway design.

    Returns
    -------
    status, warm, best
        The last step's status (:data:`solver.outer.ITERATED` when returning for the
        runaway test), and the points as they are now.
    """
    wj, ws, wD, wsq = warm
    bj, bs, bD, bsq = best
    best_f = bsq.sum()
    status = ITERATED
    while True:
        status = bfgs_begin(state, x, g, H, d, trial)
        while status == EVALUATE:
            f, grad, j, s, D, sq = _loop_objective(chain, trial, q, wj, ws, bj)
            if np.isfinite(f):
                wj, ws, wD, wsq = j, s, D, sq
                objective = sq.sum()
                if objective < best_f:
                    bj, bs, bD, bsq, best_f = j, s, D, sq, objective
            else:
                f, grad = np.inf, np.zeros(x.size)
            status = bfgs_tell(state, x, g, H, d, trial, f, grad)
        if status == DONE:
            break
        trace[int(state[ITERATION])] = state[F]
        if status == LAST or np.abs(x).max() > runaway_bound:
            break
    return status, (wj, ws, wD, wsq), (bj, bs, bD, bsq)


KERNELS: dict[str, Kernel] = {"planar_rr": planar_rr_objective, "spherical_rr": spherical_rr_objective}
"""Chain name -> its nested objective in the refined mode, with exact nearest points: what
every report and ``evaluate`` use (:func:`nearest_for`)."""

LOOP_KERNELS: dict[str, Kernel] = {"spherical_rr": spherical_rr_objective}
"""Chain name -> the objective the outer loop descends, a function of the design alone
(:func:`objective_for`); the chains in :data:`WARM_KERNELS` follow warm points instead."""


def _fun_grad(kernel: Kernel) -> Callable[[Array, Array], tuple[float, Array]]:
    def fun_grad(params: Array, q: Array) -> tuple[float, Array]:
        # Contiguous float64 always: another layout would compile another specialisation.
        f, grad, _, _ = kernel(np.ascontiguousarray(params, dtype=np.float64),
                               np.ascontiguousarray(q, dtype=np.float64))
        return float(f), grad

    return fun_grad


_FUN_GRADS = {name: _fun_grad(kernel) for name, kernel in LOOP_KERNELS.items()}


def nearest_for(chain_name: str) -> Callable[[Array, Array], tuple[Array, Array, Array, Array]] | None:
    """``(params, q) -> (joints (N, 2), sign (N,), D (N, 4), sqdist (N,))``: a chain's exact
    nearest points, compiled (:func:`rr_exact`, the objectives' own), or None as for
    :func:`objective_for`."""
    if chain_name not in KERNELS or not (COMPILED and ENABLED):
        return None
    spherical = chain_name == "spherical_rr"

    def nearest(params: Array, q: Array) -> tuple[Array, Array, Array, Array]:
        return rr_exact(spherical, np.ascontiguousarray(params, dtype=np.float64),
                        np.ascontiguousarray(q, dtype=np.float64))[2:]

    return nearest


WARM_KERNELS = {"planar_rr": planar_rr_warm_objective, "spatial_cc": spatial_cc_warm_objective}
"""Chain name -> its outer loop's objective from warm nearest points, ``(params, q, joints,
sign, max_steps) -> (f, grad, joints, sign, D, sqdist)``: the planar scan with the warm
points as candidates, the CC dyad's refinement of the warm points alone."""

WARM_POINTS = {"planar_rr": 2, "spatial_cc": 1}
"""How many sets of warm points each warm kernel takes: the planar scan both the last
evaluation's and the best one's (a line search's rejected trial must not make it lose the
iterate's basin), the CC refinement the last evaluation's."""

REFINE_KERNELS = {"spatial_cc": spatial_cc_warm_objective}
"""Chain name -> :func:`solver.inner.refine` of its rows, compiled (:func:`refine_for`)."""


def warm_objective_for(chain_name: str) -> Callable[[Array, Array, Nearest, Nearest], tuple[float, Array, Nearest]] | None:
    """``(params, q, warm, best) -> (f, grad, nearest)``: the outer loop's objective of an
    open chain from warm nearest points, those of the last evaluation (``warm``) and of the
    least one so far (``best``), as :data:`WARM_POINTS` says (:data:`WARM_KERNELS`), or None as
    for :func:`objective_for`."""
    kernel = WARM_KERNELS.get(chain_name) if COMPILED and ENABLED else None
    if kernel is None:
        return None
    both = WARM_POINTS[chain_name] == 2

    def objective(params: Array, q: Array, warm: Nearest, best: Nearest) -> tuple[float, Array, Nearest]:
        joints = np.hstack([warm.joints, best.joints]) if both else warm.joints
        return _from_warm(kernel, params, q, joints, warm.sign, NEWTON_MAX_STEPS)

    return objective


def _from_warm(kernel: Callable, params: Array, q: Array, joints: Array, sign: Array,
               max_steps: int) -> tuple[float, Array, Nearest]:
    """One call of a warm kernel: ``(f, grad, nearest points)``."""
    # Contiguous float64 always: another layout would compile another specialisation.
    f, grad, out, out_sign, D, sq = kernel(
        np.ascontiguousarray(params, dtype=np.float64), np.ascontiguousarray(q, dtype=np.float64),
        np.ascontiguousarray(joints, dtype=np.float64), np.ascontiguousarray(sign, dtype=np.float64),
        max_steps)
    return float(f), grad, Nearest(out, out_sign, D, sq)


def refine_for(chain_name: str) -> Callable[[Array, Array, Array, Array, int], Nearest] | None:
    """``(params, q, joints, sign, max_steps) -> Nearest``: :func:`solver.inner.refine` of an
    open chain's rows (N,) at unit angle steps, compiled, or None as for :func:`objective_for`."""
    kernel = REFINE_KERNELS.get(chain_name) if COMPILED and ENABLED else None
    if kernel is None:
        return None

    return lambda params, q, joints, sign, max_steps: _from_warm(kernel, params, q, joints, sign, max_steps)[2]


GRID_KERNELS = {"spatial_cc": spatial_cc_grid_distances}
"""Chain name -> its grid search's distances, compiled (:func:`grid_distances_for`)."""


def grid_distances_for(chain_name: str) -> Callable[[Array, Array, Array], tuple[Array, Array, Array]] | None:
    """``(params, grid, q, full) -> (sq, sign, slides)`` of :func:`solver.inner._grid_distances`
    for an open chain with slides, compiled, or None as for :func:`objective_for`; without
    ``full``, ``sign`` and ``slides`` are None."""
    kernel = GRID_KERNELS.get(chain_name) if COMPILED and ENABLED else None
    if kernel is None:
        return None

    def distances(params: Array, grid: Array, q: Array, full: bool) -> tuple[Array, Array | None, Array | None]:
        sq, sign, slides = kernel(np.ascontiguousarray(params, dtype=np.float64),
                                  np.ascontiguousarray(grid, dtype=np.float64),
                                  np.ascontiguousarray(q, dtype=np.float64), full)
        return (sq, sign, slides) if full else (sq, None, None)

    return distances


def objective_for(chain_name: str) -> Callable[[Array, Array], tuple[float, Array]] | None:
    """``(params, q) -> (f, grad)`` of a chain's refined-mode objective, or None where the
    chain has no kernel, the kernels are not compiled (as plain Python they are slower than
    the numpy reference) or :data:`ENABLED` is off."""
    return _FUN_GRADS.get(chain_name) if COMPILED and ENABLED else None


def descent_for(chain_name: str) -> int | None:
    """A chain's code for :func:`compiled_descent`, or None as for :func:`objective_for`."""
    return DESCENT_CHAINS.get(chain_name) if COMPILED and ENABLED and LOOP_ENABLED else None


def cache_ready() -> bool:
    """Whether numba's on-disk cache holds every kernel, so that :func:`warm_kernels` only
    loads them (a second or two) instead of compiling them (2.5 minutes on one slow core).

    True without numba: there is nothing to compile.
    """
    if not COMPILED:
        return True
    try:
        return all(os.path.exists(k._cache._cache_file._index_path) for k, _ in _warm_up_calls())
    except AttributeError:  # another numba's internals: assume the worst, say it compiles
        return False


_warm = False


def _read_only(a: Array) -> Array:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def _warm_up_calls() -> list[tuple[Callable, tuple]]:
    """Every compiled kernel with tiny arguments of the types the solver passes it.

    The types include numpy's read-only flag, which numba compiles for separately: the
    grids (:func:`solver.inner.joint_grid`) are read-only. A kernel warmed on a writable
    grid was loaded again from the disk cache by every forked horse, which made a
    ``planar_4r`` start in a worker about 1.4x as long as in one process.
    """
    p5, q4 = np.array([0.1, 0.2, 0.3, 0.4, 0.5]), np.array([[0.1, 0.2, 0.3, 0.9]])
    p10, q8 = np.linspace(0.1, 1.0, 10), np.array([[0.1, 0.2, 0.3, 0.9, 0.0, 0.1, 0.2, 0.0]])
    calls: list[tuple[Callable, tuple]] = [(k, (p5, q4)) for k in {*KERNELS.values(), *LOOP_KERNELS.values()}]
    calls += [
        (rr_exact, (False, p5, q4)),
        (rr_exact, (True, p5, q4)),
        (planar_rr_warm_objective, (p5, q4, np.zeros((1, 2)), np.ones(1), 0)),
        (spatial_cc_warm_objective, (p10, q8, np.zeros((1, 4)), np.ones(1), NEWTON_MAX_STEPS)),
        (spatial_cc_grid_distances, (p10, _read_only(np.zeros((2, 4))), q8, False)),
        (spatial_cc_grid_distances, (p10, np.zeros((2, 4)), q8, True)),  # at chosen cells
        (torus_basin_cells, (np.ones((4, 1)), 2, 1)),
        (spatial_dprime_rows, (np.zeros((1, 4)), 0.5, 0.1)),
        (rotary_dprime_rows, (np.zeros((1, 2)), 0.5, 1.0, 0.5, 0.0)),
    ]
    points = (np.zeros((1, 2)), np.ones(1), np.zeros((1, 4)), np.zeros(1))
    calls.append((gauss_newton_metric, (np.ones((1, 2, 4)), np.ones((1, 5, 4)))))
    calls.append((compiled_descent, (DESCENT_CHAINS["planar_rr"], q4, *new_state(p5, 0.0, np.zeros(5), 1),
                                     np.zeros(2), points, points, np.inf)))
    # the Python driver's steps (solver.outer.bfgs), for the closed chains
    calls += [(bfgs_begin, new_state(p5, 0.0, np.zeros(5), 1)),
              (bfgs_tell, (*new_state(p5, 0.0, np.zeros(5), 1), 0.0, np.zeros(5)))]
    from solver import closed_kernels  # it builds on this module's _jit

    eye, one = np.eye(4), np.ones(1)
    branch = _read_only(one)
    calls += [
        (closed_kernels.rotary_closed_refine, (eye, eye, 0.1, 0.5, 1.0, q4, np.zeros((1, 1)), one, one, 1.0, 1)),
        (closed_kernels.rotary_closure_abc, (eye, 0.1, 0.5, 1.0, np.zeros(1))),
        (closed_kernels.rotary_closed_grid, (eye, eye, 0.1, 0.5, 1.0, _read_only(np.zeros((1, 1))), branch, q4)),
        (closed_kernels.rotary_circuit_arcs, (eye, 0.1, 0.5, 1.0)),
        (closed_kernels.best_circuit, (np.ones((2, 1)), np.zeros(2, dtype=np.int64), 1)),
        (closed_kernels.spatial_closed_refine, (np.eye(8), np.stack([np.eye(8)] * 2), np.ones(2), 0.5, 0.1, q8,
                                                np.zeros((1, 2)), one, one, 1.0, 1)),
        (closed_kernels.spatial_closed_grid, (np.eye(8), np.stack([np.eye(8)] * 2), np.ones(2), 0.5, 0.1,
                                              _read_only(np.zeros((1, 2))), branch, q8)),
        (closed_kernels.rotary_closed_gradient, (eye, np.zeros((5, 4, 4)), eye, 0.1, 0.5, 1.0, 0.5, 0.0, eye, eye,
                                                 np.zeros((5, 4, 4)), eye, 0.1, np.zeros((1, 1)), one, q4)),
    ]
    return calls

COMPILING = "compiling the solver's kernels, once per install (up to a few minutes)..."
"""What a program tells its user before a compile (see :func:`warm_kernels`)."""


def warm_kernels(on_compile: Callable[[str], None] | None = None) -> float:
    """Compile every kernel, or load it from numba's cache, on tiny inputs: the seconds taken.

    Workers and the API call this when they start, and the CLI and the embedded mode before
    their first solve, so that no request pays for the compilation; later calls in the
    process return 0 at once. ``on_compile(COMPILING)`` is called first when the cache lacks
    the kernels (:func:`cache_ready`), so that the caller can say why it pauses.
    """
    global _warm
    if _warm:
        return 0.0
    if on_compile is not None and not cache_ready():
        on_compile(COMPILING)
    t0 = time.perf_counter()
    for kernel, args in _warm_up_calls():
        kernel(*args)
    _warm = True
    return time.perf_counter() - t0
