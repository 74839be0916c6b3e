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


def half_angle_trig(theta: Array, phi: Array) -> tuple[Array, Array, Array, Array]:
    """``(cos(delta), sin(delta), cos(sigma), sin(sigma))``, computed once per evaluation."""
    delta, sigma = (theta - phi) / 2, (theta + phi) / 2
    return np.cos(delta), np.sin(delta), np.cos(sigma), np.sin(sigma)


def _shift(c: Array, s: Array, n: int) -> tuple[Array, Array]:
    """``(cos(x + n pi/2), sin(x + n pi/2))`` from ``c, s = cos(x), sin(x)``."""
    return [(c, s), (-s, c), (-c, -s), (s, -c)][n % 4]


def angle_factors(trig: tuple[Array, Array, Array, Array], n_theta: int, n_phi: int) -> Array:
    """Derivative ``d^(n_theta + n_phi) / dtheta^n_theta dphi^n_phi`` of
    ``(cos(delta), sin(delta), sin(sigma), cos(sigma))``, from :func:`half_angle_trig`.

    Returns
    -------
    ndarray, shape (..., 4)
    """
    n = n_theta + n_phi
    cd, sd = _shift(trig[0], trig[1], n)
    cs, ss = _shift(trig[2], trig[3], n)
    scale = 0.5**n
    dscale = scale * (-1.0) ** n_phi  # d(delta)/dphi = -1/2
    return np.stack([dscale * cd, dscale * sd, scale * ss, scale * cs], -1)


def spherical_link(alpha: Array, n: int) -> tuple[Array, Array]:
    """``n``-th derivative of ``(sin(alpha/2), cos(alpha/2))``."""
    shift = alpha / 2 + n * np.pi / 2
    return 0.5**n * np.sin(shift), 0.5**n * np.cos(shift)


def spherical_term(trig: tuple[Array, Array, Array, Array], alpha: Array, n: tuple[int, int, int]) -> Array:
    """Derivative of the spherical ``d'`` of orders ``n = (n_theta, n_phi, n_alpha)``, (..., 4)."""
    f = angle_factors(trig, n[0], n[1])
    l1, l2 = spherical_link(alpha, n[2])
    return f * np.stack([l1, l1, l2, l2], -1)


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
    cd, sd, cs, ss = half_angle_trig(x[..., 0], x[..., 1])
    L = np.array([link[0], link[0], link[1], link[1]])
    base = np.stack([cd, sd, ss, cs], -1)  # angle_factors(trig, 0, 0)
    d = base * L
    if order == 0:
        return (d,)
    # Each pair's derivative by its half angle is the pair turned a quarter; theta and phi
    # differ only in delta's sign, and second derivatives turn the pair back, negated.
    turn = base[..., [1, 0, 3, 2]] * (L * [-0.5, 0.5, 0.5, -0.5])
    d_x = turn[..., None, :] * _FIRST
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
    theta, d1, phi, c1 = (x[..., i] for i in range(4))
    alpha, a = link[0], link[1]
    trig = half_angle_trig(theta, phi)
    memo: dict[tuple[int, int, int], Array] = {}

    def S(i: int, j: int, l: int) -> Array:
        if (i, j, l) not in memo:
            memo[(i, j, l)] = spherical_term(trig, alpha, (i, j, l))
        return memo[(i, j, l)]

    def dual(i: int, j: int, l: int) -> Array:
        return d1[..., None] * S(i + 1, j, l) + c1[..., None] * S(i, j + 1, l) + a * S(i, j, l + 1)

    def both(real: Array, du: Array) -> Array:
        return np.concatenate([real, du], -1)

    zero = np.zeros(theta.shape + (4,))
    d = both(S(0, 0, 0), dual(0, 0, 0))
    if order == 0:
        return (d,)
    # Joint index -> (angle orders it raises, or the slide's term).
    d_x = np.stack(
        [both(S(1, 0, 0), dual(1, 0, 0)), both(zero, S(1, 0, 0)),
         both(S(0, 1, 0), dual(0, 1, 0)), both(zero, S(0, 1, 0))],
        -2,
    )
    d_link = np.stack([both(S(0, 0, 1), dual(0, 0, 1)), both(zero, S(0, 0, 1))], -2)
    if order == 1:
        return d, d_x, d_link
    angle_order = {0: (1, 0), 2: (0, 1)}
    slide_of = {1: (1, 0), 3: (0, 1)}
    rows = []
    for p in range(4):
        row = []
        for q in range(4):
            if p in angle_order and q in angle_order:
                i = angle_order[p][0] + angle_order[q][0]
                j = angle_order[p][1] + angle_order[q][1]
                row.append(both(S(i, j, 0), dual(i, j, 0)))
            elif p in slide_of and q in slide_of:
                row.append(both(zero, zero))
            else:
                ang, sl = (p, q) if p in angle_order else (q, p)
                i = angle_order[ang][0] + slide_of[sl][0]
                j = angle_order[ang][1] + slide_of[sl][1]
                row.append(both(zero, S(i, j, 0)))
        rows.append(np.stack(row, -2))
    return d, d_x, d_link, np.stack(rows, -3)
