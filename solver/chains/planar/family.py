"""Planar RR dyads and 4R linkages in the image space of planar quaternions (eqs. 12-18).

A dyad's parameters are the paper's ``(ux, uy, vx, vy, a)`` of eq. (14),
``D = x(ux) y(uy) z(theta) x(a) z(phi) x(vx) y(vy)``, so that ``g = (ux/2, uy/2, 0, 1)`` and
``h = (vx/2, vy/2, 0, 1)`` (docs/CONVENTIONS.md, item 2).  The fixed pivot is ``u`` in the world,
the moving pivot is ``-v`` in the moving frame, and the crank length is ``|a|``.

A 4R is two such dyads on one moving body, ``(u, v, a)`` the crank dyad and
``(u2, v2, b)`` the follower dyad: fixed pivots ``O = u`` and ``C = u2``, moving pivots
``A = -v`` and ``B = -v2`` in the moving frame.  Its joint variable is the crank angle
``theta`` measured from the world x axis.
"""

from __future__ import annotations

from typing import Annotated, Any, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from solver.algebra import PLANAR, planar_quaternion_from_pose, pose_from_planar_quaternion
from solver.chains.bound_terms import Term
from solver.chains.kernels import DyadKernels
from solver.chains.planar.bounds import planar_bound_terms
from solver.chains.protocol import ClosedChain, OpenChain, vector_text
from solver.chains.rotary import dprime, exact_kernels, loop_objective
from solver.chains.rotary.burmester import planar_algebraic_dyads, planar_rr_dyads, planar_rr_dyads_many
from solver.chains.rotary.dprime import rotary_dprime
from solver.chains.rotary.exact import planar_rr_nearest
from solver.chains.rotary.loop_objective import rotary_4r_kernels
from solver.descent.compiled import descent_kernel, descent_warm_up
from solver.rotations import Branch, Finite
from solver.shared import Array

Vec2 = Annotated[list[Finite], Field(min_length=2, max_length=2)]


class PlanarLocation(BaseModel):
    """A planar location: the moving frame's origin ``(x, y)`` and its angle in degrees."""

    model_config = ConfigDict(extra="forbid")
    x: Finite = Field(description="Moving frame origin, world x.")
    y: Finite = Field(description="Moving frame origin, world y.")
    theta_deg: Finite = Field(description="Moving frame angle, degrees.")


class PlanarRRDesign(BaseModel):
    """Eq. (14): fixed pivot ``u`` (world), ``v`` = minus the moving pivot (moving frame),
    crank length ``a``."""

    model_config = ConfigDict(extra="ignore")
    u: Vec2 = Field(description="Fixed pivot in the world frame (eq. 14).")
    v: Vec2 = Field(description="Minus the moving pivot, in the moving frame (eq. 14).")
    a: Finite = Field(description="Crank length (eq. 14); its sign only shifts theta by pi.")


class Planar4RDesign(BaseModel):
    """Fixed pivots ``O``, ``C`` (world), moving pivots ``A``, ``B`` (moving frame), crank
    ``a = |OA|``, follower ``b = |CB|``, and the assembly ``branch`` (+1 or -1)."""

    model_config = ConfigDict(extra="ignore")
    O: Vec2 = Field(description="Crank's fixed pivot, world frame.")
    A: Vec2 = Field(description="Crank's moving pivot, moving frame.")
    C: Vec2 = Field(description="Follower's fixed pivot, world frame.")
    B: Vec2 = Field(description="Follower's moving pivot, moving frame.")
    a: Finite = Field(description="Crank length |OA|.")
    b: Finite = Field(description="Follower length |CB|.")
    branch: Branch = Field(
        1, description="Assembly branch: the sign in phi = atan2(B, A) +/- acos(-C/rho).")


