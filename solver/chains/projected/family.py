"""Planar chains under an approximately bi-invariant metric: planar displacements projected
onto the rotations of a sphere of radius ``R`` (after Larochelle and McCarthy, "Planar motion
synthesis using an approximate bi-invariant metric", ASME J. Mech. Des. 117(4), 1995).

The projection.  Lengths are in units of ``R`` (the task's characteristic length), so that
the plane is tangent to the unit sphere at its north pole ``e_z``.  A planar point ``t``
goes to the sphere point ``E(t) = (sin|t| t/|t|, cos|t|)`` (azimuthal-equidistant: as far
from the pole, in radians, as ``t`` is from the origin), and a planar displacement
``X = R(theta) x + t`` to the rotation

    ``P(t, theta) = Rot(e_z x t/|t|, |t|) z(theta)``,

which rolls the sphere so that the pole goes to ``E(t)``, after turning it by ``theta``
about the pole.  ``P`` is not a homomorphism, but it agrees with one to second order in
``|t|``: the planar quaternion ``(x/2, y/2, ...)`` is the contraction of the quaternion
``(-y/2, x/2, ...)`` as ``R`` grows.  The distance of two locations is the quaternion
distance of their projections, ``min |P1 -+ P2|``.  On SO(3) that distance is bi-invariant
(a unit quaternion's left and right products are orthogonal maps of R^4), so:

- a rotation of the world about the origin, ``(t, theta) -> (R(psi) t, theta + psi)``, is
  exactly ``P -> z(psi) P`` (``z(psi) Rot(n, r) z(-psi) = Rot(R(psi) n, r)``): no distance
  changes; the origin itself is the task's centroid (the frame is always ``"centred"``),
  so a moved world origin changes nothing either;
- moving the moving frame's origin by ``b`` takes ``(t, theta)`` to ``(t + R(theta) b,
  theta)``, whose projection differs from the isometric ``P(t, theta) P(b, 0)`` only by
  the non-homomorphism, a turn of order ``|t| |b| / R^2``.  The optimal objective's square
  root moves by at most the root-sum-square of those differences over the locations
  (:func:`moving_frame_bound`): a nearest distance is 1-Lipschitz in the location.

The chains.  A planar RR dyad ``T(u) z(theta) T(a e_x) z(phi) T(v)`` (eq. 14) goes, factor
by factor, to the spherical RR dyad ``P(u) z(theta) P(a e_x) z(phi) P(v)``: its fixed axis is
``E(u)``, its moving axis ``E(m)`` for the moving pivot ``m = -v``, and its twist ``a``
(``P(a e_x) = z(pi/2) x(a) z(-pi/2)``, the quarter turns taken up by the joints).  Since
``E`` is the spherical family's polar form of an axis, ``(lam, beta) = (atan2(u_y, u_x),
|u|)``, the solver works in the spherical chain's own parameters, with its exact nearest
points, seeds and compiled kernels; a 4R is two such dyads, a spherical 4R.  Designs,
locations and pictures cross to the plane at this family's boundary only.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import BaseModel

from solver.algebra import PLANAR, QUATERNION, planar_quaternion_from_pose, pose_from_planar_quaternion
from solver.chains.bound_terms import Term
from solver.chains.planar.family import PLANAR_FAMILY
from solver.chains.protocol import ClosedChain, OpenChain
from solver.chains.spherical.family import (
    SPHERICAL_4R,
    SPHERICAL_RR,
    SphericalFamily,
    angles_from_direction,
    direction_from_angles,
    unit_quaternions,
)
from solver.shared import Array


def tangent_rotations(t: Array, theta: Array) -> Array:
    """``P(t, theta)`` (N, 4), unit quaternions (vector first), of planar displacements with
    origins ``t`` (N, 2) in units of the radius and angles ``theta`` (N,)."""
    r = np.linalg.norm(t, axis=1)
    # sin(r/2) n with n = (-t_y, t_x, 0)/r, written as sinc so that t = 0 is the identity.
    k = 0.5 * np.sinc(r / (2 * np.pi))  # sin(r/2) / r
    roll = np.column_stack([-k * t[:, 1], k * t[:, 0], np.zeros(len(t)), np.cos(r / 2)])
    turn = np.column_stack([np.zeros((len(t), 2)), np.sin(theta / 2), np.cos(theta / 2)])
    return QUATERNION.mul(roll, turn)


def planar_displacements(Q: Array) -> tuple[Array, Array]:
    """The inverse of :func:`tangent_rotations`: origins (N, 2) and angles (N,) of unit
    quaternions ``Q`` (N, 4).

    The pole's image ``Q e_z = E(t)`` gives ``t`` (its polar angle is ``|t|``); the turn left
    after the roll, ``Rot(n, |t|)^-1 Q = z(theta)``, gives ``theta``.
    """
    Q = unit_quaternions(Q)
    x, y, z, w = Q.T
    pole = np.column_stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    r = np.arctan2(np.hypot(pole[:, 0], pole[:, 1]), pole[:, 2])
    lam = np.arctan2(pole[:, 1], pole[:, 0])
    t = r[:, None] * np.column_stack([np.cos(lam), np.sin(lam)])
    roll = tangent_rotations(t, np.zeros(len(t)))
    rest = QUATERNION.mul(QUATERNION.conj(roll), Q)
    return t, 2 * np.arctan2(rest[:, 2], rest[:, 3])


def sphere_params(planar: Array) -> Array:
    """Spherical dyad parameters ``(lam, beta, lam', beta', alpha)`` of planar ones
    ``(ux, uy, vx, vy, a)`` in units of the radius, dyad by dyad: ``E(u)``, ``E(-v)``, ``a``."""
    p = np.asarray(planar, dtype=float).reshape(-1, 5)
    m = -p[:, 2:4]
    return np.column_stack([np.arctan2(p[:, 1], p[:, 0]), np.hypot(p[:, 0], p[:, 1]),
                            np.arctan2(m[:, 1], m[:, 0]), np.hypot(m[:, 0], m[:, 1]), p[:, 4]]).ravel()


def planar_params(sphere: Array) -> Array:
    """The inverse of :func:`sphere_params`: ``u = beta (cos lam, sin lam)``, ``v = -beta'
    (cos lam', sin lam')``, ``a = alpha``; the same axes for any ``beta`` (a negative or
    wrapped polar angle names the same axis), so a spherical design maps back exactly."""
    p = np.asarray(sphere, dtype=float).reshape(-1, 5)
    return np.column_stack([p[:, 1] * np.cos(p[:, 0]), p[:, 1] * np.sin(p[:, 0]),
                            -p[:, 3] * np.cos(p[:, 2]), -p[:, 3] * np.sin(p[:, 2]), p[:, 4]]).ravel()


def project(q: Array) -> Array:
    """Planar quaternions (N, 4), translations in units of the radius -> ``P`` (N, 4)."""
    x, y, theta = pose_from_planar_quaternion(q)
    return tangent_rotations(np.column_stack([x, y]), theta)


def unproject(Q: Array) -> Array:
    """``P`` (N, 4) -> planar quaternions (N, 4) (:func:`planar_displacements`)."""
    t, theta = planar_displacements(Q)
    return planar_quaternion_from_pose(t[:, 0], t[:, 1], theta)


def moving_frame_bound(q: Array, b: Array) -> float:
    """How far the optimal ``sqrt(f)`` may move when the moving frame's origin moves by ``b``
    (2,) (units of the radius), for planar quaternions ``q`` (N, 4): the root-sum-square over
    the locations of ``min |P(q_i T(b)) -+ P(q_i) P(T(b))|``.

    ``P(q_i) P(T(b))`` is an isometric image of the task (a right product, which a design
    absorbs exactly into its moving axes), so the optimum over designs of ``sum_i d_i^2`` is
    the same for it as for ``P(q_i)``; each desired point then moves by the distance above,
    and a nearest distance moves no more than its point does (the triangle inequality), so
    the root of the optimal sum moves no more than the root-sum-square of those moves.
    """
    b = np.asarray(b, dtype=float)
    moved = project(PLANAR.mul(q, planar_quaternion_from_pose(b[0], b[1], 0.0)))
    iso = QUATERNION.mul(project(q), tangent_rotations(b[None], np.zeros(1)))
    gap = np.minimum(np.linalg.norm(moved - iso, axis=1), np.linalg.norm(moved + iso, axis=1))
    return float(np.sqrt((gap**2).sum()))


class ProjectedFamily(SphericalFamily):
    """Planar chains on the sphere: the spherical family's numerics and parameters, with
    planar locations, designs and pictures (module docstring).  The parameters'
    polar angles and twists are lengths in units of the radius."""

    name = "planar"
    length_params = np.array([False, True, False, True, True])
    location_model = PLANAR_FAMILY.location_model
    location_formats = PLANAR_FAMILY.location_formats
    drawing = PLANAR_FAMILY.drawing

    # -- task -------------------------------------------------------------------------------
    def image_points(self, locations: list[Any], length: float) -> Array:
        """``P`` (N, 4) of the locations, translations divided by the radius ``length``."""
        return project(PLANAR_FAMILY.image_points(locations, length))

    def project(self, q: Array) -> Array:
        """``P`` (N, 4) of planar quaternions (N, 4) (:func:`project`)."""
        return project(q)

    def auto_length(self, q: Array) -> float:
        """The ``"auto"`` radius of *planar* quaternions ``q`` (N, 4) made with length 1:
        ``24 L / pi`` for the largest distance ``L`` of a location's origin from their
        centroid, so that no location is projected farther than 7.5 degrees from the pole
        (Larochelle and McCarthy's choice of radius, as we read it; set
        ``characteristic_length`` to choose another)."""
        origin = PLANAR_FAMILY.origins(q)
        far = float(np.linalg.norm(origin - origin.mean(0), axis=1).max())
        return max(24.0 * far / np.pi, 1e-12)

    def origins(self, q: Array) -> Array:
        return planar_displacements(q)[0]

    def world_shift(self, c: Array) -> Array:
        raise NotImplementedError("the projected task is centred in the plane, before it is projected")

    def shift_dyad(self, p_dyad: Array, c: Array) -> Array:
        """The same planar dyad with the world origin moved to ``c`` (2,), in the plane."""
        return sphere_params(PLANAR_FAMILY.shift_dyad(planar_params(p_dyad), c))

    def bound_fields(self, closed: bool) -> tuple[str, ...]:
        return ()

    def bound_terms(self, task: Any, bounds: Any, names: tuple[str, ...]) -> list[tuple[str, Term]]:
        return []

    # -- designs, motion and pictures: the planar family's, through the maps -----------------
    def frames(self, D: Array, length: float) -> tuple[Array, Array]:
        return PLANAR_FAMILY.frames(unproject(D), length)

    def locations(self, D: Array, length: float) -> list[dict[str, Any]]:
        return PLANAR_FAMILY.locations(unproject(D), length)

    def joint_labels(self, closed: bool) -> tuple[list[str], list[tuple[str, str]]]:
        return PLANAR_FAMILY.joint_labels(closed)

    def joint_points(self, p_dyad: Array, D: Array, frames: tuple[Array, Array], length: float,
                     dyad: int, closed: bool) -> tuple[dict[str, Array], dict[str, Array]]:
        return PLANAR_FAMILY.joint_points(planar_params(p_dyad), unproject(D), frames, length, dyad, closed)

    def comparable_links(self, links: dict[str, Any]) -> Array:
        return PLANAR_FAMILY.comparable_links(links)

    def summary_lines(self, closed: bool, d: dict[str, Any]) -> list[str]:
        return PLANAR_FAMILY.summary_lines(closed, d)

    def design_model(self, closed: bool) -> type[BaseModel]:
        return PLANAR_FAMILY.design_model(closed)

    def params_from_design(self, design: Any, closed: bool, length: float) -> tuple[Array, int]:
        params, branch = PLANAR_FAMILY.params_from_design(design, closed, length)
        return sphere_params(params), branch

    def design(self, params: Array, closed: bool, branch: int, length: float) -> dict[str, Any]:
        """The planar design; a dyad's in its representation nearest the task (:func:`near_pole`)."""
        p = params if closed else near_pole(params)
        return PLANAR_FAMILY.design(planar_params(p), closed, branch, length)


