"""Spherical RR dyads and 4R linkages in the image space of quaternions (eqs. 8-11).

A dyad is ``D = g z(theta) x(alpha) z(phi) h`` (eq. 10) with the minimal frames

- ``g = z(lam) y(beta)``: it maps the link frame's z axis to the fixed axis
  ``s = (sin(beta) cos(lam), sin(beta) sin(lam), cos(beta))`` in the world;
- ``h = conj(z(lam') y(beta'))``: the moving axis in the moving frame is then
  ``w = (sin(beta') cos(lam'), sin(beta') sin(lam'), cos(beta'))``;

and the twist ``alpha`` (the angle between ``s`` and the moving axis in the world).  A
rotation of either frame about its joint axis is absorbed into ``theta`` or ``phi``, so the
five parameters ``(lam, beta, lam', beta', alpha)`` are minimal.  The paper's ``f = g`` and
``m = h`` quaternions are accepted and reported too.

A 4R is two such dyads on one moving body, ``(s1, w1, alpha1)`` the crank dyad and
``(s2, w2, alpha2)`` the follower dyad; its joint variable is the crank angle ``theta``.
Its link angles are the angles between consecutive (directed) joint axes: ground
``(s1, s2)``, crank ``alpha1``, coupler ``(w1, w2)`` and follower ``alpha2``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from solver.algebra import QUATERNION, matrix_from_quaternion
from solver.chains.bound_terms import Term
from solver.chains.kernels import DyadKernels
from solver.chains.protocol import ClosedChain, OpenChain, vector_text
from solver.chains.rotary import dprime, exact_kernels, loop_objective
from solver.chains.rotary.burmester import spherical_rr_dyads, spherical_rr_dyads_many
from solver.chains.rotary.dprime import rotary_dprime
from solver.chains.rotary.exact import spherical_rr_nearest
from solver.chains.rotary.loop_objective import rotary_4r_kernels
from solver.chains.spherical.bounds import axial_bound_terms
from solver.descent.compiled import descent_kernel, descent_warm_up
from solver.rotations import (
    SPHERICAL_FORMATS,
    Branch,
    Finite,
    SphericalLocation,
    Vec3,
    Vec4,
    check_quaternion,
    unit_vector,
)
from solver.shared import Array

RANDOM_START_FRACTION = 0.1
"""Share of spherical starts drawn uniformly at random instead of by the cone fit (the
family's ``random_start_fraction``).  bench/chains_bench.py compares: on the examples the
cone fit reaches the best more often than random starts (RR 50% vs 38%, 4R 88% vs 62% of
8 starts); a few random starts are kept for variety among a task's distinct solutions."""

PAPER_FORM_TOLERANCE = 1e-6
"""When a design gives both the axes and the paper's ``f``, ``m``, ``alpha``, they must agree
to this (unit vectors, radians)."""

GRASHOF_TOLERANCE = 1e-9
"""Radians: a linkage this close to the boundary of a rotatability condition is a change point."""

_EZ = np.array([0.0, 0.0, 1.0])


# -- the frames' rotation part, shared with the spatial family ----------------------------------
def zy_rotation(lam: float, beta: float) -> tuple[Array, Array]:
    """``z(lam) y(beta)`` and its derivatives, the rotation that takes ``e_z`` to the axis
    ``(sin b cos l, sin b sin l, cos b)``.

    Returns
    -------
    q : ndarray, shape (4,)
        ``(-sin(l/2) sin(b/2), cos(l/2) sin(b/2), sin(l/2) cos(b/2), cos(l/2) cos(b/2))``.
    dq : ndarray, shape (2, 4)
        ``dq/dlam`` and ``dq/dbeta``.
    """
    cl, sl = np.cos(lam / 2), np.sin(lam / 2)
    cb, sb = np.cos(beta / 2), np.sin(beta / 2)
    q = np.array([-sl * sb, cl * sb, sl * cb, cl * cb])
    dq = np.array([
        [-cl * sb, -sl * sb, cl * cb, -sl * cb],
        [-sl * cb, cl * cb, -sl * sb, -cl * sb],
    ]) / 2
    return q, dq


def direction_from_angles(lam: float, beta: float) -> Array:
    """The unit axis ``(sin b cos l, sin b sin l, cos b)``, shape (3,)."""
    return np.array([np.sin(beta) * np.cos(lam), np.sin(beta) * np.sin(lam), np.cos(beta)])


def angles_from_direction(s: Array) -> tuple[float, float]:
    """``(lam, beta)`` of a unit axis ``s`` of shape (3,); the inverse of
    :func:`direction_from_angles` with ``beta`` in ``[0, pi]``."""
    return float(np.arctan2(s[1], s[0])), float(np.arccos(np.clip(s[2], -1.0, 1.0)))


def rotate(q: Array, v: Array) -> Array:
    """``R(q) v`` for unit quaternions ``q`` (..., 4) and vectors ``v`` (..., 3)."""
    return np.einsum("...ij,...j->...i", matrix_from_quaternion(q), v)


def random_direction(rng: np.random.Generator) -> Array:
    """A unit vector uniform on the sphere, shape (3,)."""
    v = rng.normal(size=3)
    return v / max(float(np.linalg.norm(v)), 1e-300)


def cone_fit(v: Array) -> tuple[Array, float]:
    """The axis ``s`` whose angles to the unit vectors ``v`` (N, 3) are most nearly constant.

    ``s . v_i = cos(alpha)`` for all ``i`` is a plane ``s . x = const`` through the points
    ``v_i``; its least-squares normal is the eigenvector of the smallest eigenvalue of their
    covariance.  ``alpha`` is the mean angle, in ``[0, pi]``.

    Returns
    -------
    s : ndarray, shape (3,)
    alpha : float
    """
    centred = v - v.mean(0)
    _, vecs = np.linalg.eigh(centred.T @ centred)
    s = vecs[:, 0]
    alpha = float(np.arccos(np.clip((v @ s).mean(), -1.0, 1.0)))
    return s, alpha


def cone_problem(s: Array, w: Array, R: Array) -> tuple[Callable, Callable, Callable]:
    """The least squares of :func:`refine_cone` in ``u`` (5,): each axis moved in its tangent
    plane, ``s + E_s^T u[0:2]`` and ``w + E_w^T u[2:4]`` normalised, and the twist ``u[4]``.

    Returns ``axes(u) -> (s', w')``, ``residual(u) -> (N,)``, ``r_n = s' . R_n w' - cos(u4)``,
    and its Jacobian ``jacobian(u) -> (N, 5)``: with ``d(a/|a|) = (I - a' a'^T) da / |a|``,
    ``dr_n/du[0:2] = ((I - s' s'^T) E_s^T / |.|)^T R_n w'``, likewise for ``w'``, and
    ``dr_n/du4 = sin(u4)``.
    """
    Es, Ew = tangent_basis(s), tangent_basis(w)

    def axes(u: Array) -> tuple[Array, Array]:
        a, b = s + u[0:2] @ Es, w + u[2:4] @ Ew
        return a / np.linalg.norm(a), b / np.linalg.norm(b)

    def residual(u: Array) -> Array:
        a, b = axes(u)
        return np.einsum("i,nij,j->n", a, R, b) - np.cos(u[4])

    def jacobian(u: Array) -> Array:
        a, b = axes(u)
        da = (Es - np.outer(Es @ a, a)) / np.linalg.norm(s + u[0:2] @ Es)  # (2, 3)
        db = (Ew - np.outer(Ew @ b, b)) / np.linalg.norm(w + u[2:4] @ Ew)
        Rb, aR = R @ b, np.einsum("i,nij->nj", a, R)  # (N, 3) each
        return np.column_stack([Rb @ da.T, aR @ db.T, np.full(len(R), np.sin(u[4]))])

    return axes, residual, jacobian


def refine_cone(s: Array, w: Array, alpha: float, R: Array, max_evaluations: int = 60) -> tuple[Array, Array, float]:
    """Least-squares refinement of an RR dyad's axes on the rotations alone.

    Minimises ``sum_i (s . R_i w - cos(alpha))^2`` over both axes and the twist (the
    constraint of a spherical RR dyad, and the real part of a CC's), with each axis moved in
    its tangent plane so that no direction is a coordinate pole.

    Parameters
    ----------
    s, w : ndarray, shape (3,)
        Unit fixed axis (world) and moving axis (moving frame) to start from.
    alpha : float
    R : ndarray, shape (N, 3, 3)
        The task's rotation matrices.

    Returns
    -------
    s, w : ndarray, shape (3,)
    alpha : float
        In ``[0, pi]``.
    """
    from scipy.optimize import least_squares  # spatial starts only

    axes, residual, jacobian = cone_problem(s, w, R)
    # MINPACK's Levenberg-Marquardt: on 40 cone fits of the CC example it reached the same
    # or a lower cost than the trust-region default every time, in a third of the time.  It
    # needs as many residuals as unknowns (a synthesis has five locations at least).
    fit = least_squares(residual, np.array([0.0, 0.0, 0.0, 0.0, alpha]), jac=jacobian,
                        max_nfev=max_evaluations, method="lm" if len(R) >= 5 else "trf")
    a, b = axes(fit.x)
    return a, b, float(np.arccos(np.clip(np.cos(fit.x[4]), -1.0, 1.0)))


def tangent_basis(s: Array) -> Array:
    """Two orthonormal vectors normal to the unit vector ``s``, shape (2, 3)."""
    e1 = np.cross(s, [1.0, 0.0, 0.0] if abs(s[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return np.array([e1, np.cross(s, e1)])


def unit_quaternions(D: Array) -> Array:
    """The rotation parts (N, 4) of image points ``D`` (N, >= 4), normalised."""
    q = D[:, :4]
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def scalar_positive(q: Array) -> Array:
    """Unit quaternions (N, 4) with the sign that makes their scalar part non-negative."""
    return q * np.where(q[:, 3:4] < 0, -1.0, 1.0)


def axial_joint_labels(kind: str, closed: bool) -> tuple[list[str], list[tuple[str, str]]]:
    """Names of the joints of axial chains (``kind`` "axis" or "line") and the links between them."""
    names: list[str] = []
    links: list[tuple[str, str]] = []
    for sfx in dyad_suffixes(closed):
        names += [f"fixed_{kind}{sfx}", f"moving_{kind}{sfx}"]
        links.append((f"fixed_{kind}{sfx}", f"moving_{kind}{sfx}"))
    if closed:
        links += [(f"moving_{kind}_1", f"moving_{kind}_2"), (f"fixed_{kind}_2", f"fixed_{kind}_1")]
    return names, links


def dyad_suffixes(closed: bool) -> list[str]:
    """What a closed chain's joint names end with per dyad (``_1``, ``_2``); nothing for a dyad."""
    return ["_1", "_2"] if closed else [""]


def twist_deg(alpha: float) -> float:
    """A twist angle in degrees, wrapped to ``(-180, 180]`` (``alpha + 2 pi`` only flips the
    sign of ``d'``, which the sign-blind distance ignores)."""
    deg = float(np.degrees(alpha)) % 360.0
    return deg - 360.0 if deg > 180.0 else deg


def axis_angle_deg(u: Array, v: Array) -> float:
    """The angle between two unit vectors, degrees in ``[0, 180]`` (atan2: exact near 0)."""
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(u, v)), float(u @ v))))


