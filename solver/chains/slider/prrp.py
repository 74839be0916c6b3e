"""planar_prrp: the four-bar of two PR dyads on one coupler, driven by a slide.

Two pins of the coupler, ``B1`` and ``B2`` (moving frame), slide on two world lines; the
elliptic trammel is the case of perpendicular lines and a coupler point between the pins.
Parameters ``(alpha1, l1, v1x, v1y, alpha2, l2, v2x, v2y)``: each dyad a PR dyad
(:class:`solver.chains.slider.family.PRFamily`), ``B_i = -v_i``.

It is the protocol's closed chain (:class:`solver.chains.protocol.ClosedChain`) with the PR
dyad as its driving dyad: the loop's coordinate is the first PR's slide ``s1`` (joints
``(s1, phi1)``), not an angle (:attr:`~solver.chains.protocol.ClosedChain.input_slide`).
The driven dyad's constraint ``e1 e3 + e2 e4 = 0`` closes the loop in the same form
``A cos(phi) + B sin(phi) + C = 0``, with ``A`` and ``B`` constant and ``C`` affine in the
slide: ``disc = A^2 + B^2 - C^2 >= 0`` is one interval of ``s1`` (the distance from ``B1``
to the second line at most the coupler's length ``|B1 B2|``), a rocking circuit whose ends
are the dead points, where the coupler is square to the second slide.  Parallel slides
make ``disc`` constant: each branch is a line the slide runs along without end.

The transmission angle is the angle at the driven pin ``B2`` between the coupler
``B2 - B1`` and the second slide's normal, in ``[0, 180]``: 90 degrees with the coupler
along the slide, 0 and 180 at the dead points.  Driven from the second slide (``"B2"``) the
dyads swap.  The report adds both slides' strokes over the motion used.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, field_validator

from solver.chains.bound_terms import Term
from solver.chains.planar.family import Vec2
from solver.chains.protocol import ClosedChain, Manifold, vector_text
from solver.chains.slider.bounds import prrp_bound_terms, slider_bound_terms
from solver.chains.slider.family import (
    PLANAR_PR,
    PR_FAMILY,
    PlanarPRDesign,
    PRFamily,
    direction,
    nonzero_direction,
    normal,
)
from solver.shared import Array


class PlanarPRRPDesign(BaseModel):
    """Two slides (a point and a direction each, world), the coupler's pins on them
    (moving frame), and the assembly ``branch``."""

    model_config = ConfigDict(extra="ignore")
    line1_point: Vec2 = Field(description="A point of the first (input) slide's line, world frame.")
    line1_direction: Vec2 = Field(description="The first slide's direction, world frame (any length but 0).")
    B1: Vec2 = Field(description="The pin on the first slide, moving frame.")
    line2_point: Vec2 = Field(description="A point of the second slide's line, world frame.")
    line2_direction: Vec2 = Field(description="The second slide's direction, world frame (any length but 0).")
    B2: Vec2 = Field(description="The pin on the second slide, moving frame.")
    branch: Literal[1, -1] = Field(1, description="Assembly branch (the sign in the loop closure's phi).")
    _check = field_validator("line1_direction", "line2_direction")(nonzero_direction)


class PRRPFamily(PRFamily):
    """The PRRP's family: the PR dyad's numerics (the driving dyad's ``d'``) and the
    two-slide design."""

    def design_model(self, closed: bool) -> type[BaseModel]:
        return PlanarPRRPDesign

    def params_from_design(self, design: Any, closed: bool, length: float) -> tuple[Array, int]:
        f = design.model_dump()
        p = [PR_FAMILY.params_from_design(PlanarPRDesign(
            line_point=f[f"line{i}_point"], line_direction=f[f"line{i}_direction"], moving_pivot=f[f"B{i}"]),
            False, length)[0] for i in (1, 2)]
        return np.concatenate(p), int(design.branch)

    def design(self, params: Array, closed: bool, branch: int, length: float) -> dict[str, Any]:
        p = np.asarray(params, dtype=float)
        out: dict[str, Any] = {}
        for i, part in ((1, p[:4]), (2, p[4:])):
            d = PR_FAMILY.design(part, False, 1, length)
            out |= {f"line{i}_point": d["line_point"], f"line{i}_direction": d["line_direction"],
                    f"line{i}_angle_deg": d["line_angle_deg"], f"B{i}": d["moving_pivot"]}
        coupler = float(np.linalg.norm(np.subtract(out["B1"], out["B2"])))
        between = float(np.degrees(p[4] - p[0]) % 180.0)
        gap = abs(float(normal(p[4]) @ np.subtract(out["line1_point"], out["line2_point"])))
        return out | {"branch": int(branch), "links": {"coupler": coupler}, "slide_angle_deg": between,
                      "grashof": prrp_class(coupler, float(np.sin(p[4] - p[0])), gap)}

    def joint_labels(self, closed: bool) -> tuple[list[str], list[tuple[str, str]]]:
        return (["line1_point", "B1", "B2", "line2_point"],
                [("line1_point", "B1"), ("B1", "B2"), ("B2", "line2_point")])

    def joint_points(self, p_dyad: Array, D: Array, frames: tuple[Array, Array], length: float,
                     dyad: int, closed: bool) -> tuple[dict[str, Array], dict[str, Array]]:
        """Dyad ``dyad``'s line point nearest the world origin and its pin, world (N, 2)."""
        pts, _ = PR_FAMILY.joint_points(p_dyad, D, frames, length, dyad, False)
        return {f"line{dyad + 1}_point": pts["line_point"], f"B{dyad + 1}": pts["slider"]}, {}

    def summary_lines(self, closed: bool, d: dict[str, Any]) -> list[str]:
        return [f"slide {i} through {vector_text(d[f'line{i}_point'])} along "
                f"{vector_text(d[f'line{i}_direction'])} (world), pin B{i} {vector_text(d[f'B{i}'])} "
                "(moving frame)" for i in (1, 2)] + [
            f"links: coupler {d['links']['coupler']:.4g}; slides at {d['slide_angle_deg']:.4g} deg; "
            f"{d['grashof']}, branch {d['branch']:+d}"]

    def bound_fields(self, closed: bool) -> tuple[str, ...]:
        return ("fixed_pivot", "moving_pivot", "link_length", "min_transmission_angle_deg",
                "line_direction", "line_point")

    def bound_terms(self, task: Any, bounds: Any, names: tuple[str, ...]) -> list[tuple[str, Term]]:
        """Each dyad's terms (:func:`solver.chains.slider.bounds.slider_bound_terms`): a
        bound holds both slides and both pins.  A PRRP's fixed joints are its slides, so
        ``fixed_pivot`` holds each line through its region, as ``line_point`` does (and the
        ``planar_four_bar`` group keeps the bound every other member has).  The coupler's
        length and the transmission angle are :func:`solver.chains.slider.bounds.prrp_bound_terms`'."""
        terms = [*slider_bound_terms(task, bounds, names, PR_FAMILY, 0, False),
                 *slider_bound_terms(task, bounds, names, PR_FAMILY, 4, False)]
        region = getattr(bounds, "fixed_pivot", None) if "fixed_pivot" in names else None
        if region is not None:
            lines = SimpleNamespace(line_point=region)
            terms += [("fixed_pivot", term) for at in (0, 4)
                      for _, term in slider_bound_terms(task, lines, ("line_point",), PR_FAMILY, at, False)]
        # One term per bound, both dyads' columns side by side: a report reads a bound by name.
        by_name: dict[str, list[Term]] = {}
        for name, term in terms:
            by_name.setdefault(name, []).append(term)

        def joined(parts: list[Term]) -> Term:
            return lambda P: np.concatenate([part(P) for part in parts], axis=1)

        return [(name, joined(parts)) for name, parts in by_name.items()] + prrp_bound_terms(task, bounds, names)


