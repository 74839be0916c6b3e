"""The displacement along a dyad, ``d' = z(theta) x(link) z(phi)``, and its derivatives.

With ``delta = (theta - phi)/2`` and ``sigma = (theta + phi)/2`` every family's ``d'`` has the
shape of eq. (16),

    d' = (L1 cos(delta), L1 sin(delta), L2 sin(sigma), L2 cos(sigma)),

with ``(L1, L2) = (a/2, 1)`` for a planar link of length ``a`` and
``(sin(alpha/2), cos(alpha/2))`` for a spherical link of twist ``alpha``.  The spatial ``d'`` is
the spherical one over dual numbers (the principle of transference): with ``theta^ = theta +
eps d1``, ``phi^ = phi + eps c1`` and ``alpha^ = alpha + eps a``, its real part is the spherical
``d'`` and its dual part ``d1 d'_theta + c1 d'_phi + a d'_alpha``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def half_angle_factors(theta: Array, phi: Array) -> tuple[Array, Array]:
    """``(cos(delta), sin(delta), sin(sigma), cos(sigma))`` and its derivative by theta.

    Each pair's derivative by its half angle is the pair turned a quarter; so the ``n``-th
    derivative by theta is the pair turned ``n`` quarters, times ``2^-n`` (``base``, ``turn``,
    ``-base/4``, ``-turn/4``, ...), and each derivative by phi instead flips the sign of
    delta's pair (:data:`_PHI_SIGN`).

    Returns
    -------
    base, turn : ndarray, shape (..., 4)
    """
    delta, sigma = (theta - phi) / 2, (theta + phi) / 2
    cd, sd, cs, ss = np.cos(delta), np.sin(delta), np.cos(sigma), np.sin(sigma)
    base = np.stack([cd, sd, ss, cs], -1)
    return base, base[..., [1, 0, 3, 2]] * np.array([-0.5, 0.5, 0.5, -0.5])


def rotary_dprime(x: Array, link: tuple[Array, Array, Array, Array], order: int) -> tuple[Array, ...]:
    """``d'`` of a planar or spherical dyad (``m = 1``) and its derivatives.

    Parameters
    ----------
    x : ndarray, shape (..., 2)
        Joints ``(theta, phi)``.
    link : tuple
        ``(L1, L2, dL1, dL2)``: the link factors and their derivatives by the one link
        parameter.
    order : int
        0, 1 or 2.

    Returns
    -------
    d : (..., 4); for ``order >= 1`` also ``d_x`` (..., 2, 4) and ``d_link`` (..., 1, 4);
    for ``order >= 2`` also ``d_xx`` (..., 2, 2, 4).
    """
    from solver import kernels  # here: the kernels module imports the chains

    if kernels.COMPILED and kernels.ENABLED and x.ndim >= 1:
        # The same terms, compiled row by row (solver.kernels): a closed chain calls this
        # tens of thousands of times a start, on a few rows each.
        rows = np.ascontiguousarray(x, dtype=np.float64).reshape(-1, 2)
        parts = kernels.rotary_dprime_rows(rows, *(float(v) for v in link))
        lead = x.shape[:-1]
        return tuple(p.reshape(lead + p.shape[1:]) for p in parts[: (1, 3, 4)[order]])
    base, turn = half_angle_factors(x[..., 0], x[..., 1])
    L = np.array([link[0], link[0], link[1], link[1]])
    d = base * L
    if order == 0:
        return (d,)
    d_x = (turn * L)[..., None, :] * _FIRST
    d_link = (base * np.array([link[2], link[2], link[3], link[3]]))[..., None, :]
    if order == 1:
        return d, d_x, d_link
    return d, d_x, d_link, d[..., None, None, :] * _SECOND


_PHI_SIGN = np.array([-1.0, -1.0, 1.0, 1.0])
_FIRST = np.stack([np.ones(4), _PHI_SIGN])  # (2, 4): d/dtheta, d/dphi
_SECOND = -0.25 * np.stack([np.stack([np.ones(4), _PHI_SIGN]), np.stack([_PHI_SIGN, np.ones(4)])])


def spatial_dprime(x: Array, link: Array, order: int) -> tuple[Array, ...]:
    """``d'`` of a CC dyad, an 8-vector, by transference from the spherical one.

    Parameters
    ----------
    x : ndarray, shape (..., 4)
        Joints ``(theta, d1, phi, c1)``.
    link : ndarray, shape (2,)
        The dual link angle ``(alpha, a)``.
    order : int
        0, 1 or 2.

    Returns
    -------
    d : (..., 8); for ``order >= 1`` also ``d_x`` (..., 4, 8) and ``d_link`` (..., 2, 8);
    for ``order >= 2`` also ``d_xx`` (..., 4, 4, 8).

    Notes
    -----
    Write ``S(i, j, l)`` for the spherical ``d'`` differentiated ``i`` times by theta, ``j``
    times by phi and ``l`` times by alpha.  The dual part is
    ``d1 S(1,0,0) + c1 S(0,1,0) + a S(0,0,1)``, so a derivative by an angle raises the
    corresponding index of every term, a derivative by ``d1`` (``c1``, ``a``) picks the term
    ``S(1,0,0)`` (``S(0,1,0)``, ``S(0,0,1)``), and second slide derivatives vanish.
    """
    from solver import kernels  # here: the kernels module imports the chains

    if kernels.COMPILED and kernels.ENABLED and x.ndim >= 1:
        # The same terms, compiled row by row (solver.kernels): 10x fewer numpy calls.
        rows = np.ascontiguousarray(x, dtype=np.float64).reshape(-1, 4)
        parts = kernels.spatial_dprime_rows(rows, float(link[0]), float(link[1]))
        lead = x.shape[:-1]
        return tuple(p.reshape(lead + p.shape[1:]) for p in parts[: (1, 3, 4)[order]])
    theta, d1, phi, c1 = (x[..., i] for i in range(4))
    alpha, a = link[0], link[1]
    base, turn = half_angle_factors(theta, phi)
    angle = [base, turn, base * -0.25, turn * -0.25]  # by theta^n, n = 0..3
    # (sin(alpha/2), cos(alpha/2)) and its derivatives, by the same quarter-turn rule.
    sa, ca = np.sin(alpha / 2), np.cos(alpha / 2)
    link_f = [np.array([sa, sa, ca, ca]), np.array([ca, ca, -sa, -sa]) * 0.5,
              np.array([sa, sa, ca, ca]) * -0.25]
    memo: dict[tuple[int, int, int], Array] = {}

    def S(i: int, j: int, l: int) -> Array:
        if (i, j, l) not in memo:
            memo[(i, j, l)] = angle[i + j] * (link_f[l] * _PHI_SIGN**j)
        return memo[(i, j, l)]

    def dual(i: int, j: int, l: int) -> Array:
        return d1[..., None] * S(i + 1, j, l) + c1[..., None] * S(i, j + 1, l) + a * S(i, j, l + 1)

    shape = theta.shape
    d = np.empty(shape + (8,))
    d[..., :4], d[..., 4:] = S(0, 0, 0), dual(0, 0, 0)
    if order == 0:
        return (d,)
    # Joints (theta, d1, phi, c1): an angle raises its order in every term, a slide picks
    # the dual part's term it multiplies.
    raise_order = {0: (1, 0), 2: (0, 1)}
    slide_term = {1: (1, 0), 3: (0, 1)}
    d_x = np.zeros(shape + (4, 8))
    for p, (i, j) in raise_order.items():
        d_x[..., p, :4], d_x[..., p, 4:] = S(i, j, 0), dual(i, j, 0)
    for p, (i, j) in slide_term.items():
        d_x[..., p, 4:] = S(i, j, 0)
    d_link = np.zeros(shape + (2, 8))
    d_link[..., 0, :4], d_link[..., 0, 4:] = S(0, 0, 1), dual(0, 0, 1)
    d_link[..., 1, 4:] = S(0, 0, 1)
    if order == 1:
        return d, d_x, d_link
    d_xx = np.zeros(shape + (4, 4, 8))
    for p, (i1, j1) in raise_order.items():
        for q, (i2, j2) in raise_order.items():
            d_xx[..., p, q, :4], d_xx[..., p, q, 4:] = S(i1 + i2, j1 + j2, 0), dual(i1 + i2, j1 + j2, 0)
        for q, (i2, j2) in slide_term.items():
            d_xx[..., p, q, 4:] = d_xx[..., q, p, 4:] = S(i1 + i2, j1 + j2, 0)
    return d, d_x, d_link, d_xx