def near_pole(p: Array) -> Array:
    """The spherical RR dyad ``(lam, beta, lam', beta', alpha)`` (5,) in its representation
    with both axes in the pole's hemisphere, where the task lies.

    ``(s, w, alpha)``, ``(-s, -w, alpha)``, ``(s, -w, pi - alpha)``, ``(-s, w, pi - alpha)``
    and ``(s, w, -alpha)`` are one dyad (the constraint ``s . R w = cos(alpha)`` and its
    joints' ranges), but map to different planar dyads: one with a pivot near the antipode
    is a planar dyad hundreds of radii long.  A 4R keeps its parameters, whose flips would
    relabel the loop closure's branches.
    """
    s, w = direction_from_angles(p[0], p[1]), direction_from_angles(p[2], p[3])
    alpha = abs(float(np.angle(np.exp(1j * p[4]))))
    flips = 0
    if s[2] < 0:
        s, flips = -s, flips + 1
    if w[2] < 0:
        w, flips = -w, flips + 1
    if flips % 2:
        alpha = np.pi - alpha
    return np.array([*angles_from_direction(s), *angles_from_direction(w), alpha])


PROJECTED_FAMILY = ProjectedFamily()

PROJECTED_RR = OpenChain("planar_rr", PROJECTED_FAMILY, SPHERICAL_RR.start_seconds, exact=SPHERICAL_RR.exact,
                         kernels=SPHERICAL_RR.kernels)
PROJECTED_4R = ClosedChain("planar_4r", PROJECTED_FAMILY, PROJECTED_RR, SPHERICAL_4R.start_seconds,
                           kernels=SPHERICAL_4R.kernels)
