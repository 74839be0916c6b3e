from __future__ import annotations

import numpy as np
import pytest

from solver.algebra import (
    DUAL_QUATERNION,
    PLANAR,
    QUATERNION,
    dual_quaternion_from_rotation_translation,
    matrix_from_quaternion,
    planar_quaternion_from_pose,
    pose_from_planar_quaternion,
    quaternion_from_axis_angle,
    quaternion_from_matrix,
    rotation_translation_from_dual_quaternion,
)

rng = np.random.default_rng(7)


def hamilton(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Reference product, scalar last: (a4 b_v + b4 a_v + a_v x b_v, a4 b4 - a_v . b_v)."""
    av, aw, bv, bw = a[:3], a[3], b[:3], b[3]
    return np.concatenate([aw * bv + bw * av + np.cross(av, bv), [aw * bw - av @ bv]])


def unit_quaternions(n: int) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_quaternion_gplus_and_hminus_are_the_hamilton_product() -> None:
    for g, h in zip(unit_quaternions(5), unit_quaternions(5)):
        ref = hamilton(g, h)
        assert np.allclose(QUATERNION.gplus(g) @ h, ref)
        assert np.allclose(QUATERNION.hminus(h) @ g, ref)


def test_left_and_right_products_commute() -> None:
    g, h, x = unit_quaternions(3)
    G, H = QUATERNION.gplus(g), QUATERNION.hminus(h)
    assert np.allclose(G @ H, H @ G)
    assert np.allclose(G @ H @ x, hamilton(hamilton(g, x), h))


def test_conjugate_inverts_unit_elements() -> None:
    q = unit_quaternions(1)[0]
    assert np.allclose(QUATERNION.mul(q, QUATERNION.conj(q)), [0, 0, 0, 1])
    dq = dual_quaternion_from_rotation_translation(q, rng.normal(size=3))
    assert np.allclose(DUAL_QUATERNION.mul(dq, DUAL_QUATERNION.conj(dq)), [0, 0, 0, 1, 0, 0, 0, 0])


def test_dual_quaternion_composes_like_homogeneous_matrices() -> None:
    def homogeneous(q: np.ndarray, d: np.ndarray) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = matrix_from_quaternion(q), d
        return T

    (q1, q2), (d1, d2) = unit_quaternions(2), rng.normal(size=(2, 3))
    prod = DUAL_QUATERNION.mul(dual_quaternion_from_rotation_translation(q1, d1),
                               dual_quaternion_from_rotation_translation(q2, d2))
    q, d = rotation_translation_from_dual_quaternion(prod)
    T = homogeneous(q1, d1) @ homogeneous(q2, d2)
    assert np.allclose(homogeneous(q, d), T)


def test_paper_eq2_dual_part() -> None:
    q, d = unit_quaternions(1)[0], rng.normal(size=3)
    dq = dual_quaternion_from_rotation_translation(q, d)
    q1, q2, q3, q4 = q
    dx, dy, dz = d
    eq2 = np.array([-dz * q2 + dy * q3 + dx * q4, dz * q1 - dx * q3 + dy * q4,
                    -dy * q1 + dx * q2 + dz * q4, -dx * q1 - dy * q2 - dz * q3]) / 2
    assert np.allclose(dq[4:], eq2)


def test_planar_quaternion_is_the_planar_dual_quaternion() -> None:
    x, y, t = 1.3, -0.4, 0.7
    q = planar_quaternion_from_pose(x, y, t)
    dq = dual_quaternion_from_rotation_translation(quaternion_from_axis_angle([0, 0, 1], t), [x, y, 0])
    assert np.allclose(q, dq[[4, 5, 2, 3]])
    assert np.allclose(dq[[0, 1, 6, 7]], 0)


def test_planar_product_composes_poses() -> None:
    a, b = (1.0, 2.0, 0.3), (-0.5, 0.7, -1.1)
    prod = PLANAR.mul(planar_quaternion_from_pose(*a), planar_quaternion_from_pose(*b))
    x, y, t = pose_from_planar_quaternion(prod)
    c, s = np.cos(a[2]), np.sin(a[2])
    assert np.allclose([x, y], [a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1]])
    assert np.isclose(np.cos(t), np.cos(a[2] + b[2])) and np.isclose(np.sin(t), np.sin(a[2] + b[2]))


@pytest.mark.parametrize("angle", [0.0, 0.5, 3.0, np.pi, 6.0])
def test_quaternion_matrix_round_trip(angle: float) -> None:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    q = quaternion_from_axis_angle(axis, angle)
    back = quaternion_from_matrix(matrix_from_quaternion(q))
    assert np.allclose(back, q) or np.allclose(back, -q)
