"""Exact nearest points of the open rotary dyads, without a joint grid.

Every dyad's manifold is ``D = M d'`` with ``M = G+(g) H-(h)`` and, with
``delta = (theta - phi)/2`` and ``sigma = (theta + phi)/2`` (:mod:`solver.chains.rotary.dprime`),

    d' = (L1 n(delta), L2 e(sigma)),   n(t) = (cos t, sin t),   e(t) = (sin t, cos t).

``(L1, L2)`` is ``d'`` at zero joints; :func:`_link_factors` reads it from the family's own
``dprime``.  Throughout, only the sign ``s = +1`` is searched: ``(delta, sigma) -> (delta + pi,
sigma + pi)`` maps ``d'`` to ``-d'``, so the ``s = -1`` problem is the ``s = +1`` one with both
half angles turned half round.  The joints ``theta = sigma + delta``, ``phi = sigma - delta``
are then wrapped to ``[0, 2 pi)``, which may flip ``D`` once more, and the sign reported is
the one that goes with the wrapped joints, ``sign(<D, q>)``.

spherical_rr
    ``M`` is orthogonal (``g``, ``h`` are unit quaternions), so with ``p = M^T q``
    ``|M d' - q|^2 = |d'|^2 + |q|^2 - 2 <d', p>`` and ``|d'| = 1``.  The inner product
    ``L1 (p1 cos(delta) + p2 sin(delta)) + L2 (p3 sin(sigma) + p4 cos(sigma))`` separates:
    ``delta = atan2(L1 p2, L1 p1)`` and ``sigma = atan2(L2 p3, L2 p4)`` maximise it.

planar_rr
    ``M = [[A, B], [0, C]]`` with ``A``, ``C`` plane rotations (the identity for this
    family's frames), so

        |D - q|^2 = |L1 n(delta) + c(sigma)|^2 + |L2 e(sigma) - q34'|^2,
        c(sigma) = L2 B' e(sigma) - q12',  B' = A^T B,  q12' = A^T q12,  q34' = C^T q34.

    For fixed ``sigma`` the nearest point of the circle ``L1 n(delta)`` to ``-c`` is
    ``n = -sign(L1) c/|c|``, which leaves the 1D function

        f(sigma) = (h - rho)^2 + r(sigma),   h = |L1|,  rho = |c(sigma)|,  r = |L2 e - q34'|^2.

    Its minima are not searched on a grid: at large task scales the translation term is
    ``~scale^2`` and small only near the (up to four) ``sigma`` where the ellipse
    ``L2 B' e(sigma)`` crosses the circle of radius ``h`` about ``q12'``, so the basins
    are narrower than any affordable grid cell, two of them can share a cell, and which is
    the global minimum then depends on the small rotation term.
    Instead every stationary point is found: ``f' = X (1 - h/rho) + r'`` with
    ``X = (rho^2)'``, and ``f' = 0`` squared is

        P(sigma) = rho^2 (X + r')^2 - h^2 X^2 = 0,

    a trigonometric polynomial of degree 6 (``rho^2`` and ``X`` have degree 2, ``r'``
    degree 1).  Its 13 Fourier coefficients come exactly from 16 samples by a DFT; with
    ``t = tan((sigma - sigma0)/2)`` it is ``(1 + t^2)^-6`` times a real polynomial of
    degree 12, whose roots are the eigenvalues of its companion matrix, and
    ``sigma0 + 2 atan(Re t)`` of every root is a candidate (squaring adds the stationary
    points of the far circle point, and complex roots add non-stationary ones: harmless,
    every candidate is a real point of the manifold and only the best is kept).
    ``rho = 0`` is an upward cusp of ``f`` (never a minimum when ``h > 0``) and a double
    root of ``P``.  Each candidate gets a safeguarded Newton step on ``f``, and the best
    one more, to full precision.  The polynomial's leading coefficient is ``P(sigma0 + pi)``; a vanishing
    one (a root exactly there) is lifted to a tiny fraction of the row's coefficients,
    which only adds a root near infinity.

spatial_cc (no closed form; see :func:`nearest_closed_form`)
    By transference ``M = [[R, 0], [Dm, R]]`` with ``R`` orthogonal and ``W = R^T Dm``
    skew-symmetric (``g_r . g_d = 0`` for unit dual quaternions), and
    ``d' = (d_r, d1 S_theta + c1 S_phi + a S_alpha)`` with ``d_r`` the spherical ``d'``.
    The real part separates exactly as for spherical_rr.  The slides enter linearly:
    ``S_theta, S_phi`` span ``t1 = (-sin(delta), cos(delta), 0, 0)`` and
    ``t2 = (0, 0, cos(sigma), -sin(sigma))``, so they remove the dual residual's components
    along ``t1``, ``t2`` exactly.  What remains, with ``p_d = R^T q_d`` and
    ``kappa = n(delta)^T W12 e(sigma)`` (``W``'s diagonal 2 x 2 blocks vanish for this
    family's frames, so ``n^T W d_r = L2 kappa`` and ``e^T W d_r = -L1 kappa``), is

        |d_r - p_r|^2 + (a L1' + L2 kappa - n . p_d12)^2 + (a L2' - L1 kappa - e . p_d34)^2,

    ``(L1', L2') = dL/dalpha``.  The bilinear ``kappa`` couples ``delta`` and ``sigma``
    wherever ``W12 != 0`` (it is 0 only for special designs, e.g. when neither frame has a
    dual part), and for fixed ``sigma`` the function of ``delta`` is a trigonometric
    polynomial of degree 2, whose minimum is a quartic's root, not an ``atan2``.  So the CC
    dyad reduces only to the 2D angle search that :mod:`solver.nearest` already does (slides
    solved linearly), or to a 1D search in ``sigma`` with a quartic in ``delta`` at every
    ``sigma``, searched on a grid with the narrow basins of the planar case; that is not
    exact, so it is not implemented (``tests/solver/test_closed_form.py`` checks the
    coupling on a random design).
"""

