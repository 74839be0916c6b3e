"""Planar slider dyads, PR and RP, in the image space of planar quaternions.

A slider dyad is an RR dyad with one pivot moved to infinity: its revolute joint and its
prismatic joint, in either order.  Both are the protocol's ``D = G+(g) H-(h) d'`` with no
link parameter (the slide is the joint):

planar_pr
    The moving body's pin slides along a fixed line.  The line is the x axis of the world
    frame ``Lw = x(l n(alpha)) z(alpha)``: direction ``(cos alpha, sin alpha)`` and the
    point ``l n(alpha)``, ``n(alpha) = (-sin alpha, cos alpha)``, nearest the world origin.
    ``D = Lw x(s) z(phi) x(vx) y(vy)``: ``g = Lw``, ``h = (vx/2, vy/2, 0, 1)`` as for the RR
    dyad, so the moving pivot is ``-v`` in the moving frame, and
    ``d' = x(s) z(phi) = (s/2 c, -s/2 n, n, c)`` with ``c, n = cos, sin(phi/2)``.
    Parameters ``(alpha, l, vx, vy)``, joints ``(s, phi)``.
planar_rp
    A line of the moving body always passes through a fixed pivot ``u``.  The line is the
    x axis of the moving-frame frame ``Lm = x(l n(beta)) z(beta)``, and
    ``D = x(ux) y(uy) z(theta) x(s) Lm^-1``: ``g = (ux/2, uy/2, 0, 1)``, ``h = Lm*`` (the
    conjugate), and ``d' = z(theta) x(s) = (s/2 c, s/2 n, n, c)``, ``c, n = cos, sin(theta/2)``:
    the moving frame point ``Lm (-s, 0)`` of the line sits at ``u``.
    Parameters ``(ux, uy, beta, l)``, joints ``(theta, s)``.

Both parameterisations are minimal (four numbers: a line has two, a point two; the slide
absorbs a line point's place along it and the revolute joint absorbs a turn about the
pin).  The RP dyad is the PR dyad of the inverse motion: ``D^-1 = Lm x(-s) z(-theta) T(-u)``
is a PR dyad with line ``Lm`` and ``v = -u``, and ``|D - q| = |D* - q*|``.

A slide's second constraint on ``e = g2* D h2*`` (:class:`solver.chains.protocol.ClosedChain`)
is ``e1 e3 - kappa e2 e4 = 0`` (``e = (s/2 c, kappa s/2 n, n, c)``), a quadric with ``c = 0``.
"""

from __future__ import annotations

from functools import partial
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, field_validator

from solver.chains.bound_terms import Term
from solver.chains.planar.family import PlanarFamily, Vec2
from solver.chains.protocol import OpenChain, vector_text
from solver.chains.slider.bounds import slider_bound_terms
from solver.chains.slider.exact import slider_nearest
from solver.chains.slider.kernels import PR_KERNELS, RP_KERNELS
from solver.chains.slider.seeds import pr_fits, rp_fits
from solver.shared import Array


def nonzero_direction(v: list[float]) -> list[float]:
    if np.hypot(v[0], v[1]) <= 1e-12:
        raise ValueError("a line's direction must not be the zero vector")
    return v


class PlanarPRDesign(BaseModel):
    """The fixed line (a point and a direction, world) and the moving pivot (moving frame)."""

    model_config = ConfigDict(extra="ignore")
    line_point: Vec2 = Field(description="A point of the slider's line, world frame.")
    line_direction: Vec2 = Field(description="The slider's line direction, world frame (any length but 0).")
    moving_pivot: Vec2 = Field(description="The pin that slides on the line, moving frame.")
    _check = field_validator("line_direction")(nonzero_direction)


class PlanarRPDesign(BaseModel):
    """The fixed pivot (world) and the moving body's line through it (a point and a
    direction, moving frame)."""

    model_config = ConfigDict(extra="ignore")
    fixed_pivot: Vec2 = Field(description="The pivot the moving line passes through, world frame.")
    line_point: Vec2 = Field(description="A point of the moving body's line, moving frame.")
    line_direction: Vec2 = Field(description="The moving body's line direction, moving frame (any length but 0).")
    _check = field_validator("line_direction")(nonzero_direction)


