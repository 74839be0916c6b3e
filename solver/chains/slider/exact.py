"""Exact nearest points of the planar slider dyads (PR and RP), without a joint grid.

Both dyads are ``D = M d'`` with ``M = G+(g) H-(h)`` constant for a design
(:mod:`solver.chains.slider.family`) and, with the half angle ``psi`` of the dyad's one
revolute joint (``phi`` of PR, ``theta`` of RP) and ``c, n = cos(psi), sin(psi)``,

    d'(s, psi) = s a(psi) + b(psi),   a = (c/2, kappa n/2, 0, 0),   b = (0, 0, n, c),

``kappa = -1`` for PR (``x(s) z(phi)``) and ``+1`` for RP (``z(theta) x(s)``).  For a fixed
angle ``D`` is affine in the slide ``s``:

    D - q = s alpha(psi) + r(psi),   alpha = M a,   r = M b - q,

so the slide has the closed form ``s* = w / S`` with ``w = -alpha . r`` and ``S = |alpha|^2``
(``S > 0``: ``M`` is invertible and ``a != 0``), which leaves the 1D function

    f(psi) = |r|^2 - w^2 / S.

By the envelope theorem ``f'(psi) = 2 t . e`` with the residual ``e = s* alpha + r`` and its
angle derivative ``t = s* alpha' + r'``.  Multiplied by ``S^2 > 0`` the stationarity
condition is free of the division:

    P(psi) = (w alpha' + S r') . (w alpha + S r) = 0.

``alpha``, ``alpha'``, ``r'`` are linear in ``(c, n)`` and ``r`` is affine, so ``w`` and
``S`` have trigonometric degree 2, each factor degree 3 and ``P`` degree 6 in ``psi``: its
real roots (:func:`solver.chains.rotary.exact.degree6_roots`, the planar RR's companion
matrix) are every stationary point of ``f``.  Each candidate gets a safeguarded Newton
step on ``f`` (:func:`solver.chains.rotary.exact._polish`), with

    f'' = F_psipsi - F_spsi^2 / F_ss,   F(s, psi) = |s alpha + r|^2,
    F_ss = 2 S,   F_spsi = 2 (alpha' . e + alpha . t),   F_psipsi = 2 (|t|^2 - (e + q) . e)

(``alpha'' = -alpha`` and ``r'' = -(r + q)``), and the best one more.  ``psi`` runs over a full
turn, which covers both signs of ``q``: ``psi -> psi + pi`` maps ``d'`` to ``-d'`` at the same
slide.  The angle is wrapped to ``[0, 2 pi)`` and the sign reported is the one that goes
with the wrapped joints.
"""

from __future__ import annotations

import numpy as np

from solver.chains.protocol import Manifold, OpenChain
from solver.chains.rotary.exact import POLISH_STEPS, SAMPLES, _polish, degree6_roots
from solver.shared import Array, Nearest


