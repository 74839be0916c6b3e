"""The displacement along a planar or spherical dyad, ``d' = z(theta) x(link) z(phi)``, and
its derivatives, in numpy and compiled row by row.

With ``delta = (theta - phi)/2`` and ``sigma = (theta + phi)/2`` every family's ``d'`` has the
shape of eq. (16),

    d' = (L1 cos(delta), L1 sin(delta), L2 sin(sigma), L2 cos(sigma)),

with ``(L1, L2) = (a/2, 1)`` for a planar link of length ``a`` and
``(sin(alpha/2), cos(alpha/2))`` for a spherical link of twist ``alpha``.
The spatial ``d'`` (:mod:`solver.chains.spatial.dprime`) is the spherical one over dual
numbers.
"""

from __future__ import annotations

import numpy as np

from solver import jit as switch
from solver.jit import jit
from solver.shared import Array


def half_angle_factors(theta: Array, phi: Array) -> tuple[Array, Array]:
    """``(cos(delta), sin(delta), sin(sigma), cos(sigma))`` and its derivative by theta.

    Each pair's derivative by its half angle is the pair turned a quarter; so the ``n``-th
    derivative by theta is the pair turned ``n`` quarters, times ``2^-n`` (``base``, ``turn``,
    ``-base/4``, ``-turn/4``, ...), and each derivative by phi instead flips the sign of
    delta's pair (:data:`PHI_SIGN`).

    Returns
    -------
    base, turn : ndarray, shape (..., 4)
    """
    delta, sigma = (theta - phi) / 2, (theta + phi) / 2
    cd, sd, cs, ss = np.cos(delta), np.sin(delta), np.cos(sigma), np.sin(sigma)
    base = np.stack([cd, sd, ss, cs], -1)
    return base, base[..., [1, 0, 3, 2]] * np.array([-0.5, 0.5, 0.5, -0.5])

def rotary_dprime(x: Array, link: tuple[float, float, float, float], order: int) -> tuple[Array, ...]:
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
    if switch.on() and x.ndim >= 1:
        # The same terms, compiled row by row (rotary_dprime_rows): a closed chain calls
        # this tens of thousands of times a start, on a few rows each.
        rows = np.ascontiguousarray(x, dtype=np.float64).reshape(-1, 2)
        parts = rotary_dprime_rows(rows, *(float(v) for v in link))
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

PHI_SIGN = np.array([-1.0, -1.0, 1.0, 1.0])

_FIRST = np.stack([np.ones(4), PHI_SIGN])  # (2, 4): d/dtheta, d/dphi

_SECOND = -0.25 * np.stack([np.stack([np.ones(4), PHI_SIGN]), np.stack([PHI_SIGN, np.ones(4)])])

@jit
def rotary_dprime_rows(x: Array, L1: float, L2: float, dL1: float,
                       dL2: float) -> tuple[Array, Array, Array, Array]:
    """:func:`rotary_dprime` of order 2 at joints ``x`` (M, 2), row by row:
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
            d_xx[m, 0, 1, k] = d_xx[m, 1, 0, k] = v * PHI_SIGN[k]
    return d, d_x, d_link, d_xx


WARM_UP = ((rotary_dprime_rows, (np.zeros((1, 2)), 0.5, 1.0, 0.5, 0.0)),)
"""This module's kernel with tiny arguments (:mod:`solver.warmup`)."""