def line_frame(p: Array) -> tuple[Array, Array]:
    """The planar quaternion (4,) of the line frame ``x(l n(alpha)) z(alpha)`` of ``p = (alpha, l)``,

    ``(-l/2 sin(alpha/2), l/2 cos(alpha/2), sin(alpha/2), cos(alpha/2))``, and its
    derivative (2, 4) in ``(alpha, l)``.
    """
    alpha, l = float(p[0]), float(p[1])
    c, s = np.cos(alpha / 2), np.sin(alpha / 2)
    return np.array([-l / 2 * s, l / 2 * c, s, c]), np.array(
        [[-l / 4 * c, -l / 4 * s, c / 2, -s / 2], [-s / 2, c / 2, 0.0, 0.0]])


def line_of(points: Array) -> Array:
    """The total-least-squares line ``(alpha, l)`` (2,) of points (N, 2): through their centroid
    along their principal direction (any direction where they coincide)."""
    centre = points.mean(0)
    _, V = np.linalg.eigh(np.cov((points - centre).T, bias=True) + 1e-300 * np.eye(2))
    d = V[:, -1]
    alpha = float(np.arctan2(d[1], d[0]))
    return np.array([alpha, normal(alpha) @ centre])


def normal(alpha: Array | float) -> Array:
    """``n(alpha) = (-sin alpha, cos alpha)``, shape (..., 2): a line frame's y axis."""
    return np.stack([-np.sin(alpha), np.cos(alpha)], -1)


def direction(alpha: Array | float) -> Array:
    """``(cos alpha, sin alpha)``, shape (..., 2): a line frame's x axis."""
    return np.stack([np.cos(alpha), np.sin(alpha)], -1)


class SliderFamily(PlanarFamily):
    """A planar slider dyad's geometry (PR or RP): the protocol's numerics and its designs.

    The locations, frames and task numbers are the planar family's.  ``line`` is where the
    dyad's parameters hold the line (``slice(0, 2)``: the fixed frame, PR; ``slice(2, 4)``:
    the moving frame, RP), the other two being the pivot (``-v`` or ``u``).
    """

    n_link = 0
    indicatrix = None
    kappa: ClassVar[float]
    slide_joint: ClassVar[int]
    line: ClassVar[slice]
    pivot: ClassVar[slice]
    length_params: NDArray[np.bool_]
    joint_names: tuple[str, str]
    seed_sources = ("exact", "algebraic")

    @property
    def link_P(self) -> Array:  # type: ignore[override]
        """``e1 e3 - kappa e2 e4 = 0``: shape (1, 4, 4)."""
        P = np.zeros((4, 4))
        P[0, 2] = P[2, 0] = 0.5
        P[1, 3] = P[3, 1] = -0.5 * self.kappa
        return P[None]

    def link_value(self, link: Array) -> tuple[Array, Array]:
        return np.zeros(1), np.zeros((1, 0))

    def dprime(self, x: Array, link: Array, order: int) -> tuple[Array, ...]:
        """``d' = (s/2 c, kappa s/2 n, n, c)`` at joints ``x`` (..., 2) and its derivatives
        (module docstring); ``d_link`` has shape (..., 0, 4)."""
        si, ai = self.slide_joint, 1 - self.slide_joint
        s, psi = x[..., si], x[..., ai] / 2
        c, n = np.cos(psi), np.sin(psi)
        k, z = self.kappa, np.zeros_like(c)
        d = np.stack([s * c / 2, k * s * n / 2, n, c], -1)
        if order == 0:
            return (d,)
        d_x = np.zeros(x.shape[:-1] + (2, 4))
        d_x[..., si, :] = np.stack([c / 2, k * n / 2, z, z], -1)
        d_x[..., ai, :] = 0.5 * np.stack([-s * n / 2, k * s * c / 2, c, -n], -1)
        d_link = np.zeros(x.shape[:-1] + (0, 4))
        if order == 1:
            return d, d_x, d_link
        d_xx = np.zeros(x.shape[:-1] + (2, 2, 4))
        d_xx[..., si, ai, :] = d_xx[..., ai, si, :] = 0.5 * np.stack([-n / 2, k * c / 2, z, z], -1)
        d_xx[..., ai, ai, :] = -d / 4
        return d, d_x, d_link, d_xx

    def shift_dyad(self, p_dyad: Array, c: Array) -> Array:
        """With the world origin at ``c``: PR's line offset ``l`` falls by ``n(alpha) . c``,
        RP's pivot ``u`` by ``c``."""
        out = np.array(p_dyad, dtype=float)
        if self.line == slice(0, 2):
            out[1] -= normal(out[0]) @ c
        else:
            out[0:2] -= c
        return out

    def as_rotary(self) -> None:  # type: ignore[override]
        """None: a slide is not a turn."""
        return None

    def bound_fields(self, closed: bool) -> tuple[str, ...]:
        return ("moving_pivot" if self.line == slice(0, 2) else "fixed_pivot", "line_direction", "line_point")

    def bound_terms(self, task: Any, bounds: Any, names: tuple[str, ...]) -> list[tuple[str, Term]]:
        return slider_bound_terms(task, bounds, names, self, 0, False)

    def comparable_links(self, links: dict[str, Any]) -> None:  # type: ignore[override]
        return None

    # -- designs ------------------------------------------------------------------------------
    def params_from_design(self, design: Any, closed: bool, length: float) -> tuple[Array, int]:
        fields = design.model_dump()
        d = np.array(fields["line_direction"], dtype=float)
        alpha = float(np.arctan2(d[1], d[0]))
        p = np.zeros(4)
        p[self.line] = alpha, normal(alpha) @ np.array(fields["line_point"]) / length
        p[self.pivot] = self._pivot_param(np.array(fields[self._pivot_field])) / length
        return p, 1

    def design(self, params: Array, closed: bool, branch: int, length: float) -> dict[str, Any]:
        p = np.asarray(params, dtype=float)
        alpha, l = p[self.line]
        return {
            "line_point": (l * length * normal(alpha)).tolist(),
            "line_direction": direction(alpha).tolist(),
            "line_angle_deg": float((np.degrees(alpha) + 180.0) % 360.0 - 180.0),
            self._pivot_field: (self._pivot_param(p[self.pivot]) * length).tolist(),
        }

    _pivot_field: ClassVar[str]
    _pivot_sign: ClassVar[float]

    def _pivot_param(self, a: Array) -> Array:
        """The pivot's parameters from its place and back (``v = -pivot`` or ``u = pivot``)."""
        return self._pivot_sign * a