class PlanarFamily:
    """Planar geometry: the numerics of the chain protocol and the readable designs."""

    name = "planar"
    algebra = PLANAR
    m = 1
    n_frame = 2
    n_link = 1
    link_P = np.diag([1.0, 1.0, 0.0, 0.0])[None]  # e1^2 + e2^2 = (a/2)^2
    length_params = np.ones(5, dtype=bool)
    location_model = PlanarLocation
    location_formats: ClassVar[dict[str, Any]] = {"pose": {"x": "length", "y": "length", "theta_deg": "degrees"}}
    indicatrix = None  # closed-chain starts are two dyads fitted alone (see multistart)
    joint_names = ("theta_deg", "phi_deg")

    def from_spherical(self, params: Array, q: Array) -> None:
        """Nothing: the family has no :attr:`indicatrix` to start from."""
        return None

    # -- numerics ---------------------------------------------------------------------------
    def frame_fixed(self, p: Array) -> tuple[Array, Array]:
        return np.array([p[0] / 2, p[1] / 2, 0.0, 1.0]), np.array(
            [[0.5, 0.0, 0.0, 0.0], [0.0, 0.5, 0.0, 0.0]]
        )

    frame_moving = frame_fixed

    def link_factors(self, link: Array) -> tuple[float, float, float, float]:
        """``(L1, L2, dL1, dL2)`` of :func:`solver.chains.rotary.dprime.rotary_dprime`: ``(a/2, 1)``."""
        return float(link[0]) / 2, 1.0, 0.5, 0.0

    def dprime(self, x: Array, link: Array, order: int) -> tuple[Array, ...]:
        return rotary_dprime(x, self.link_factors(link), order)

    def link_value(self, link: Array) -> tuple[Array, Array]:
        return np.array([link[0] ** 2 / 4]), np.array([[link[0] / 2]])

    # -- task -------------------------------------------------------------------------------
    def image_points(self, locations: list[PlanarLocation], length: float) -> Array:
        """Planar quaternions of the locations, shape (N, 4), translations divided by length."""
        x = np.array([[loc.x, loc.y, np.radians(loc.theta_deg)] for loc in locations])
        return planar_quaternion_from_pose(x[:, 0] / length, x[:, 1] / length, x[:, 2])

    def auto_length(self, q: Array) -> float:
        """RMS distance of the locations' origins from their centroid (``"auto"`` length)."""
        origin, _ = self.poses(q)
        return max(float(np.sqrt(((origin - origin.mean(0)) ** 2).sum(1).mean())), 1e-12)

    def origins(self, q: Array) -> Array:
        return self.poses(q)[0]

    def world_shift(self, c: Array) -> Array:
        return planar_quaternion_from_pose(-c[0], -c[1], 0.0)

    def shift_dyad(self, p_dyad: Array, c: Array) -> Array:
        """The fixed pivot ``u`` is the only world quantity of a dyad."""
        out = np.array(p_dyad, dtype=float)
        out[0:2] -= c
        return out

    def poses(self, q: Array) -> tuple[Array, Array]:
        """Origins (N, 2) and rotation matrices (N, 2, 2) of planar quaternions."""
        s, c = q[:, 2], q[:, 3]
        R = np.stack([np.stack([c * c - s * s, -2 * s * c], -1),
                      np.stack([2 * s * c, c * c - s * s], -1)], -2)
        # [q1, q2] = 1/2 R(-t/2) origin, so origin = 2 R(t/2) [q1, q2].
        origin = 2 * np.stack([c * q[:, 0] - s * q[:, 1], s * q[:, 0] + c * q[:, 1]], -1)
        return origin, R

    seed_sources = ("exact", "algebraic")

    def seed_dyads(self, source: str, q: Array, locations: list[int]) -> list[Array]:
        return self.exact_dyads(q[locations]) if source == "exact" else self.algebraic_dyads(q[locations])

    def seed_dyads_many(self, source: str, q: Array, subsets: list[list[int]]) -> list[list[Array]]:
        """:meth:`seed_dyads` of each of ``subsets``; the exact ones of all five-location
        subsets solved together (:func:`solver.chains.rotary.burmester.planar_rr_dyads_many`).
        A subclass with seeds of its own (the slider families) loops over its :meth:`seed_dyads`."""
        if source != "exact" or type(self).seed_dyads is not PlanarFamily.seed_dyads or not subsets:
            return [self.seed_dyads(source, q, s) for s in subsets]
        origin, R = self.poses(q[subsets].reshape(-1, q.shape[1]))
        return planar_rr_dyads_many(origin.reshape(len(subsets), -1, 2), R.reshape(len(subsets), -1, 2, 2))

    def exact_dyads(self, q: Array) -> list[Array]:
        """The real dyads through five image points ``q`` (5, 4) exactly, at most four
        (:func:`solver.chains.rotary.burmester.planar_rr_dyads`), as parameters (5,) in ``q``'s units."""
        return planar_rr_dyads(*self.poses(q))

    def algebraic_dyads(self, q: Array) -> list[Array]:
        """The dyads of the pencil of constraint quadrics fitted to all image points ``q``
        (N, 4), at most four (:func:`solver.chains.rotary.burmester.planar_algebraic_dyads`)."""
        return planar_algebraic_dyads(*self.poses(q))

    def joint_places(self, p_dyad: Array, D: Array) -> tuple[Array, Array]:
        """World places (N, 2) of a dyad's fixed and moving pivots at image points ``D``
        (N, 4), in image units: ``u`` and ``origin + R (-v)``."""
        origin, R = self.poses(D)
        return np.broadcast_to(p_dyad[0:2], origin.shape).copy(), origin + R @ (-p_dyad[2:4])

    def side(self, a: Array, b: Array) -> Array:
        """The distance (N,) between joint places ``a`` and ``b`` (N, 2)."""
        return np.linalg.norm(a - b, axis=-1)

    def corner_cos(self, b: Array, c: Array, d: Array) -> Array:
        """The cosine of a triangle's corner between sides ``b`` and ``c``, opposite side
        ``d`` (the law of cosines): ``(b^2 + c^2 - d^2) / (2 b c)``."""
        return (b * b + c * c - d * d) / np.maximum(2 * b * c, 1e-300)

    def bound_fields(self, closed: bool) -> tuple[str, ...]:
        return ("fixed_pivot", "moving_pivot", "link_length") + (("min_transmission_angle_deg",) if closed else ())

    def bound_terms(self, task: Any, bounds: Any, names: tuple[str, ...]) -> list[tuple[str, Term]]:
        return planar_bound_terms(task, bounds, names)

    def sample_dyad(self, rng: np.random.Generator, q: Array) -> Array:
        """A start from a random circle point: a moving-frame point near the task is picked,
        and the circle fitted to its N world positions gives the fixed pivot and crank."""
        origin, R = self.poses(q)
        center = origin.mean(0)
        spread = max(float(np.sqrt(((origin - center) ** 2).sum(1).mean())), 1e-3)
        # A moving-frame point whose world positions straddle the task's centre.
        pivot_m = rng.normal(0.0, 1.5 * spread, 2) + np.einsum("nji,nj->i", R, center - origin) / len(q)
        pts = origin + np.einsum("nij,j->ni", R, pivot_m)
        A = np.column_stack([2 * pts, np.ones(len(pts))])
        sol, *_ = np.linalg.lstsq(A, (pts**2).sum(1), rcond=None)
        c0 = sol[:2]
        r = np.sqrt(max(sol[2] + c0 @ c0, (0.1 * spread) ** 2))
        if not np.all(np.isfinite(c0)) or np.linalg.norm(c0 - center) > 20 * spread:
            c0 = center + rng.normal(0.0, spread, 2)
            r = spread * rng.uniform(0.3, 1.5)
        return np.array([c0[0], c0[1], -pivot_m[0], -pivot_m[1], r])

    # -- designs ----------------------------------------------------------------------------
    # -- motion and pictures (solver.synthesis.motion, solver.plot) ---------------------------
    drawing = "plane"

    def as_rotary(self) -> PlanarFamily:
        return self

    def frames(self, D: Array, length: float) -> tuple[Array, Array]:
        """Rotations (N, 2, 2) and origins (N, 2) of image points ``D`` (N, 4), in the task's units."""
        x, y, theta = pose_from_planar_quaternion(D)
        c, s = np.cos(theta), np.sin(theta)
        R = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
        return R, np.stack([x, y], -1) * length

    def locations(self, D: Array, length: float) -> list[dict[str, Any]]:
        """Image points ``D`` (N, 4) as ``{x, y, theta_deg}`` locations, in the task's units."""
        x, y, theta = pose_from_planar_quaternion(D)
        deg = (np.degrees(theta) + 180.0) % 360.0 - 180.0
        return [{"x": float(a * length), "y": float(b * length), "theta_deg": float(c)}
                for a, b, c in zip(x, y, deg)]

    def joint_labels(self, closed: bool) -> tuple[list[str], list[tuple[str, str]]]:
        if closed:
            return ["O", "A", "B", "C"], [("O", "A"), ("A", "B"), ("B", "C"), ("C", "O")]
        return ["fixed_pivot", "moving_pivot"], [("fixed_pivot", "moving_pivot")]

    def joint_points(self, p_dyad: Array, D: Array, frames: tuple[Array, Array], length: float,
                     dyad: int, closed: bool) -> tuple[dict[str, Array], dict[str, Array]]:
        fixed, moving = self.joint_places(p_dyad, D)
        a, b = (("O", "A") if dyad == 0 else ("C", "B")) if closed else ("fixed_pivot", "moving_pivot")
        return {a: fixed * length, b: moving * length}, {}

    def comparable_links(self, links: dict[str, Any]) -> Array:
        return np.abs(np.array(list(links.values()), dtype=float))

    def summary_lines(self, closed: bool, d: dict[str, Any]) -> list[str]:
        if not closed:
            return [f"fixed pivot {vector_text(d['fixed_pivot'])} (world), moving pivot "
                    f"{vector_text(d['moving_pivot'])} (moving frame), crank length {d['crank_length']:.4g}"]
        return [f"fixed pivots O {vector_text(d['O'])}, C {vector_text(d['C'])} (world); moving pivots "
                f"A {vector_text(d['A'])}, B {vector_text(d['B'])} (moving frame)",
                "links: " + ", ".join(f"{k} {v:.4g}" for k, v in d["links"].items())
                + f"; {d['grashof']}, branch {d['branch']:+d}"]

    def design_model(self, closed: bool) -> type[BaseModel]:
        return Planar4RDesign if closed else PlanarRRDesign

    def params_from_design(self, design: Any, closed: bool, length: float) -> tuple[Array, int]:
        if not closed:
            p = np.array([*design.u, *design.v, design.a])
            return p / length, 1
        p = np.array([*design.O, *(-np.array(design.A)), design.a,
                      *design.C, *(-np.array(design.B)), design.b])
        return p / length, int(design.branch)

    def design(self, params: Array, closed: bool, branch: int, length: float) -> dict[str, Any]:
        p = np.asarray(params) * length
        if not closed:
            return {
                "u": p[0:2].tolist(), "v": p[2:4].tolist(), "a": float(p[4]),
                "fixed_pivot": p[0:2].tolist(), "moving_pivot": (-p[2:4]).tolist(),
                "crank_length": float(abs(p[4])),
            }
        O, A, a, C, B, b = p[0:2], -p[2:4], p[4], p[5:7], -p[7:9], p[9]
        ground, coupler = float(np.linalg.norm(C - O)), float(np.linalg.norm(A - B))
        return {
            "O": O.tolist(), "A": A.tolist(), "C": C.tolist(), "B": B.tolist(),
            "a": float(a), "b": float(b), "branch": int(branch),
            "links": {"ground": ground, "crank": float(abs(a)), "coupler": coupler,
                      "follower": float(abs(b))},
            "grashof": grashof_class(ground, abs(a), coupler, abs(b)),
        }


