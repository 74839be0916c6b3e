"""The displacement along a CC dyad, ``d'`` over dual numbers, and its derivatives, in numpy
and compiled row by row.

By the principle of transference the spatial ``d'`` is the spherical one
(:mod:`solver.chains.rotary.dprime`) over dual numbers: with ``theta^ = theta + eps d1``,
``phi^ = phi + eps c1`` and ``alpha^ = alpha + eps a``, its real part is the spherical ``d'``
and its dual part ``d1 d'_theta + c1 d'_phi + a d'_alpha``.
"""

from __future__ import annotations

import numpy as np

from solver import jit as switch
from solver.chains.rotary.dprime import PHI_SIGN, half_angle_factors
from solver.jit import jit
from solver.shared import Array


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
    if switch.on() and x.ndim >= 1:
        # The same terms, compiled row by row (spatial_dprime_rows): 10x fewer numpy calls.
        rows = np.ascontiguousarray(x, dtype=np.float64).reshape(-1, 4)
        parts = spatial_dprime_rows(rows, float(link[0]), float(link[1]))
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
            memo[(i, j, l)] = angle[i + j] * (link_f[l] * PHI_SIGN**j)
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

@jit
def cc_dprime_into(x: Array, alpha: float, a: float, d: Array, d_x: Array, d_xx: Array, d_link: Array,
               S: Array) -> None:
    """:func:`spatial_dprime` of order 2 at joints ``x`` (4,), written into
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
                    S[i, j, l, k] = angle[i + j, k] * link[l, k] * (PHI_SIGN[k] if j % 2 else 1.0)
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

@jit
def spatial_dprime_rows(x: Array, alpha: float, a: float) -> tuple[Array, Array, Array, Array]:
    """:func:`spatial_dprime` of order 2 at joints ``x`` (M, 4), row by row:
    ``d`` (M, 8), ``d_x`` (M, 4, 8), ``d_link`` (M, 2, 8), ``d_xx`` (M, 4, 4, 8)."""
    M = x.shape[0]
    d, d_x = np.empty((M, 8)), np.empty((M, 4, 8))
    d_link, d_xx = np.empty((M, 2, 8)), np.empty((M, 4, 4, 8))
    S = np.empty((4, 4, 3, 4))
    for m in range(M):
        cc_dprime_into(x[m], alpha, a, d[m], d_x[m], d_xx[m], d_link[m], S)
    return d, d_x, d_link, d_xx


WARM_UP = ((spatial_dprime_rows, (np.zeros((1, 4)), 0.5, 0.1)),)
"""This module's kernel with tiny arguments (:mod:`solver.warmup`)."""