class PRFamily(SliderFamily):
    """The PR dyad: a pin on a fixed line (module docstring)."""

    kappa = -1.0
    slide_joint = 0
    line = slice(0, 2)
    pivot = slice(2, 4)
    length_params = np.array([False, True, True, True])
    joint_names = ("slide", "phi_deg")
    _pivot_field = "moving_pivot"
    _pivot_sign = -1.0

    def frame_fixed(self, p: Array) -> tuple[Array, Array]:
        return line_frame(p)

    def frame_moving(self, p: Array) -> tuple[Array, Array]:
        return PlanarFamily.frame_fixed(self, p)

    def design_model(self, closed: bool) -> type[BaseModel]:
        return PlanarPRDesign

    def seed_dyads(self, source: str, q: Array, locations: list[int]) -> list[Array]:
        """The line fits to the ``locations`` of ``q`` (N, 4), best first
        (:func:`solver.chains.slider.seeds.pr_fits`): five of them for ``"exact"``, all for
        ``"algebraic"``."""
        return pr_fits(*self.poses(q[locations]))

    def sample_dyad(self, rng: np.random.Generator, q: Array) -> Array:
        """A start from a random moving-frame point near the task: the line fitted to its N
        world positions, and the point as the pin."""
        origin, R = self.poses(q)
        center = origin.mean(0)
        spread = max(float(np.sqrt(((origin - center) ** 2).sum(1).mean())), 1e-3)
        pin = rng.normal(0.0, 1.5 * spread, 2) + np.einsum("nji,nj->i", R, center - origin) / len(q)
        return np.concatenate([line_of(origin + np.einsum("nij,j->ni", R, pin)), -pin])

    def joint_labels(self, closed: bool) -> tuple[list[str], list[tuple[str, str]]]:
        return ["line_point", "slider"], [("line_point", "slider")]

    def joint_points(self, p_dyad: Array, D: Array, frames: tuple[Array, Array], length: float,
                     dyad: int, closed: bool) -> tuple[dict[str, Array], dict[str, Array]]:
        """The line's point nearest the world origin (fixed) and the pin, world (N, 2)."""
        origin, R = self.poses(D)
        foot = np.broadcast_to(p_dyad[1] * normal(p_dyad[0]), origin.shape)
        return {"line_point": foot * length, "slider": (origin + R @ (-p_dyad[2:4])) * length}, {}

    def summary_lines(self, closed: bool, d: dict[str, Any]) -> list[str]:
        return [f"slider line through {vector_text(d['line_point'])} along "
                f"{vector_text(d['line_direction'])} (world), pin {vector_text(d['moving_pivot'])} (moving frame)"]


