"""Spatial CC dyads and 4C linkages in the image space of dual quaternions (eqs. 2-7).

A dyad is ``D = g z(theta, d1) x(alpha, a) z(phi, c1) h`` (eq. 6) with the minimal frames

- ``g = R(lam, beta) T(px, py, 0)``: rotate by ``z(lam) y(beta)`` (the spherical family's
  frame), then translate along the rotated x and y axes.  The fixed line is the link frame's
  z axis: direction ``R e_z`` through ``R (px, py, 0)``, its point nearest the origin;
- ``h = conj(R(lam', beta') T(qx, qy, 0))``: the moving line in the moving frame is
  direction ``R' e_z`` through ``R' (qx, qy, 0)``;

and the dual link angle ``(alpha, a)``: the twist and the distance between the two lines
along their common normal.  Translations along and rotations about either line are absorbed
into ``(theta, d1)`` and ``(phi, c1)``, so the ten parameters
``(lam, beta, px, py, lam', beta', qx, qy, alpha, a)`` are minimal.  ``px, py, qx, qy, a``
(and the slides ``d1, c1``) are lengths, held internally in units of the characteristic
length.

A 4C is two such dyads on one moving body; its joint variables are the crank's
``(theta, d1)``, and the loop closure gives ``phi`` (real part) and ``c1`` (dual part).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from solver.algebra import (
    DUAL_QUATERNION,
    dual_quaternion_from_rotation_translation,
    matrix_from_quaternion,
    rotation_translation_from_dual_quaternion,
)
from solver.chains.bound_terms import Term
from solver.chains.kernels import DyadKernels
from solver.chains.protocol import ClosedChain, OpenChain, vector_text
from solver.chains.rotary.burmester import spherical_rr_dyads
from solver.chains.spatial import dprime, dyad_kernels
from solver.chains.spatial.dprime import spatial_dprime
from solver.chains.spatial.loop_objective import spatial_4c_kernels
from solver.chains.spherical.bounds import axial_bound_terms
from solver.chains.spherical.family import (
    SPHERICAL_4R,
    SPHERICAL_FAMILY,
    angles_from_direction,
    axial_joint_labels,
    axis_angle_deg,
    direction_from_angles,
    dyad_suffixes,
    random_direction,
    scalar_positive,
    spherical_grashof_class,
    tangent_basis,
    twist_deg,
    unit_quaternions,
    zy_rotation,
)
from solver.descent.compiled import descent_kernel, descent_warm_up
from solver.rotations import SPATIAL_FORMATS, Branch, Finite, SpatialLocation, Vec3, unit_vector
from solver.shared import Array

FAR_START = 20.0
"""A fitted start line farther than this many task spreads from the task is redrawn at random."""

_ZERO4 = np.zeros(4)


# -- lines ----------------------------------------------------------------------------------------
class Line(BaseModel):
    """A directed line: any ``point`` on it and a non-zero ``direction`` (normalised).

    The direction's sense goes with the dyad's twist, as a spherical axis's does."""

    model_config = ConfigDict(extra="ignore")
    point: Vec3 = Field(description="Any point on the line (a length).")
    direction: Vec3 = Field(description="Direction of the line (normalised; not zero).")

    @model_validator(mode="after")
    def _nonzero(self) -> Line:
        unit_vector(self.direction, "direction")
        return self

    def normalised(self) -> tuple[Array, Array]:
        """``(point nearest the origin, unit direction)``, each shape (3,)."""
        s = unit_vector(self.direction)
        p = np.asarray(self.point, dtype=float)
        return p - (p @ s) * s, s


def line_params(point: Array, s: Array) -> Array:
    """``(lam, beta, px, py)`` of the line through ``point`` with unit direction ``s``.

    ``(px, py, 0) = R^T p`` for the point ``p`` of the line nearest the origin, where
    ``R = z(lam) y(beta)`` takes ``e_z`` to ``s``.
    """
    lam, beta = angles_from_direction(s)
    p = point - (point @ s) * s
    R = matrix_from_quaternion(zy_rotation(lam, beta)[0])
    local = R.T @ p
    return np.array([lam, beta, local[0], local[1]])