def spherical_grashof_class(ground: float, crank: float, coupler: float, follower: float) -> str:
    """Grashof class of a spherical four-bar from its link angles (radians, in ``[0, pi]``).

    Joint ``J`` between links ``x`` and ``y`` turns fully exactly when the diagonal it sweeps
    between the two far axes, the arc ``[|x - y|, min(x + y, 2 pi - x - y)]``, stays inside
    the arc over which the other two links ``u``, ``v`` can close a triangle,
    ``[|u - v|, min(u + v, 2 pi - u - v)]``.  The class is named, as in the planar case, by
    which joints turn fully: those at both ends of the crank (``crank-rocker``), the ground
    (``double-crank``), the follower (``rocker-crank``) or the coupler (``double-rocker``);
    none is a ``triple-rocker``; a linkage on the boundary of a condition is a
    ``change-point``.

    Notes
    -----
    Reversing a joint axis replaces the two link angles at that joint by their supplements
    and changes nothing else, so any even number of link angles above ``pi/2`` can be mapped
    into ``(0, pi/2]``.  When that reaches all four, no pair sum exceeds ``pi`` and the
    conditions above are the planar ones: the class equals
    :func:`solver.chains.planar.grashof_class` of the mapped angles (a test asserts this).
    With an odd number of obtuse links one stays above ``pi/2``, and the planar rule applied
    to the mapped angles misnames about 4% of random linkages, so the exact conditions are
    used throughout.  The conditions are invariant under axis reversal, so the class does
    not depend on how the axes are directed.
    """
    links = {"ground": ground, "crank": crank, "coupler": coupler, "follower": follower}

    def sweep(x: float, y: float) -> tuple[float, float]:
        return abs(x - y), min(x + y, 2 * np.pi - x - y)

    # joint: the two links that meet there, then the other two
    joints = {
        "O": ("ground", "crank", "coupler", "follower"),
        "A": ("crank", "coupler", "ground", "follower"),
        "B": ("coupler", "follower", "ground", "crank"),
        "C": ("follower", "ground", "crank", "coupler"),
    }
    margins = {}
    for joint, (x, y, u, v) in joints.items():
        lo, hi = sweep(links[x], links[y])
        closing_lo, closing_hi = sweep(links[u], links[v])
        margins[joint] = min(lo - closing_lo, closing_hi - hi)
    if min(abs(m) for m in margins.values()) <= GRASHOF_TOLERANCE:
        return "change-point"
    turning = "".join(j for j in "OABC" if margins[j] > 0)
    return {"OA": "crank-rocker", "OC": "double-crank", "BC": "rocker-crank",
            "AB": "double-rocker", "": "triple-rocker"}.get(turning, f"joints {turning} turn fully")