def prrp_class(coupler: float, sin_between: float, gap: float) -> str:
    """A PRRP's mobility class, in the slider four-bars' vocabulary
    (:func:`solver.chains.slider.loop.slider_class`).

    Slides crossing at angle ``gamma`` (``sin_between = sin(gamma) != 0``) meet at a point
    ``X``; with the pins at ``s1``, ``s2`` along them from ``X``, the loop is the ellipse
    ``s1^2 + s2^2 - 2 s1 s2 cos(gamma) = c^2`` (``c`` the coupler): one closed curve, round
    which the coupler's direction turns once while each slide reciprocates over
    ``|s_i| <= c / sin(gamma)``, the dead points at its ends.  The coupler, the one finite
    link and so the shortest, turns fully and the slides rock: a ``"double-rocker"``, as
    the slider-crank whose coupler turns.  Parallel slides a distance ``gap`` apart hold
    the coupler at a fixed angle: nothing turns (``"triple-rocker"``; the slides run without
    end where ``gap < c``, and it never assembles where ``gap > c``), and where
    ``gap = c`` to rounding both branches are the one with the coupler square to the
    slides (``"change-point"``).
    """
    scale = max(coupler, gap, 1e-300)
    if abs(sin_between) > 1e-9:
        return "double-rocker"
    return "change-point" if abs(gap - coupler) <= 1e-9 * scale else "triple-rocker"