from __future__ import annotations

import numpy as np

from solver.chains.protocol import Manifold, OpenChain
from solver.shared import Array, Nearest

P_SAMPLES = 16
"""Samples of the degree-6 polynomial ``P``: more than 12, so its DFT has no aliasing."""

LEADING_FLOOR = 1e-12
"""A leading coefficient of ``P`` below this fraction of its row's largest is lifted to it."""

POLISH_STEPS = 1
"""Safeguarded Newton steps on every candidate before the best gets one more (at task scale
1e-3 the roots alone left distances up to 1e-7 too large, relative)."""

POLISH_SHORT_STEP = 1e-6
"""Radians: a Newton step this short is kept where it shrinks ``f'`` even if ``f`` does not
fall (the change is below ``f``'s rounding)."""

SIGMA_OFFSET = 0.5 * (np.sqrt(5.0) - 1.0)
"""Origin of ``t = tan((sigma - offset)/2)``: a root at ``sigma = offset + pi`` would sit at
infinity, so the offset is irrational rather than 0 (where symmetric tasks put roots)."""


def _link_factors(man: Manifold[OpenChain]) -> tuple[float, float]:
    """``(L1, L2)``: ``d'`` at zero joints is ``(L1, 0, 0, L2)``."""
    fam = man.chain.family
    d0 = fam.dprime(np.zeros((1, 2)), man.params[-fam.n_link :], 0)[0][0]
    return float(d0[0]), float(d0[3])


def _design_matrix(man: Manifold[OpenChain]) -> Array:
    """``M = G+(g) H-(h)`` (k, k), from the manifold's cache."""
    return man.chain.matrices(man)[0]


def _finish(man: Manifold[OpenChain], q: Array, delta: Array, sigma: Array) -> Nearest:
    """The :class:`Nearest` of half angles (N,): joints in ``[0, 2 pi)``, sign, ``D``, distance."""
    joints = np.mod(np.column_stack([sigma + delta, sigma - delta]), 2 * np.pi)
    D = man.evaluate(joints)[0]
    sign = np.where(np.einsum("nk,nk->n", D, q) >= 0, 1.0, -1.0)
    return Nearest(joints, sign, D, ((D - sign[:, None] * q) ** 2).sum(1))


def spherical_rr_nearest(man: Manifold[OpenChain], q: Array) -> Nearest:
    """The exact nearest points of a spherical RR dyad.

    Parameters
    ----------
    man : Manifold
        A ``spherical_rr`` manifold.
    q : ndarray, shape (N, 4)
        Desired unit quaternions.

    Returns
    -------
    Nearest
        ``joints`` (N, 2) in ``[0, 2 pi)``, ``sign`` (N,), ``D`` (N, 4), ``sqdist`` (N,).

    Notes
    -----
    With ``p = M^T q``, ``delta = atan2(L1 p2, L1 p1)`` and ``sigma = atan2(L2 p3, L2 p4)``
    maximise ``<d', p>``; see the module docstring.
    """
    L1, L2 = _link_factors(man)
    p = q @ _design_matrix(man)  # rows p_n = M^T q_n
    return _finish(man, q, np.arctan2(L1 * p[:, 1], L1 * p[:, 0]),
                   np.arctan2(L2 * p[:, 2], L2 * p[:, 3]))