def grashof_class(ground: float, crank: float, coupler: float, follower: float) -> str:
    """Grashof class of a four-bar from its link lengths (or spherical link angles).

    ``s + l < p + q`` is Grashof, and the shortest link names the class; ``s + l > p + q`` is
    a non-Grashof triple rocker; equality is a change-point linkage.
    """
    lengths = {"ground": ground, "crank": crank, "coupler": coupler, "follower": follower}
    ordered = sorted(lengths.values())
    excess = ordered[0] + ordered[3] - ordered[1] - ordered[2]
    if abs(excess) <= 1e-9 * max(ordered[3], 1e-300):
        return "change-point"
    if excess > 0:
        return "triple-rocker"
    shortest = min(lengths, key=lengths.__getitem__)
    return {"ground": "double-crank", "crank": "crank-rocker",
            "follower": "rocker-crank", "coupler": "double-rocker"}[shortest]


PLANAR_FAMILY = PlanarFamily()

_DESCENT = descent_kernel(exact_kernels.planar_rr_loop_objective, "planar_rr")

PLANAR_RR = OpenChain("planar_rr", PLANAR_FAMILY, 0.002, exact=planar_rr_nearest, kernels=DyadKernels(
    exact=exact_kernels.planar_rr_exact,
    warm=exact_kernels.planar_rr_warm_objective,
    warm_points=2,
    descent=_DESCENT,
    warm_up=(*exact_kernels.WARM_UP, *dprime.WARM_UP,
             descent_warm_up(_DESCENT, np.array([0.1, 0.2, 0.3, 0.4, 0.5]), np.array([[0.1, 0.2, 0.3, 0.9]]), 2)),
))
PLANAR_4R = ClosedChain("planar_4r", PLANAR_FAMILY, PLANAR_RR, 0.015,
                        kernels=rotary_4r_kernels(PLANAR_FAMILY, loop_objective.planar_4r_loop_objective, "planar_4r"))