class RPFamily(SliderFamily):
    """The RP dyad: a moving line through a fixed pivot (module docstring)."""

    kappa = 1.0
    slide_joint = 1
    line = slice(2, 4)
    pivot = slice(0, 2)
    length_params = np.array([True, True, False, True])
    joint_names = ("theta_deg", "slide")
    _pivot_field = "fixed_pivot"
    _pivot_sign = 1.0

    def frame_fixed(self, p: Array) -> tuple[Array, Array]:
        return PlanarFamily.frame_fixed(self, p)

    def frame_moving(self, p: Array) -> tuple[Array, Array]:
        h, dh = line_frame(p)
        return self.algebra.conj(h), self.algebra.conj(dh)

    def design_model(self, closed: bool) -> type[BaseModel]:
        return PlanarRPDesign

    def seed_dyads(self, source: str, q: Array, locations: list[int]) -> list[Array]:
        """The inverse motion's line fits to the ``locations`` (:func:`solver.chains.slider.seeds.rp_fits`),
        best first."""
        return rp_fits(*self.poses(q[locations]))

    def sample_dyad(self, rng: np.random.Generator, q: Array) -> Array:
        """The inverse of :meth:`PRFamily.sample_dyad`: a random world point near the task as
        the pivot, and the line fitted to its N places in the moving frame."""
        origin, R = self.poses(q)
        center = origin.mean(0)
        spread = max(float(np.sqrt(((origin - center) ** 2).sum(1).mean())), 1e-3)
        u = center + rng.normal(0.0, 1.5 * spread, 2)
        return np.concatenate([u, line_of(np.einsum("nji,nj->ni", R, u - origin))])

    def joint_labels(self, closed: bool) -> tuple[list[str], list[tuple[str, str]]]:
        return ["fixed_pivot", "line_point"], [("fixed_pivot", "line_point")]

    def joint_points(self, p_dyad: Array, D: Array, frames: tuple[Array, Array], length: float,
                     dyad: int, closed: bool) -> tuple[dict[str, Array], dict[str, Array]]:
        """The fixed pivot and the moving line's point nearest the moving origin, world (N, 2)."""
        origin, R = self.poses(D)
        pivot = np.broadcast_to(p_dyad[0:2], origin.shape)
        return {"fixed_pivot": pivot * length,
                "line_point": (origin + R @ (p_dyad[3] * normal(p_dyad[2]))) * length}, {}

    def summary_lines(self, closed: bool, d: dict[str, Any]) -> list[str]:
        return [f"fixed pivot {vector_text(d['fixed_pivot'])} (world), moving line through "
                f"{vector_text(d['line_point'])} along {vector_text(d['line_direction'])} (moving frame)"]


class SliderDyad(OpenChain):
    """An open slider dyad: the generic open chain whose joint ``slide_joint`` is a slide."""

    family: SliderFamily

    @property
    def slides(self) -> NDArray[np.bool_]:
        return np.arange(2) == self.family.slide_joint


PR_FAMILY = PRFamily()
RP_FAMILY = RPFamily()

PLANAR_PR = SliderDyad("planar_pr", PR_FAMILY, 0.009,
                       exact=partial(slider_nearest, kappa=PR_FAMILY.kappa, slide_joint=0), kernels=PR_KERNELS)
PLANAR_RP = SliderDyad("planar_rp", RP_FAMILY, 0.01,
                       exact=partial(slider_nearest, kappa=RP_FAMILY.kappa, slide_joint=1), kernels=RP_KERNELS)