# -- design models --------------------------------------------------------------------------------
class SphericalRRDesign(BaseModel):
    """A spherical RR dyad: ``fixed_axis`` (world), ``moving_axis`` (moving frame) and the
    twist ``alpha_deg`` between them; or the paper's quaternions ``f``, ``m`` ([x, y, z, w])
    and ``alpha`` (radians) of eq. (9), ``D = f z(theta) x(alpha) z(phi) m``.

    Axes of any non-zero length are normalised; their sense goes with the twist (reversing
    one axis is the same dyad with ``180 - alpha_deg``).  When both forms are given (a
    reported design fed back), they must describe the same dyad.
    """

    model_config = ConfigDict(extra="ignore")
    fixed_axis: Vec3 | None = Field(None, description="Fixed joint axis, world frame (normalised).")
    moving_axis: Vec3 | None = Field(None, description="Moving joint axis, moving frame (normalised).")
    alpha_deg: Finite | None = Field(None, description="Twist: the angle between the axes, degrees.")
    f: Vec4 | None = Field(None, description="Paper eq. (9): fixed frame quaternion [x, y, z, w].")
    m: Vec4 | None = Field(None, description="Paper eq. (9): moving frame quaternion [x, y, z, w].")
    alpha: Finite | None = Field(None, description="Paper eq. (9): twist in radians.")

    @model_validator(mode="after")
    def _complete(self) -> SphericalRRDesign:
        axes = [self.fixed_axis, self.moving_axis, self.alpha_deg]
        paper = [self.f, self.m, self.alpha]
        axes_given = all(v is not None for v in axes)
        paper_given = all(v is not None for v in paper)
        if not axes_given and not paper_given:
            raise ValueError("give fixed_axis, moving_axis and alpha_deg (or the paper's f, m and alpha)")
        if axes_given:
            unit_vector(self.fixed_axis, "fixed_axis")
            unit_vector(self.moving_axis, "moving_axis")
        # paper_given and axes_given again, spelled out so that a type checker sees the fields set
        if self.f is not None and self.m is not None and self.alpha is not None:
            s, w, alpha = _axes_from_paper(self.f, self.m, self.alpha)
            if self.fixed_axis is not None and self.moving_axis is not None and self.alpha_deg is not None:
                agree = (
                    np.abs(s - unit_vector(self.fixed_axis)).max() <= PAPER_FORM_TOLERANCE
                    and np.abs(w - unit_vector(self.moving_axis)).max() <= PAPER_FORM_TOLERANCE
                    and abs(np.radians(self.alpha_deg) - alpha) <= PAPER_FORM_TOLERANCE
                )
                if not agree:
                    raise ValueError(
                        "f, m, alpha and fixed_axis, moving_axis, alpha_deg describe different "
                        "dyads: give one form"
                    )
        return self

    def axes(self) -> tuple[Array, Array, float]:
        """``(s, w, alpha)``: unit fixed axis (world), unit moving axis (moving frame), radians."""
        if self.fixed_axis is not None and self.moving_axis is not None and self.alpha_deg is not None:
            return (unit_vector(self.fixed_axis), unit_vector(self.moving_axis),
                    float(np.radians(self.alpha_deg)))
        return _axes_from_paper(self.f, self.m, self.alpha)  # type: ignore[arg-type]  # _complete: f, m, alpha set