class _ReducedPlanar:
    """The planar problem reduced to ``sigma`` for N locations (module docstring).

    Holds ``h = |L1|``, ``L2 B'`` as four scalars and the rotated task components, each
    of shape (N, 1) so that they broadcast over K candidates per location; the 2-vectors
    are kept as separate components, which numpy evaluates fastest at these sizes.
    """

    def __init__(self, man: Manifold[OpenChain], q: Array) -> None:
        L1, L2 = _link_factors(man)
        M = _design_matrix(man)
        A, C = M[:2, :2], M[2:, 2:]
        self.h, self.L2, self.flip = abs(L1), L2, -np.sign(L1)
        (self.b00, self.b01), (self.b10, self.b11) = L2 * (A.T @ M[:2, 2:])
        q12, q34 = q[:, :2] @ A, q[:, 2:] @ C
        self.q1, self.q2 = q12[:, :1], q12[:, 1:]
        self.q3, self.q4 = q34[:, :1], q34[:, 1:]

    def c(self, s: Array, co: Array) -> tuple[Array, Array]:
        """``c = L2 B' e - q12'`` at ``e = (s, co)``."""
        return self.b00 * s + self.b01 * co - self.q1, self.b10 * s + self.b11 * co - self.q2

    def f(self, sigma: Array) -> tuple[Array, ...]:
        """``f``, ``f'``, ``f''`` and ``c`` (two components) at ``sigma`` (N, K)."""
        s, co = np.sin(sigma), np.cos(sigma)
        L2 = self.L2
        c1, c2 = self.c(s, co)
        dc1, dc2 = self.b00 * co - self.b01 * s, self.b10 * co - self.b11 * s  # e' = (co, -s)
        rho = np.sqrt(c1 * c1 + c2 * c2)
        safe = np.maximum(rho, 1e-300)
        gap = self.h - rho
        drho = (c1 * dc1 + c2 * dc2) / safe
        # rho'' = (|c'|^2 + c . c'' - rho'^2) / rho with c'' = -(c + q12').
        ddrho = (dc1 * dc1 + dc2 * dc2 - c1 * (c1 + self.q1) - c2 * (c2 + self.q2) - drho * drho) / safe
        r3, r4 = L2 * s - self.q3, L2 * co - self.q4
        f = gap * gap + r3 * r3 + r4 * r4
        df = -2 * gap * drho - 2 * L2 * (co * self.q3 - s * self.q4)
        ddf = 2 * drho * drho - 2 * gap * ddrho + 2 * L2 * (s * self.q3 + co * self.q4)
        return f, df, ddf, c1, c2

    def candidates(self) -> Array:
        """Candidates (N, 13) for ``sigma``: the roots of ``P`` and the rotation's own minimum.

        16 samples of ``P`` give its coefficients in ``t = tan((sigma - SIGMA_OFFSET)/2)``
        (:func:`_samples_to_tan_half`): ``(1 + t^2)^-6`` times a real polynomial of degree
        12, whose roots are the eigenvalues of its companion matrix.  The rotation term's
        minimum ``atan2(L2 q3', L2 q4')`` covers a ``P`` that vanishes identically.
        """
        s, co = _SAMPLE_SIN, _SAMPLE_COS
        c1, c2 = self.c(s, co)
        X = 2 * (c1 * (self.b00 * co - self.b01 * s) + c2 * (self.b10 * co - self.b11 * s))
        dr = -2 * self.L2 * (co * self.q3 - s * self.q4)
        P = (c1 * c1 + c2 * c2) * (X + dr) ** 2 - self.h**2 * X**2  # (N, S)
        rotation = np.arctan2(self.L2 * self.q3, self.L2 * self.q4)
        return np.concatenate([degree6_roots(P), rotation], 1)


def degree6_roots(P: Array) -> Array:
    """Angles (N, 12) at the real parts of the roots of trigonometric polynomials of degree 6.

    ``P`` (N, 16) are their samples at :data:`SAMPLES`; in ``t = tan((x - SIGMA_OFFSET)/2)``
    each is ``(1 + t^2)^-6`` times a real polynomial of degree 12 (:func:`_samples_to_tan_half`),
    whose roots are the eigenvalues of its companion matrix; ``SIGMA_OFFSET + 2 atan(Re t)``
    of every root is returned (complex roots give non-stationary angles: callers keep the best
    of all).  The leading coefficient is ``P(SIGMA_OFFSET + pi)``; a vanishing one (a root
    exactly there) is lifted to a tiny fraction of the row's coefficients, which only adds a
    root near infinity.
    """
    coef = P @ _SAMPLES_TO_TAN_HALF  # t^12 ... t^0
    scale = np.abs(coef).max(1) + 1e-300
    # t^12's coefficient is sum_k C_k (-1)^k = P(SIGMA_OFFSET + pi): zero only at a root there.
    lead = coef[:, 0]
    coef[:, 0] = np.where(np.abs(lead) > LEADING_FLOOR * scale, lead, LEADING_FLOOR * scale)
    companion = np.zeros((len(coef), 12, 12))
    companion[:, 0, :] = -coef[:, 1:] / coef[:, :1]
    companion[:, _SUB, _SUB - 1] = 1.0
    roots = np.nan_to_num(np.linalg.eigvals(companion).real)
    return SIGMA_OFFSET + 2 * np.arctan(roots)


