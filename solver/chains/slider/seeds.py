"""Seeds of the slider dyads: the PR dyad fitted to locations in closed form, the RP by inversion.

A PR dyad's pin ``m`` (moving frame) has world places ``p_i = d_i + R_i m`` on the line
``n . p = c`` (``|n| = 1``).  With ``R_i = rot(theta_i)``,

    n . p_i - c = n . d_i + cos(theta_i) P + sin(theta_i) Q - c,
    P = n . m,   Q = n_y m_x - n_x m_y,

is linear in ``(n, P, Q, c)``: the constraint of the PR dyad is one of the pencil of planar
constraint quadrics (Ge, Purwar, Zhao and Deshpande, JCISE 17(3) 031011, 2017), the
degenerate member whose circle's centre is at infinity.  So the algebraic fit needs no
intersection of conics: with ``(P, Q, c)`` eliminated by least squares, the sum of squared
residuals is ``n^T S n`` with ``S`` the 2 x 2 Schur complement, and its eigenvectors are the
fit's stationary lines, the smaller one the best (every residual is the pin's distance to its
line, so this is a geometric fit of the pin's places to a line).  The pin follows from
``m = [[n_x, n_y], [n_y, -n_x]] (P, Q)`` (that matrix is its own inverse).

Four locations fix a PR dyad exactly (``S`` has rank 1: the real point at infinity of the
four-location centre-point curve, Burmester's slider point); five or more are fitted, which
gives the five-location seeds (``"exact"`` subsets, exact wherever a slider through them
exists) and the all-location ones (``"algebraic"``).

An RP dyad is the PR dyad of the inverse motion (:mod:`solver.chains.slider.family`): the PR
fit to the inverse locations ``(-R_i^T d_i, R_i^T)`` with line ``(alpha, l)`` and pin ``-v``
is the RP dyad with fixed pivot ``u = -v`` and moving line ``(alpha, l)``.
"""

from __future__ import annotations

import numpy as np

from solver.shared import Array


def pr_fits(origin: Array, R: Array) -> list[Array]:
    """The PR dyads of the line fits to locations (module docstring), best first.

    Parameters
    ----------
    origin : ndarray, shape (N, 2)
        The moving frame's origins ``d_i`` (world).
    R : ndarray, shape (N, 2, 2)
        The moving frame's rotations.

    Returns
    -------
    list of ndarray, shape (4,)
        ``(alpha, l, vx, vy)`` of the two stationary lines (:class:`solver.chains.slider.family.PRFamily`),
        in the input's frame and units.
    """
    centre = origin.mean(0)
    scale = max(float(np.sqrt(((origin - centre) ** 2).sum(1).mean())), 1e-300)
    d = (origin - centre) / scale
    B = np.column_stack([R[:, 0, 0], R[:, 1, 0], -np.ones(len(d))])  # columns of (P, Q, c)
    # n^T S n = min over (P, Q, c) of |d n + B (P, Q, c)|^2: S = d^T (I - B B^+) d.
    proj = d - B @ np.linalg.lstsq(B, d, rcond=None)[0]
    _, vecs = np.linalg.eigh(proj.T @ proj)
    out = []
    for n in vecs.T:  # ascending residual
        P, Q, c = np.linalg.lstsq(B, -d @ n, rcond=None)[0]
        m = np.array([[n[0], n[1]], [n[1], -n[0]]]) @ np.array([P, Q])
        alpha = float(np.arctan2(-n[0], n[1]))  # n = n(alpha) = (-sin alpha, cos alpha)
        out.append(np.array([alpha, scale * c + n @ centre, -scale * m[0], -scale * m[1]]))
    return out


def rp_fits(origin: Array, R: Array) -> list[Array]:
    """The RP dyads ``(ux, uy, beta, l)`` of :func:`pr_fits` to the inverse locations, best first."""
    Rt = R.transpose(0, 2, 1)
    return [np.array([-p[2], -p[3], p[0], p[1]]) for p in pr_fits(-np.einsum("nij,nj->ni", Rt, origin), Rt)]