def _axes_from_paper(f: list[float], m: list[float], alpha: float) -> tuple[Array, Array, float]:
    """Axes of the paper's ``D = f z x(alpha) z m``: ``s = R(f) e_z``, ``w = R(m)^T e_z``."""
    fq, mq = check_quaternion(f, "f"), check_quaternion(m, "m")
    return rotate(fq, _EZ), rotate(QUATERNION.conj(mq), _EZ), float(alpha)


class Spherical4RDesign(BaseModel):
    """A spherical 4R: the crank dyad (``fixed_axis_1``, ``moving_axis_1``,
    ``crank_alpha_deg``), the follower dyad (``fixed_axis_2``, ``moving_axis_2``,
    ``follower_alpha_deg``) and the assembly ``branch`` (+1 or -1).  Fixed axes are in the
    world, moving axes in the moving frame; all are normalised."""

    model_config = ConfigDict(extra="ignore")
    fixed_axis_1: Vec3 = Field(description="Crank's fixed axis, world frame.")
    moving_axis_1: Vec3 = Field(description="Crank's moving axis, moving frame.")
    crank_alpha_deg: Finite = Field(description="Crank link angle (twist), degrees.")
    fixed_axis_2: Vec3 = Field(description="Follower's fixed axis, world frame.")
    moving_axis_2: Vec3 = Field(description="Follower's moving axis, moving frame.")
    follower_alpha_deg: Finite = Field(description="Follower link angle (twist), degrees.")
    branch: Branch = Field(1, description="Assembly branch of the loop closure.")

    @model_validator(mode="after")
    def _nonzero(self) -> Spherical4RDesign:
        for name in ("fixed_axis_1", "moving_axis_1", "fixed_axis_2", "moving_axis_2"):
            unit_vector(getattr(self, name), name)
        return self

    def dyads(self) -> list[tuple[Array, Array, float]]:
        """``[(s1, w1, alpha1), (s2, w2, alpha2)]`` with unit axes and radians."""
        return [
            (unit_vector(self.fixed_axis_1), unit_vector(self.moving_axis_1),
             float(np.radians(self.crank_alpha_deg))),
            (unit_vector(self.fixed_axis_2), unit_vector(self.moving_axis_2),
             float(np.radians(self.follower_alpha_deg))),
        ]