class PRRPLoop(ClosedChain):
    """The PRRP (module docstring): driven by the first slide (``"B1"``, the loop's
    coordinate) or the second (``"B2"``, the dyads swapped)."""

    input_slide = True
    drivings = ("B1", "B2")

    def driven(self, man: Manifold[ClosedChain], driving: str) -> Manifold[ClosedChain]:
        """The design itself for ``"B1"``; its dyads swapped for ``"B2"`` (the same poses)."""
        if driving not in self.drivings:
            raise ValueError(f"{self.name} has no driving {driving!r} (it has {', '.join(self.drivings)})")
        return super().driven(man, "O" if driving == "B1" else "C")

    def pins(self, man: Manifold[ClosedChain], joints: Array, branch: Array | None = None
             ) -> tuple[Array, Array, Array, Array, NDArray[np.bool_]]:
        """At input slides (S, 1) on ``branch`` (S,), where the loop closes (``valid``
        (S,)): the pins ``B1``, ``B2`` in the world (S', 2) and both slides (S',) along
        their lines from the lines' points nearest the origin (image units)."""
        D, valid = man.evaluate(joints, 0, branch)
        origin, R = PR_FAMILY.poses(D[valid])
        p = man.params
        B1, B2 = origin + R @ (-p[2:4]), origin + R @ (-p[6:8])
        s1 = (B1 - p[1] * normal(p[0])) @ direction(p[0])
        s2 = (B2 - p[5] * normal(p[4])) @ direction(p[4])
        return B1, B2, s1, s2, valid

    def motion_report(self, man: Manifold[ClosedChain], joints: Array, length: float,
                      driving: str = "B1", branch: Array | None = None) -> dict[str, Any]:
        """``transmission_angle_deg`` (min, max) at the driven pin (module docstring),
        ``stroke`` (the input slide's range, task units) and ``output_stroke`` (the
        driven slide's) over input slides (S, 1) of the motion used, on ``branch`` (S,);
        ``man`` is the driving's own (the dyads swapped for ``"B2"``)."""
        B1, B2, s1, s2, _ = self.pins(man, joints, branch)
        if s1.size == 0:
            return {"transmission_angle_deg": None, "stroke": None, "output_stroke": None}
        link = B2 - B1
        cos = link @ normal(man.params[4]) / np.maximum(np.linalg.norm(link, axis=1), 1e-300)
        mu = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
        return {"transmission_angle_deg": {"min": float(mu.min()), "max": float(mu.max())},
                "stroke": float(np.ptp(s1) * length), "output_stroke": float(np.ptp(s2) * length)}


PRRP_FAMILY = PRRPFamily()

PLANAR_PRRP = PRRPLoop("planar_prrp", PRRP_FAMILY, PLANAR_PR, 0.4)