def _samples_to_tan_half() -> Array:
    """``Q`` (16, 13): samples of a trigonometric polynomial of degree 6 at :data:`SAMPLES`
    times ``Q`` are its coefficients in ``t = tan((sigma - SIGMA_OFFSET)/2)``, ``t^12`` first.

    The DFT gives the Fourier coefficients ``C_k`` (no aliasing: 16 > 12), and
    ``(1 + t^2)^6 exp(i k s) = (1 + i t)^(6+k) (1 - i t)^(6-k)`` since
    ``exp(i s) = (1 + i t)^2 / (1 + t^2)``; both maps are linear, so they compose to ``Q``.
    """
    pp = np.polynomial.polynomial
    V = np.array([pp.polymul(pp.polypow([1, 1j], 6 + k), pp.polypow([1, -1j], 6 - k))
                  for k in range(-6, 7)])  # (13 k, 13 powers of t)
    j = np.arange(P_SAMPLES)[:, None]
    dft = np.exp(-2j * np.pi * j * np.arange(-6, 7)[None, :] / P_SAMPLES) / P_SAMPLES
    return (dft @ V).real[:, ::-1].copy()


SAMPLES = SIGMA_OFFSET + 2 * np.pi * np.arange(P_SAMPLES) / P_SAMPLES
"""The angles (16,) at which :func:`degree6_roots` takes its samples."""
_SAMPLE_SIN, _SAMPLE_COS = np.sin(SAMPLES), np.cos(SAMPLES)
_SAMPLES_TO_TAN_HALF = _samples_to_tan_half()
_SUB = np.arange(1, 12)


def planar_rr_nearest(man: Manifold[OpenChain], q: Array) -> Nearest:
    """The global nearest points of a planar RR dyad, by a 1D problem in ``sigma``.

    Parameters
    ----------
    man : Manifold
        A ``planar_rr`` manifold.
    q : ndarray, shape (N, 4)
        Desired planar quaternions.

    Returns
    -------
    Nearest
        ``joints`` (N, 2) in ``[0, 2 pi)``, ``sign`` (N,), ``D`` (N, 4), ``sqdist`` (N,).

    Notes
    -----
    ``delta`` is eliminated in closed form; the candidates for ``sigma`` are every
    stationary point of the reduced ``f(sigma)`` (:meth:`_ReducedPlanar.candidates`), each
    polished by safeguarded Newton steps; the best is kept.  See the module docstring.
    """
    red = _ReducedPlanar(man, q)
    sigma = red.candidates()
    sigma, state = _polish(red, sigma, red.f(sigma), POLISH_STEPS)
    rows, best = np.arange(len(sigma)), np.argmin(state[0], axis=1)
    # Candidates in one basin tie in f to rounding: one more step on the best one takes
    # it to where f' vanishes, which f alone cannot tell apart.
    sigma, (_, _, _, c1, c2) = _polish(red, sigma[rows, best][:, None],
                                       tuple(a[rows, best][:, None] for a in state), 1)
    # The circle point nearest -c: n(delta) = -sign(L1) c / |c| (any delta where c = 0).
    delta = np.arctan2(red.flip * c2[:, 0], red.flip * c1[:, 0])
    return _finish(man, q, delta, sigma[:, 0])


def _polish(red: _ReducedPlanar, sigma: Array, state: tuple[Array, ...],
            steps: int) -> tuple[Array, tuple[Array, ...]]:
    """Safeguarded Newton steps on ``f`` from ``sigma`` (N, K), where :meth:`_ReducedPlanar.f`
    is ``state``: the new ``sigma`` and its state.

    A step is taken where ``f`` is convex, and kept where it lowers ``f``, or where it is
    below :data:`POLISH_SHORT_STEP` and ``f'`` shrinks: so close to the minimum the change
    of ``f`` is below its rounding (``f`` is a sum of squares of differences), which a
    comparison of ``f`` alone cannot see.
    """
    for _ in range(steps):
        f, df, ddf = state[:3]
        step = np.clip(np.where(ddf > 0, -df / np.where(ddf > 0, ddf, 1.0), 0.0), -0.1, 0.1)
        trial = red.f(sigma + step)
        short = np.abs(step) < POLISH_SHORT_STEP
        ok = (trial[0] < f) | (short & (np.abs(trial[1]) < np.abs(df)))
        sigma = np.where(ok, sigma + step, sigma)
        state = tuple(np.where(ok, b, a) for a, b in zip(state, trial))
    return sigma, state