# -- the family -----------------------------------------------------------------------------------
class SphericalFamily:
    """Spherical geometry: the numerics of the chain protocol and the readable designs.

    A dyad's parameters are ``(lam, beta, lam', beta', alpha)``, all angles in radians.
    """

    name = "spherical"
    algebra = QUATERNION
    m = 1
    n_frame = 2
    n_link = 1
    link_P = np.diag([1.0, 1.0, 0.0, 0.0])[None]  # e1^2 + e2^2 = sin^2(alpha/2)
    length_params = np.zeros(5, dtype=bool)
    location_model: type[BaseModel] = SphericalLocation
    location_formats = SPHERICAL_FORMATS
    indicatrix = None  # closed-chain starts are two dyads fitted alone (see multistart)
    joint_names = ("theta_deg", "phi_deg")
    random_start_fraction = RANDOM_START_FRACTION

    def from_spherical(self, params: Array, q: Array) -> None:
        """Nothing: the family has no :attr:`indicatrix` to start from."""
        return None

    # -- numerics ---------------------------------------------------------------------------
    def frame_fixed(self, p: Array) -> tuple[Array, Array]:
        """``g = z(lam) y(beta)``, shape (4,), and ``dg/d(lam, beta)``, shape (2, 4)."""
        return zy_rotation(p[0], p[1])

    def frame_moving(self, p: Array) -> tuple[Array, Array]:
        """``h = conj(z(lam') y(beta'))``, shape (4,), and its derivatives, shape (2, 4)."""
        q, dq = zy_rotation(p[0], p[1])
        return QUATERNION.conj(q), QUATERNION.conj(dq)

    def link_factors(self, link: Array) -> tuple[float, float, float, float]:
        """``(L1, L2, dL1, dL2)`` of :func:`solver.chains.rotary.dprime.rotary_dprime`:
        ``(sin(alpha/2), cos(alpha/2))``."""
        s, c = float(np.sin(link[0] / 2)), float(np.cos(link[0] / 2))
        return s, c, c / 2, -s / 2

    def dprime(self, x: Array, link: Array, order: int) -> tuple[Array, ...]:
        """``d' = z(theta) x(alpha) z(phi)``."""
        return rotary_dprime(x, self.link_factors(link), order)

    def link_value(self, link: Array) -> tuple[Array, Array]:
        """``c = sin^2(alpha/2)`` and ``dc/dalpha = sin(alpha)/2``."""
        return np.array([np.sin(link[0] / 2) ** 2]), np.array([[np.sin(link[0]) / 2]])

    # -- task -------------------------------------------------------------------------------
    def image_points(self, locations: list[SphericalLocation], length: float) -> Array:
        """Unit quaternions of the locations, shape (N, 4); rotations have no length."""
        return np.array([loc.rotation for loc in locations], dtype=float).reshape(-1, 4)

    def auto_length(self, q: Array) -> float:
        """Spherical tasks have no translations: the characteristic length is 1."""
        return 1.0

    def origins(self, q: Array) -> Array | None:
        return None

    def world_shift(self, c: Array) -> Array:
        raise NotImplementedError("spherical tasks have no translations to centre")

    def shift_dyad(self, p_dyad: Array, c: Array) -> Array:
        raise NotImplementedError("spherical tasks have no translations to centre")

    seed_sources = ("exact",)

    def seed_dyads(self, source: str, q: Array, locations: list[int]) -> list[Array]:
        return self.exact_dyads(q[locations])

    def seed_dyads_many(self, source: str, q: Array, subsets: list[list[int]]) -> list[list[Array]]:
        """:meth:`seed_dyads` of each of ``subsets``, solved together
        (:func:`solver.chains.rotary.burmester.spherical_rr_dyads_many`)."""
        if (type(self).seed_dyads is not SphericalFamily.seed_dyads
                or type(self).exact_dyads is not SphericalFamily.exact_dyads or not subsets):
            return [self.seed_dyads(source, q, s) for s in subsets]
        R = matrix_from_quaternion(q[subsets][..., :4].reshape(-1, 4)).reshape(len(subsets), -1, 3, 3)
        return [[self.dyad_params(s, w, alpha) for s, w, alpha in dyads] for dyads in spherical_rr_dyads_many(R)]

    def exact_dyads(self, q: Array) -> list[Array]:
        """The real dyads through five rotations ``q`` (5, 4) exactly, at most six
        (:func:`solver.chains.rotary.burmester.spherical_rr_dyads`), as parameters (5,)."""
        return [self.dyad_params(s, w, alpha) for s, w, alpha in spherical_rr_dyads(matrix_from_quaternion(q[:, :4]))]

    def bound_fields(self, closed: bool) -> tuple[str, ...]:
        return ("fixed_axis", "moving_axis", "twist_deg") + (("min_transmission_angle_deg",) if closed else ())

    def bound_terms(self, task: Any, bounds: Any, names: tuple[str, ...]) -> list[tuple[str, Term]]:
        return axial_bound_terms(task, bounds, names, crank=True)

    def sample_dyad(self, rng: np.random.Generator, q: Array) -> Array:
        """A start ``(lam, beta, lam', beta', alpha)`` (5,) by a cone fit, or at random.

        A share :attr:`random_start_fraction` of starts draws both axes and the twist
        uniformly; the others fit a cone (:meth:`sample_axes`).
        """
        s, w, alpha = self.sample_axes(rng, q, rng.uniform() < self.random_start_fraction)
        return self.dyad_params(s, w, alpha)

    def sample_axes(self, rng: np.random.Generator, q: Array, random: bool,
                    refine: bool = False) -> tuple[Array, Array, float]:
        """Axes ``s`` (world), ``w`` (moving frame) and twist of a start for the rotations
        ``q[:, :4]`` (N, 4) (the spatial family passes its dual quaternions).

        Cone fit: a random moving axis ``w`` is carried by the task's N rotations; the fixed
        axis is the one whose angles to the N carried axes are most nearly constant
        (:func:`cone_fit`), and the twist is their mean angle.  With ``refine`` both axes
        then move to the nearest least-squares cone (:func:`refine_cone`).
        """
        w = random_direction(rng)
        if random:
            return random_direction(rng), w, float(rng.uniform(0.1, np.pi - 0.1))
        s, alpha = cone_fit(rotate(q[:, :4], w))
        if refine:
            return refine_cone(s, w, alpha, matrix_from_quaternion(q[:, :4]))
        return s, w, alpha

    # -- designs ----------------------------------------------------------------------------
    def joint_places(self, p_dyad: Array, D: Array) -> tuple[Array, Array]:
        """A dyad's fixed and moving axes (N, 3), unit vectors in the world, at image points
        ``D`` (N, 4): ``s`` and ``R(D) w``."""
        s, w, _ = self.dyad_axes(p_dyad)
        R = matrix_from_quaternion(D / np.linalg.norm(D, axis=-1, keepdims=True))
        return np.broadcast_to(s, (len(D), 3)).copy(), R @ w

    def side(self, a: Array, b: Array) -> Array:
        """The great-circle arc (N,) between axes ``a`` and ``b`` (N, 3), unit vectors
        (``atan2(|a x b|, a . b)``: accurate for short arcs too, where ``acos`` is not)."""
        a, b = np.broadcast_arrays(a, b)
        return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.einsum("ni,ni->n", a, b))

    def corner_cos(self, b: Array, c: Array, d: Array) -> Array:
        """The cosine of a spherical triangle's corner between arcs ``b`` and ``c``, opposite
        arc ``d`` (the law of cosines for sides): ``(cos d - cos b cos c) / (sin b sin c)``."""
        return (np.cos(d) - np.cos(b) * np.cos(c)) / np.maximum(np.sin(b) * np.sin(c), 1e-300)

    def dyad_params(self, s: Array, w: Array, alpha: float) -> Array:
        """``(lam, beta, lam', beta', alpha)`` of unit axes ``s`` (world), ``w`` (moving)."""
        return np.array([*angles_from_direction(s), *angles_from_direction(w), alpha])

    def dyad_axes(self, p: Array) -> tuple[Array, Array, float]:
        """Unit fixed axis (world), unit moving axis (moving frame) and twist of one dyad."""
        return direction_from_angles(p[0], p[1]), direction_from_angles(p[2], p[3]), float(p[4])

    # -- motion and pictures (solver.synthesis.motion, solver.plot) ---------------------------
    drawing = "sphere"

    def as_rotary(self) -> SphericalFamily:
        return self

    def frames(self, D: Array, length: float) -> tuple[Array, Array]:
        """Rotations (N, 3, 3) of image points ``D`` (N, 4), and zero translations (N, 3)."""
        return matrix_from_quaternion(unit_quaternions(D)), np.zeros((len(D), 3))

    def locations(self, D: Array, length: float) -> list[dict[str, Any]]:
        """Image points ``D`` (N, 4) as ``{quaternion}`` locations (scalar last, non-negative)."""
        return [{"quaternion": r.tolist()} for r in scalar_positive(unit_quaternions(D))]

    def joint_labels(self, closed: bool) -> tuple[list[str], list[tuple[str, str]]]:
        return axial_joint_labels("axis", closed)

    def joint_points(self, p_dyad: Array, D: Array, frames: tuple[Array, Array], length: float,
                     dyad: int, closed: bool) -> tuple[dict[str, Array], dict[str, Array]]:
        fixed, moving = self.joint_places(p_dyad, D)
        sfx = dyad_suffixes(closed)[dyad]
        return {f"fixed_axis{sfx}": fixed, f"moving_axis{sfx}": moving}, {}

    def comparable_links(self, links: dict[str, Any]) -> Array:
        """Link angles folded into [0, 90] degrees, which an axis reversal maps them to."""
        v = np.abs(np.array(list(links.values()), dtype=float))
        return np.minimum(v, 180.0 - v)

    def summary_lines(self, closed: bool, d: dict[str, Any]) -> list[str]:
        if not closed:
            return [f"fixed axis {vector_text(d['fixed_axis'])} (world), moving axis "
                    f"{vector_text(d['moving_axis'])} (moving frame), link angle {d['link_angle_deg']:.4g} deg"]
        return [f"fixed axes {vector_text(d['fixed_axis_1'])}, {vector_text(d['fixed_axis_2'])} (world); "
                f"moving axes {vector_text(d['moving_axis_1'])}, {vector_text(d['moving_axis_2'])} (moving frame)",
                "link angles: " + ", ".join(f"{k.removesuffix('_deg')} {v:.4g} deg" for k, v in d["links"].items())
                + f"; {d['grashof']}, branch {d['branch']:+d}"]

    def design_model(self, closed: bool) -> type[BaseModel]:
        return Spherical4RDesign if closed else SphericalRRDesign

    def params_from_design(self, design: Any, closed: bool, length: float) -> tuple[Array, int]:
        if not closed:
            return self.dyad_params(*design.axes()), 1
        return np.concatenate([self.dyad_params(*d) for d in design.dyads()]), int(design.branch)

    def design(self, params: Array, closed: bool, branch: int, length: float) -> dict[str, Any]:
        p = np.asarray(params, dtype=float)
        if not closed:
            s, w, alpha = self.dyad_axes(p)
            return {
                "fixed_axis": s.tolist(), "moving_axis": w.tolist(), "alpha_deg": twist_deg(alpha),
                "f": self.frame_fixed(p[0:2])[0].tolist(), "m": self.frame_moving(p[2:4])[0].tolist(),
                "alpha": float(np.radians(twist_deg(alpha))),
                "link_angle_deg": abs(twist_deg(alpha)),
            }
        (s1, w1, a1), (s2, w2, a2) = self.dyad_axes(p[:5]), self.dyad_axes(p[5:])
        links = {
            "ground_deg": axis_angle_deg(s1, s2), "crank_deg": abs(twist_deg(a1)),
            "coupler_deg": axis_angle_deg(w1, w2), "follower_deg": abs(twist_deg(a2)),
        }
        return {
            "fixed_axis_1": s1.tolist(), "moving_axis_1": w1.tolist(), "crank_alpha_deg": twist_deg(a1),
            "fixed_axis_2": s2.tolist(), "moving_axis_2": w2.tolist(), "follower_alpha_deg": twist_deg(a2),
            "branch": int(branch),
            "links": links,
            "grashof": spherical_grashof_class(*(np.radians(v) for v in links.values())),
        }


SPHERICAL_FAMILY = SphericalFamily()

_DESCENT = descent_kernel(exact_kernels.spherical_rr_loop_objective, "spherical_rr")

SPHERICAL_RR = OpenChain("spherical_rr", SPHERICAL_FAMILY, 0.002, exact=spherical_rr_nearest, kernels=DyadKernels(
    exact=exact_kernels.spherical_rr_exact,
    exact_in_loop=True,
    descent=_DESCENT,
    warm_up=(*exact_kernels.WARM_UP, *dprime.WARM_UP,
             descent_warm_up(_DESCENT, np.array([0.1, 0.2, 0.3, 0.4, 0.5]), np.array([[0.1, 0.2, 0.3, 0.9]]), 2)),
))
SPHERICAL_4R = ClosedChain("spherical_4r", SPHERICAL_FAMILY, SPHERICAL_RR, 0.012,
                           kernels=rotary_4r_kernels(SPHERICAL_FAMILY, loop_objective.spherical_4r_loop_objective,
                                                     "spherical_4r"))