def line_from_params(p: Array) -> tuple[Array, Array]:
    """``(point nearest the origin, unit direction)`` of frame parameters (4,)."""
    R = matrix_from_quaternion(zy_rotation(p[0], p[1])[0])
    return R @ np.array([p[2], p[3], 0.0]), direction_from_angles(p[0], p[1])


def dual_angle(p1: Array, s1: Array, p2: Array, s2: Array) -> tuple[float, float]:
    """Twist (degrees, ``[0, 180]``) and distance (``>= 0``) between two lines."""
    cross = np.cross(s1, s2)
    sin = float(np.linalg.norm(cross))
    if sin > 1e-12:
        dist = abs(float((p2 - p1) @ cross)) / sin
    else:  # parallel: the distance of p2 from line 1
        dist = float(np.linalg.norm(np.cross(p2 - p1, s1)))
    return axis_angle_deg(s1, s2), dist


# -- design models --------------------------------------------------------------------------------
class SpatialCCDesign(BaseModel):
    """A spatial CC dyad: ``fixed_line`` (world), ``moving_line`` (moving frame) and the dual
    angle between them, twist ``alpha_deg`` and distance ``a``."""

    model_config = ConfigDict(extra="ignore")
    fixed_line: Line = Field(description="Fixed joint's line, world frame.")
    moving_line: Line = Field(description="Moving joint's line, moving frame.")
    alpha_deg: Finite = Field(description="Twist of the dual link angle, degrees.")
    a: Finite = Field(description="Distance of the dual link angle (common normal length).")


class Spatial4CDesign(BaseModel):
    """A spatial 4C: the crank dyad (``fixed_line_1``, ``moving_line_1``, ``crank_alpha_deg``,
    ``crank_a``), the follower dyad (``fixed_line_2``, ``moving_line_2``,
    ``follower_alpha_deg``, ``follower_a``) and the assembly ``branch`` (+1 or -1)."""

    model_config = ConfigDict(extra="ignore")
    fixed_line_1: Line = Field(description="Crank's fixed line, world frame.")
    moving_line_1: Line = Field(description="Crank's moving line, moving frame.")
    crank_alpha_deg: Finite = Field(description="Crank twist, degrees.")
    crank_a: Finite = Field(description="Crank distance.")
    fixed_line_2: Line = Field(description="Follower's fixed line, world frame.")
    moving_line_2: Line = Field(description="Follower's moving line, moving frame.")
    follower_alpha_deg: Finite = Field(description="Follower twist, degrees.")
    follower_a: Finite = Field(description="Follower distance.")
    branch: Branch = Field(1, description="Assembly branch of the loop closure.")