class _ReducedSlider:
    """A slider dyad's problem reduced to ``psi`` for N locations (module docstring).

    The columns of ``M`` that ``alpha`` and ``r`` are made of are kept with shape (1, 1, 4),
    and ``q`` with shape (N, 1, 4), so that they broadcast over K candidates per location.
    """

    def __init__(self, man: Manifold[OpenChain], q: Array, kappa: float) -> None:
        M = man.chain.matrices(man)[0]
        self.ac, self.an = M[:, 0] / 2, kappa * M[:, 1] / 2  # alpha = c ac + n an
        self.bc, self.bn = M[:, 3], M[:, 2]  # r = c bc + n bn - q
        self.q = q[:, None, :]

    def parts(self, psi: Array) -> tuple[Array, Array, Array, Array]:
        """``alpha``, ``alpha'``, ``r``, ``r'`` (N, K, 4) at ``psi`` (N, K)."""
        c, n = np.cos(psi)[..., None], np.sin(psi)[..., None]
        return (c * self.ac + n * self.an, c * self.an - n * self.ac,
                c * self.bc + n * self.bn - self.q, c * self.bn - n * self.bc)

    def slide(self, psi: Array) -> Array:
        """The best slide ``s* = -alpha . r / |alpha|^2`` (N, K) at ``psi`` (N, K)."""
        alpha, _, r, _ = self.parts(psi)
        return -np.einsum("nki,nki->nk", alpha, r) / np.einsum("nki,nki->nk", alpha, alpha)

    def f(self, psi: Array) -> tuple[Array, Array, Array]:
        """``f``, ``f'``, ``f''`` (N, K) at ``psi`` (N, K)."""
        alpha, dalpha, r, dr = self.parts(psi)
        S = np.einsum("nki,nki->nk", alpha, alpha)
        s = -np.einsum("nki,nki->nk", alpha, r) / S
        e = s[..., None] * alpha + r
        t = s[..., None] * dalpha + dr
        f = np.einsum("nki,nki->nk", e, e)
        df = 2 * np.einsum("nki,nki->nk", t, e)
        F_sp = 2 * (np.einsum("nki,nki->nk", dalpha, e) + np.einsum("nki,nki->nk", alpha, t))
        F_pp = 2 * (np.einsum("nki,nki->nk", t, t) - np.einsum("nki,nki->nk", e + self.q, e))
        return f, df, F_pp - F_sp * F_sp / (2 * S)

    def candidates(self) -> Array:
        """Every stationary point (N, 12) of ``f``: the real roots of ``P`` (module docstring)."""
        psi = np.broadcast_to(SAMPLES, (self.q.shape[0], SAMPLES.size))
        alpha, dalpha, r, dr = self.parts(psi)
        S = np.einsum("nki,nki->nk", alpha, alpha)[..., None]
        w = -np.einsum("nki,nki->nk", alpha, r)[..., None]
        P = np.einsum("nki,nki->nk", w * dalpha + S * dr, w * alpha + S * r)
        return degree6_roots(P)


def slider_nearest(man: Manifold[OpenChain], q: Array, kappa: float, slide_joint: int) -> Nearest:
    """The global nearest points of a planar PR or RP dyad, by a 1D problem in ``psi``.

    Parameters
    ----------
    man : Manifold
        A ``planar_pr`` or ``planar_rp`` manifold.
    q : ndarray, shape (N, 4)
        Desired planar quaternions.
    kappa : float
        -1 for PR, +1 for RP (module docstring).
    slide_joint : int
        Where the slide sits in the joints: 0 (PR: ``(s, phi)``) or 1 (RP: ``(theta, s)``).

    Returns
    -------
    Nearest
        ``joints`` (N, 2) with the angle in ``[0, 2 pi)`` (the family's order of slide and
        angle), ``sign`` (N,), ``D`` (N, 4), ``sqdist`` (N,).

    Notes
    -----
    The slide is eliminated in closed form; the candidates for ``psi`` are every stationary
    point of the reduced ``f(psi)``, each polished by safeguarded Newton steps; the best is
    kept.  See the module docstring.
    """
    red = _ReducedSlider(man, q, kappa)
    psi = red.candidates()
    psi, state = _polish(red, psi, red.f(psi), POLISH_STEPS)  # type: ignore[arg-type]
    rows, best = np.arange(len(psi)), np.argmin(state[0], axis=1)
    psi, _ = _polish(red, psi[rows, best][:, None],  # type: ignore[arg-type]
                     tuple(a[rows, best][:, None] for a in state), 1)
    s = red.slide(psi)[:, 0]
    angle = np.mod(2 * psi[:, 0], 2 * np.pi)
    joints = np.column_stack([s, angle] if slide_joint == 0 else [angle, s])
    D = man.evaluate(joints)[0]
    sign = np.where(np.einsum("nk,nk->n", D, q) >= 0, 1.0, -1.0)
    return Nearest(joints, sign, D, ((D - sign[:, None] * q) ** 2).sum(1))
