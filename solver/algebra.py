"""Image-space algebra: quaternions, dual quaternions and planar quaternions.

All arrays are component-last, ``shape (..., k)``, and follow the paper's conventions
(Larochelle, DETC2003, eqs. 2, 3, 4, 8, 12, 13):

- quaternion ``q = (q1, q2, q3, q4) = (s sin(t/2), cos(t/2))``, vector first, scalar last;
- dual quaternion ``(q_real, q_dual)`` with ``q_dual = 1/2 (d, 0) q_real``, the translation
  ``d`` applied in the fixed frame after the rotation (``X = A x + d``);
- planar quaternion ``(x/2 c + y/2 s, -x/2 s + y/2 c, s, c)`` with ``c, s = cos, sin(t/2)``,
  which is the dual quaternion ``(q5, q6, q3, q4)`` of a motion in the XY plane.

The product ``g h`` is ``G+(g) h = H-(h) g``.  Each algebra is an :class:`Algebra` with the
paper's ``G+`` and ``H-`` matrices, the conjugate (the inverse of a unit element) and
the elementary displacements the chains are built from.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from solver.shared import Array

# G+(g)[i, j] = sign * g[index]: the paper's matrices of eq. (3) and (4) as index tables.
_GPLUS_INDEX = np.array([[3, 2, 1, 0], [2, 3, 0, 1], [1, 0, 3, 2], [0, 1, 2, 3]])
_GPLUS_SIGN = np.array([[1, -1, 1, 1], [1, 1, -1, 1], [-1, 1, 1, 1], [-1, -1, -1, 1]], dtype=float)
_HMINUS_SIGN = np.array([[1, 1, -1, 1], [-1, 1, 1, 1], [1, -1, 1, 1], [-1, -1, -1, 1]], dtype=float)


def _quat_gplus(g: Array) -> Array:
    """``G+(g)``: rows ``(g4, -g3, g2, g1), (g3, g4, -g1, g2), (-g2, g1, g4, g3), (-g1, -g2, -g3, g4)``."""
    return np.asarray(g)[..., _GPLUS_INDEX] * _GPLUS_SIGN


def _quat_hminus(h: Array) -> Array:
    """``H-(h)``: rows ``(h4, h3, -h2, h1), (-h3, h4, h1, h2), (h2, -h1, h4, h3), (-h1, -h2, -h3, h4)``."""
    return np.asarray(h)[..., _GPLUS_INDEX] * _HMINUS_SIGN


def _dual(block: Callable[[Array], Array]) -> Callable[[Array], Array]:
    """Lift a quaternion product matrix to dual quaternions: ``[[B(r), 0], [B(d), B(r)]]``."""

    def lifted(g: Array) -> Array:
        real, dual = block(g[..., :4]), block(g[..., 4:])
        zero = np.zeros_like(real)
        return np.concatenate(
            [np.concatenate([real, zero], -1), np.concatenate([dual, real], -1)], -2
        )

    return lifted


def _planar(block: Callable[[Array], Array]) -> Callable[[Array], Array]:
    """Planar product matrix of eq. (13): the quaternion one with its lower-left block zeroed."""

    def planar(g: Array) -> Array:
        m = block(g).copy()
        m[..., 2:, :2] = 0.0
        return m

    return planar


@dataclass(frozen=True)
class Algebra:
    """One image space: its dimension, products and conjugate.

    Attributes
    ----------
    name : str
        ``"planar"``, ``"quaternion"`` or ``"dual_quaternion"``.
    dim : int
        Number of components ``k`` (4, 4 or 8).
    gplus, hminus : callable
        ``shape (..., k) -> shape (..., k, k)``; ``g h = G+(g) h = H-(h) g``.
    conj_signs : ndarray, shape (k,)
        The conjugate is ``conj_signs * q``; for a unit element it is the inverse.
    """

    name: str
    dim: int
    gplus: Callable[[Array], Array]
    hminus: Callable[[Array], Array]
    conj_signs: Array

    def mul(self, g: Array, h: Array) -> Array:
        """Product ``g h`` of ``shape (..., k)`` arrays, broadcasting over the leading axes."""
        return np.einsum("...ij,...j->...i", self.gplus(g), h)

    def conj(self, q: Array) -> Array:
        """Conjugate, ``shape (..., k)``; the inverse of a unit displacement."""
        return q * self.conj_signs


PLANAR = Algebra(
    "planar", 4, _planar(_quat_gplus), _planar(_quat_hminus), np.array([-1.0, -1.0, -1.0, 1.0])
)
QUATERNION = Algebra("quaternion", 4, _quat_gplus, _quat_hminus, np.array([-1.0, -1.0, -1.0, 1.0]))
DUAL_QUATERNION = Algebra(
    "dual_quaternion",
    8,
    _dual(_quat_gplus),
    _dual(_quat_hminus),
    np.array([-1.0, -1.0, -1.0, 1.0, -1.0, -1.0, -1.0, 1.0]),
)


def planar_quaternion_from_pose(x: ArrayLike, y: ArrayLike, theta: ArrayLike) -> Array:
    """Planar quaternion of the displacement ``x(x) y(y) z(theta)``.

    Parameters
    ----------
    x, y : array_like, shape (...)
        Translation of the moving frame's origin in the fixed frame.
    theta : array_like, shape (...)
        Rotation angle in radians.

    Returns
    -------
    q : ndarray, shape (..., 4)
        ``(x/2 c + y/2 s, -x/2 s + y/2 c, s, c)`` with ``c, s = cos, sin(theta/2)``.
    """
    x, y, theta = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (x, y, theta)))
    c, s = np.cos(theta / 2), np.sin(theta / 2)
    return np.stack([x / 2 * c + y / 2 * s, -x / 2 * s + y / 2 * c, s, c], -1)


def pose_from_planar_quaternion(q: Array) -> tuple[Array, Array, Array]:
    """Inverse of :func:`planar_quaternion_from_pose` for ``shape (..., 4)`` input.

    Returns ``x, y, theta`` with ``theta`` in ``(-2 pi, 2 pi]``; ``q`` and ``-q`` give the
    same pose up to ``theta + 2 pi``.
    """
    q = np.asarray(q, dtype=float)
    s, c = q[..., 2], q[..., 3]
    # [q1, q2] = 1/2 R(-t/2) [x, y], so [x, y] = 2 R(t/2) [q1, q2].
    x = 2 * (c * q[..., 0] - s * q[..., 1])
    y = 2 * (s * q[..., 0] + c * q[..., 1])
    return x, y, 2 * np.arctan2(s, c)


def quaternion_from_axis_angle(axis: Array, angle: Array) -> Array:
    """Unit quaternion ``(s sin(t/2), cos(t/2))`` of a rotation about a unit ``axis``.

    Parameters
    ----------
    axis : array_like, shape (..., 3)
        Unit rotation axis.
    angle : array_like, shape (...)
        Rotation angle in radians.

    Returns
    -------
    q : ndarray, shape (..., 4)
    """
    axis = np.asarray(axis, dtype=float)
    half = np.asarray(angle, dtype=float)[..., None] / 2
    return np.concatenate([axis * np.sin(half), np.cos(half)], -1)


def quaternion_from_matrix(matrix: Array) -> Array:
    """Unit quaternion, scalar last, of a rotation matrix ``shape (..., 3, 3)``.

    Uses Shepperd's method: the largest of ``4 q_i^2`` picks the well-conditioned formula.
    """
    m = np.asarray(matrix, dtype=float)
    t = np.stack(
        [
            1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
            1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2],
            1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2],
            1 + m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2],
        ],
        -1,
    )
    k = np.argmax(t, axis=-1)
    # Off-diagonal sums and differences give every q_i q_j product (times 4).
    pairs = {
        (0, 1): m[..., 0, 1] + m[..., 1, 0],
        (0, 2): m[..., 0, 2] + m[..., 2, 0],
        (1, 2): m[..., 1, 2] + m[..., 2, 1],
        (0, 3): m[..., 2, 1] - m[..., 1, 2],
        (1, 3): m[..., 0, 2] - m[..., 2, 0],
        (2, 3): m[..., 1, 0] - m[..., 0, 1],
    }
    q = np.empty(m.shape[:-2] + (4,))
    for i in range(4):
        sel = k == i
        root = np.sqrt(np.maximum(t[..., i], 1e-300))
        for j in range(4):
            val = root if i == j else pairs[(min(i, j), max(i, j))] / root
            q[..., j] = np.where(sel, val / 2, q[..., j])
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def matrix_from_quaternion(q: Array) -> Array:
    """Rotation matrix ``shape (..., 3, 3)`` of a unit quaternion ``shape (..., 4)``."""
    x, y, z, w = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def dual_quaternion_from_rotation_translation(q: Array, d: Array) -> Array:
    """Dual quaternion ``(q, 1/2 (d, 0) q)`` of eq. (2): rotate by ``q``, then translate by ``d``.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Unit quaternion, scalar last.
    d : array_like, shape (..., 3)
        Translation in the fixed frame.

    Returns
    -------
    dq : ndarray, shape (..., 8)
    """
    q = np.asarray(q, dtype=float)
    d = np.asarray(d, dtype=float)
    pure = np.concatenate([d, np.zeros(d.shape[:-1] + (1,))], -1)
    return np.concatenate([q, QUATERNION.mul(pure, q) / 2], -1)


def rotation_translation_from_dual_quaternion(dq: Array) -> tuple[Array, Array]:
    """Inverse of :func:`dual_quaternion_from_rotation_translation`: ``d = 2 q_dual q_real*``."""
    dq = np.asarray(dq, dtype=float)
    real = dq[..., :4]
    pure = 2 * QUATERNION.mul(dq[..., 4:], QUATERNION.conj(real))
    return real, pure[..., :3]