# -- the family -----------------------------------------------------------------------------------
class SpatialFamily:
    """Spatial geometry: the numerics of the chain protocol and the readable designs.

    A dyad's parameters are ``(lam, beta, px, py, lam', beta', qx, qy, alpha, a)``.
    """

    name = "spatial"
    algebra = DUAL_QUATERNION
    m = 2
    n_frame = 4
    n_link = 2
    # Real part: e1^2 + e2^2 = sin^2(alpha/2); dual part, its derivative by transference:
    # 2 (e1 e5 + e2 e6) = (a/2) sin(alpha).
    link_P = np.zeros((2, 8, 8))
    link_P[0, 0, 0] = link_P[0, 1, 1] = 1.0
    link_P[1, 0, 4] = link_P[1, 4, 0] = link_P[1, 1, 5] = link_P[1, 5, 1] = 1.0
    length_params = np.array([False, False, True, True] * 2 + [False, True])
    location_model = SpatialLocation
    location_formats = SPATIAL_FORMATS
    joint_names = ("theta_deg", "d1", "phi_deg", "c1")
    # Random lines reached the best in none of 8 starts on the CC example (the cone fit with
    # least-squares lines in half of them; bench/chains_bench.py), so every start is fitted;
    # random lines remain the fallback where a fit fails.
    random_start_fraction = 0.0
    # A 4C's rotations are those of the spherical 4R of its line directions (its
    # indicatrix): its starts fit that 4R to the rotations first (see multistart).
    indicatrix: ClosedChain | None = SPHERICAL_4R

    # -- numerics ---------------------------------------------------------------------------
    def frame_fixed(self, p: Array) -> tuple[Array, Array]:
        """``g = R(lam, beta) T(px, py, 0)``, shape (8,), and ``dg/dp``, shape (4, 8).

        ``R = (z(lam) y(beta), 0)`` and ``T = ((0, 0, 0, 1), (px/2, py/2, 0, 0))``; the
        derivatives follow by the product rule.
        """
        r, dr = zy_rotation(p[0], p[1])
        R = np.concatenate([r, _ZERO4])
        T = dual_quaternion_from_rotation_translation(np.array([0.0, 0.0, 0.0, 1.0]),
                                                      np.array([p[2], p[3], 0.0]))
        dR = np.concatenate([dr, np.zeros((2, 4))], 1)  # (2, 8)
        dT = np.zeros((2, 8))
        dT[0, 4] = dT[1, 5] = 0.5
        mul = DUAL_QUATERNION.mul
        return mul(R, T), np.concatenate([mul(dR, T), mul(R, dT)], 0)

    def frame_moving(self, p: Array) -> tuple[Array, Array]:
        """``h = conj(R(lam', beta') T(qx, qy, 0))``, shape (8,), and ``dh/dp``, shape (4, 8)."""
        g, dg = self.frame_fixed(p)
        return DUAL_QUATERNION.conj(g), DUAL_QUATERNION.conj(dg)

    def dprime(self, x: Array, link: Array, order: int) -> tuple[Array, ...]:
        """``d' = z(theta, d1) x(alpha, a) z(phi, c1)`` by transference (``zxz.spatial_dprime``)."""
        return spatial_dprime(x, link, order)

    def link_value(self, link: Array) -> tuple[Array, Array]:
        """``c = (sin^2(alpha/2), (a/2) sin(alpha))`` and ``dc/d(alpha, a)``, (2,) and (2, 2)."""
        alpha, a = link[0], link[1]
        c = np.array([np.sin(alpha / 2) ** 2, a / 2 * np.sin(alpha)])
        dc = np.array([[np.sin(alpha) / 2, 0.0], [a / 2 * np.cos(alpha), np.sin(alpha) / 2]])
        return c, dc

    # -- task -------------------------------------------------------------------------------
    def image_points(self, locations: list[SpatialLocation], length: float) -> Array:
        """Dual quaternions of the locations, shape (N, 8), translations divided by length."""
        q = np.array([loc.rotation for loc in locations], dtype=float).reshape(-1, 4)
        t = np.array([loc.translation_vector for loc in locations], dtype=float).reshape(-1, 3)
        return dual_quaternion_from_rotation_translation(q, t / length)

    def auto_length(self, q: Array) -> float:
        """RMS distance of the translations from their centroid (``"auto"``), or 1 when the
        translations coincide (a spherical task posed as spatial has no length of its own)."""
        t = rotation_translation_from_dual_quaternion(q)[1]
        rms = float(np.sqrt(((t - t.mean(0)) ** 2).sum(1).mean()))
        return rms if rms > 1e-12 else 1.0

    def origins(self, q: Array) -> Array:
        return rotation_translation_from_dual_quaternion(q)[1]

    def world_shift(self, c: Array) -> Array:
        return dual_quaternion_from_rotation_translation(np.array([0.0, 0.0, 0.0, 1.0]), -np.asarray(c))

    def shift_dyad(self, p_dyad: Array, c: Array) -> Array:
        """The fixed line is the only world quantity of a dyad; a shift along it is taken up
        by the slide ``d1``."""
        point, s = line_from_params(p_dyad[0:4])
        out = np.array(p_dyad, dtype=float)
        out[0:4] = line_params(point - c, s)
        return out

    def bound_fields(self, closed: bool) -> tuple[str, ...]:
        return ("fixed_axis", "moving_axis", "twist_deg")

    def bound_terms(self, task: Any, bounds: Any, names: tuple[str, ...]) -> list[tuple[str, Term]]:
        return axial_bound_terms(task, bounds, names, crank=False)

    seed_sources = ("exact",)

    def seed_dyads(self, source: str, q: Array, locations: list[int]) -> list[Array]:
        """CC dyads (10,) by the principle of transference: the spherical RR dyads through the
        five ``locations``' rotations exactly, each with its lines placed by all of ``q`` (N, 8).

        A CC dyad keeps the dual angle ``alpha^ = alpha + eps a`` between its fixed line
        ``S = (s, p_f x s)`` and its moving line, carried to ``V_i = (v_i, x_i x v_i)`` with
        ``v_i = R_i w`` and ``x_i = R_i p_m + t_i``: ``S . V_i = cos(alpha^) = cos(alpha)
        - eps a sin(alpha)``.  The real part, ``s . R_i w = cos(alpha)``, is a spherical RR
        dyad on the rotations alone, whose five-location solutions are exact
        (:meth:`SphericalFamily.exact_dyads`).  With the directions fixed the dual part,
        ``s . (x_i x v_i) + v_i . (p_f x s) = -a sin(alpha)``, is
        ``n_i . (R_i p_m + t_i - p_f) = a`` with ``n_i = s x v_i / sin(alpha)``: linear in
        the two lines' points (two unknowns each, normal to their directions; a point's
        component along its line is a slide of the joint, which the nearest points absorb)
        and the distance ``a``, one equation a location.  All N locations fix those five
        unknowns by least squares (:func:`fit_lines`), so a seed fits the whole task's
        translations however its five rotations were chosen; on an exact task the true
        dyad's directions are among the spherical solutions and its lines solve the system
        exactly.  Seeds whose lines :meth:`dyad_from_directions` cannot place are left out.
        """
        R = matrix_from_quaternion(unit_quaternions(q[locations, :4]))
        out = []
        for s, w, alpha in spherical_rr_dyads(R):
            dyad = self.dyad_from_directions(s, w, alpha, q)
            if dyad is not None:
                out.append(dyad)
        return out

    def sample_dyad(self, rng: np.random.Generator, q: Array) -> Array:
        """A start (10,): a cone fit for the directions, then both lines placed by least squares.

        The directions come from the spherical family's cone fit on the task's rotations
        (:meth:`SphericalFamily.sample_axes`): a random moving direction ``w``, the fixed
        direction ``s`` and twist that fit it best, then both directions refined to the
        least-squares cone (:func:`~solver.chains.spherical.refine_cone`).  The lines' points
        follow linearly: with
        ``n_i = s x v_i / |s x v_i|`` for the carried directions ``v_i = R_i w``, a CC dyad's
        moving line, through ``x_i = R_i p_m + t_i``, lies at the constant signed distance
        ``a = n_i . (x_i - p_f)`` from its fixed line, which is linear in the fixed point
        ``p_f`` (normal to ``s``), the moving point ``p_m`` (normal to ``w``) and ``a``: one
        least-squares solve (:func:`fit_lines`).  A share :attr:`random_start_fraction` of
        starts, and any fit that fails or lands far from the task, takes random lines through
        the task's region instead.
        """
        rot = q[:, :4]
        random = bool(rng.uniform() < self.random_start_fraction)
        # The lines' placement is sensitive to the directions: refine the cone first.
        s, w, alpha = SPHERICAL_FAMILY.sample_axes(rng, rot, random, refine=True)
        fitted = None if random else self.dyad_from_directions(s, w, alpha, q)
        if fitted is not None:
            return fitted
        rot, t = rotation_translation_from_dual_quaternion(q)
        R = matrix_from_quaternion(rot)
        center, spread = _centre_and_spread(t)
        if not random:
            s = random_direction(rng)
        p_f = center + rng.normal(0.0, spread, 3)
        # A moving-frame point whose world positions straddle the task's centre.
        p_m = rng.normal(0.0, spread, 3) + np.einsum("nji,nj->i", R, center - t) / len(t)
        a = float(rng.normal(0.0, spread))
        return np.concatenate([line_params(p_f, s), line_params(p_m, w), [alpha, a]])

    def dyad_from_directions(self, s: Array, w: Array, alpha: float, q: Array) -> Array | None:
        """The CC dyad (10,) with these directions whose lines fit the task ``q`` (N, 8) best.

        The lines are placed by :func:`fit_lines`; None when that fails or puts a line
        farther than :data:`FAR_START` task spreads from the task.
        """
        rot, t = rotation_translation_from_dual_quaternion(q)
        R = matrix_from_quaternion(rot)
        fitted = fit_lines(s, w, R, t)
        if fitted is None:
            return None
        p_f, p_m, a = fitted
        center, spread = _centre_and_spread(t)
        # The fixed line and the moving line's world positions must pass near the task.
        carried = np.einsum("nij,j->ni", R, p_m) + t
        if max(_line_distance(p_f, s, center), float(np.abs(carried - center).max())) > FAR_START * spread:
            return None
        return np.concatenate([line_params(p_f, s), line_params(p_m, w), [alpha, a]])

    def from_spherical(self, params: Array, q: Array) -> Array | None:
        """Spatial parameters from a spherical RR (5,) or 4R (10,) fitted to the rotations.

        A CC dyad's or 4C's rotations are those of the spherical chain of its line
        directions (its indicatrix), so a spherical fit to the task's rotations ``q[:, :4]``
        fixes every direction and twist; :meth:`dyad_from_directions` then places the lines.
        For a 4C the spherical 4R's branch is the 4C's.  None when a placement fails.
        """
        out = []
        for k in range(0, len(params), 5):
            s, w, alpha = SPHERICAL_FAMILY.dyad_axes(np.asarray(params[k : k + 5], dtype=float))
            # A spherical follower's twist enters only as sin^2(alpha/2), so its sign is
            # arbitrary; the lines' common normal s x v fixes the sense of a CC twist.
            alpha = abs(np.radians(twist_deg(alpha)))
            dyad = self.dyad_from_directions(s, w, alpha, q)
            if dyad is None:
                return None
            out.append(dyad)
        return np.concatenate(out)

    # -- designs ----------------------------------------------------------------------------
    # -- motion and pictures (solver.synthesis.motion, solver.plot) ---------------------------
    drawing = "space"

    def as_rotary(self) -> None:
        return None  # its joints slide too

    def frames(self, D: Array, length: float) -> tuple[Array, Array]:
        """Rotations (N, 3, 3) and translations (N, 3) of image points ``D`` (N, 8), in the task's units."""
        real, t = rotation_translation_from_dual_quaternion(D)
        return matrix_from_quaternion(unit_quaternions(real)), t * length

    def locations(self, D: Array, length: float) -> list[dict[str, Any]]:
        """Image points ``D`` (N, 8) as ``{quaternion, translation}`` locations."""
        _, t = rotation_translation_from_dual_quaternion(D)
        return [{"quaternion": r.tolist(), "translation": (v * length).tolist()}
                for r, v in zip(scalar_positive(unit_quaternions(D)), t)]

    def joint_labels(self, closed: bool) -> tuple[list[str], list[tuple[str, str]]]:
        return axial_joint_labels("line", closed)

    def joint_points(self, p_dyad: Array, D: Array, frames: tuple[Array, Array], length: float,
                     dyad: int, closed: bool) -> tuple[dict[str, Array], dict[str, Array]]:
        """The feet of the dyad's common normal on its fixed and moving lines, and the lines'
        directions, at the body's ``frames`` (:meth:`frames` of ``D``)."""
        R, t = frames
        sfx = dyad_suffixes(closed)[dyad]
        (pf, s), (pm, w) = line_from_params(p_dyad[0:4]), line_from_params(p_dyad[4:8])
        pm_world = t + R @ (pm * length)
        w_world = R @ w
        foot_f, foot_m = common_normal(np.broadcast_to(pf * length, t.shape), s, pm_world, w_world)
        points = {f"fixed_line{sfx}": foot_f, f"moving_line{sfx}": foot_m}
        directions = {f"fixed_line{sfx}": np.broadcast_to(s, t.shape).copy(), f"moving_line{sfx}": w_world}
        return points, directions

    def comparable_links(self, links: dict[str, Any]) -> None:
        return None  # its links pair a twist with a distance

    def summary_lines(self, closed: bool, d: dict[str, Any]) -> list[str]:
        if not closed:
            return [f"fixed line {_line_text(d['fixed_line'])} (world)",
                    f"moving line {_line_text(d['moving_line'])} (moving frame)",
                    f"link: twist {d['alpha_deg']:.4g} deg, distance {d['a']:.4g}"]
        return [f"fixed lines {_line_text(d['fixed_line_1'])}; {_line_text(d['fixed_line_2'])} (world)",
                f"moving lines {_line_text(d['moving_line_1'])}; {_line_text(d['moving_line_2'])} (moving frame)",
                "links (twist, distance): " + ", ".join(
                    f"{k} {v['alpha_deg']:.4g} deg {v['a']:.4g}" for k, v in d["links"].items())
                + f"; indicatrix {d['spherical_grashof']}, branch {d['branch']:+d}"]

    def design_model(self, closed: bool) -> type[BaseModel]:
        return Spatial4CDesign if closed else SpatialCCDesign

    def _dyad_params(self, fixed: Line, moving: Line, alpha_deg: float, a: float, length: float) -> Array:
        (pf, s), (pm, w) = fixed.normalised(), moving.normalised()
        return np.concatenate([line_params(pf / length, s), line_params(pm / length, w),
                               [np.radians(alpha_deg), a / length]])

    def params_from_design(self, design: Any, closed: bool, length: float) -> tuple[Array, int]:
        d = design
        if not closed:
            return self._dyad_params(d.fixed_line, d.moving_line, d.alpha_deg, d.a, length), 1
        return np.concatenate([
            self._dyad_params(d.fixed_line_1, d.moving_line_1, d.crank_alpha_deg, d.crank_a, length),
            self._dyad_params(d.fixed_line_2, d.moving_line_2, d.follower_alpha_deg, d.follower_a, length),
        ]), int(d.branch)

    def _lines(self, p: Array, length: float) -> tuple[tuple[Array, Array], tuple[Array, Array]]:
        (pf, s), (pm, w) = line_from_params(p[0:4]), line_from_params(p[4:8])
        return (pf * length, s), (pm * length, w)

    def design(self, params: Array, closed: bool, branch: int, length: float) -> dict[str, Any]:
        p = np.asarray(params, dtype=float)

        def line(pt: Array, d: Array) -> dict[str, list[float]]:
            return {"point": pt.tolist(), "direction": d.tolist()}

        if not closed:
            fixed, moving = self._lines(p, length)
            scaled = p * np.where(self.length_params, length, 1.0)
            return {
                "fixed_line": line(*fixed), "moving_line": line(*moving),
                "alpha_deg": twist_deg(p[8]), "a": float(p[9] * length),
                "f": self.frame_fixed(scaled[0:4])[0].tolist(),
                "m": self.frame_moving(scaled[4:8])[0].tolist(),
                "alpha": float(np.radians(twist_deg(p[8]))),
            }
        (f1, m1), (f2, m2) = self._lines(p[:10], length), self._lines(p[10:], length)
        links = {
            "ground": dual_angle(*f1, *f2), "crank": (abs(twist_deg(p[8])), abs(float(p[9] * length))),
            "coupler": dual_angle(*m1, *m2), "follower": (abs(twist_deg(p[18])), abs(float(p[19] * length))),
        }
        return {
            "fixed_line_1": line(*f1), "moving_line_1": line(*m1),
            "crank_alpha_deg": twist_deg(p[8]), "crank_a": float(p[9] * length),
            "fixed_line_2": line(*f2), "moving_line_2": line(*m2),
            "follower_alpha_deg": twist_deg(p[18]), "follower_a": float(p[19] * length),
            "branch": int(branch),
            "links": {name: {"alpha_deg": ang, "a": dist} for name, (ang, dist) in links.items()},
            # The rotations of a 4C are those of the spherical 4R of its line directions.
            "spherical_grashof": spherical_grashof_class(*(np.radians(v[0]) for v in links.values())),
        }


def common_normal(p1: Array, s1: Array, p2: Array, s2: Array) -> tuple[Array, Array]:
    """Feet (N, 3) of the common normal of lines ``p1 + u s1`` and ``p2 + v s2`` (rows)."""
    s1 = np.broadcast_to(s1, p1.shape)
    s2 = np.broadcast_to(s2, p2.shape)
    b = np.einsum("ni,ni->n", s1, s2)
    r = p2 - p1
    e, f = np.einsum("ni,ni->n", s1, r), np.einsum("ni,ni->n", s2, r)
    den = 1.0 - b * b
    parallel = den < 1e-12
    # Parallel lines have a normal at every height: take the one through p1.
    u = np.where(parallel, 0.0, (e - b * f) / np.where(parallel, 1.0, den))
    v = np.where(parallel, -f, (b * e - f) / np.where(parallel, 1.0, den))
    return p1 + u[:, None] * s1, p2 + v[:, None] * s2


def _line_text(line: dict[str, list[float]]) -> str:
    return f"through {vector_text(line['point'])} along {vector_text(line['direction'])}"


def _centre_and_spread(t: Array) -> tuple[Array, float]:
    """Centroid (3,) of translations (N, 3) and their RMS distance from it (at least 1e-3)."""
    center = t.mean(0)
    return center, max(float(np.sqrt(((t - center) ** 2).sum(1).mean())), 1e-3)


def _line_distance(p: Array, s: Array, x: Array) -> float:
    """Distance of the point ``x`` from the line through ``p`` with unit direction ``s``."""
    return float(np.linalg.norm(np.cross(x - p, s)))


def fit_lines(s: Array, w: Array, R: Array, t: Array) -> tuple[Array, Array, float] | None:
    """Least-squares points of a CC dyad's two lines, given their directions, or None.

    Parameters
    ----------
    s, w : ndarray, shape (3,)
        Unit directions of the fixed line (world) and the moving line (moving frame).
    R : ndarray, shape (N, 3, 3)
        The task's rotations.
    t : ndarray, shape (N, 3)
        The task's translations.

    Returns
    -------
    p_f : ndarray, shape (3,)
        The fixed line's point nearest the origin.
    p_m : ndarray, shape (3,)
        The moving line's point nearest the moving frame's origin.
    a : float
        The signed distance between the lines along ``s x v_i``.

    Notes
    -----
    ``n_i . (R_i p_m + t_i - p_f) = a`` for every location, with ``p_f = E u`` and
    ``p_m = F v`` in the planes normal to ``s`` and ``w``: ``N`` linear equations in the
    five unknowns ``(u, v, a)``.  None when a carried direction is parallel to ``s`` (no
    common normal) or the system is rank deficient (too little rotation in the task).
    """
    v = np.einsum("nij,j->ni", R, w)
    n = np.cross(s, v)
    norm = np.linalg.norm(n, axis=1)
    if norm.min() < 1e-6:
        return None
    n /= norm[:, None]
    E, F = tangent_basis(s), tangent_basis(w)
    Rn = np.einsum("nji,nj->ni", R, n)  # R_i^T n_i, so that n_i . R_i p_m = (R_i^T n_i) . p_m
    A = np.column_stack([-n @ E.T, Rn @ F.T, -np.ones(len(n))])
    sol, _, rank, sv = np.linalg.lstsq(A, -np.einsum("ni,ni->n", n, t), rcond=None)
    if rank < 5 or sv[-1] < 1e-8 * sv[0] or not np.all(np.isfinite(sol)):
        return None
    return sol[0:2] @ E, sol[2:4] @ F, float(sol[4])


SPATIAL_FAMILY = SpatialFamily()

_DESCENT = descent_kernel(dyad_kernels.spatial_cc_loop_objective, "spatial_cc")

SPATIAL_CC = OpenChain("spatial_cc", SPATIAL_FAMILY, 0.035, kernels=DyadKernels(
    warm=dyad_kernels.spatial_cc_warm_objective,
    refines=True,
    grid=dyad_kernels.spatial_cc_grid_distances,
    descent=_DESCENT,
    warm_up=(*dyad_kernels.WARM_UP, *dprime.WARM_UP,
             descent_warm_up(_DESCENT, np.linspace(0.1, 1.0, 10),
                             np.array([[0.1, 0.2, 0.3, 0.9, 0.0, 0.1, 0.2, 0.0]]), 4)),
))
SPATIAL_4C = ClosedChain("spatial_4c", SPATIAL_FAMILY, SPATIAL_CC, 0.073, kernels=spatial_4c_kernels())
