"""Planar four-bars with a slider: an RR crank and a PR or RP dyad on one coupler.

planar_rrrp (the slider-crank)
    Crank ``O A`` (the RR dyad ``(u, v, a)``: ``O = u`` world, ``A = -v`` moving frame) and a
    PR dyad ``(alpha, l, v2)``: the coupler's pin ``B = -v2`` (moving frame) slides on the
    world line of direction ``(cos alpha, sin alpha)`` through ``l n(alpha)``.
planar_rrpr (the inverted slider-crank)
    Crank ``O A`` and an RP dyad ``(u2, beta, l)``: the coupler's line (moving frame) always
    passes through the fixed pivot ``C = u2`` (world).

Both are the protocol's closed chain (:class:`solver.chains.protocol.ClosedChain`) with the
driven dyad from the slider family: its constraint ``e1 e3 - kappa e2 e4 = 0`` on
``e = g2* D h2*`` (:mod:`solver.chains.slider.family`) is a quadric like the RR dyad's, so
``F = d'^T K d'`` with the crank's ``d'``, and the closure is again
``A cos(phi) + B sin(phi) + C = 0``, of degree 1 in the crank angle: the circuits, branches
and dead points, the nearest points on a circuit and the gradients are the 4R's.  The
closure's two assembly branches meet where the coupler is square to the slide: the pin's
circle about ``A`` touches the line (RRRP), or the line through ``C`` touches the circle
about ``A`` of radius ``A``'s distance to the line (RRPR).

The transmission angle is the 4R's with the follower replaced by the slide's normal (a
follower of infinite length): the angle at the driven joint between the coupler's link from
``A`` (to the pin ``B``; to ``C`` on the moving line) and the slide's normal, in ``[0, 180]``;
90 degrees is a coupler along the slide, 0 and 180 the branch points.  The stroke is the
range of the slide over the motion used.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, field_validator

from solver.chains.bound_terms import Term
from solver.chains.planar.family import PLANAR_FAMILY, PLANAR_RR, PlanarFamily, Vec2
from solver.chains.protocol import ClosedChain, LoopKernels, Manifold, OpenChain, vector_text
from solver.chains.slider.bounds import slider_bound_terms
from solver.chains.slider.family import (
    PLANAR_PR,
    PLANAR_RP,
    PlanarPRDesign,
    PlanarRPDesign,
    SliderFamily,
    direction,
    nonzero_direction,
    normal,
)
from solver.chains.slider.loop_kernels import RRPR_KERNELS, RRRP_KERNELS
from solver.rotations import Finite
from solver.shared import Array


class _CrankDesign(BaseModel):
    """The crank ``O A`` of a slider four-bar: ``O`` world, ``A`` moving frame, length ``a``."""

    model_config = ConfigDict(extra="ignore")
    O: Vec2 = Field(description="Crank's fixed pivot, world frame.")
    A: Vec2 = Field(description="Crank's moving pivot, moving frame.")
    a: Finite = Field(description="Crank length |OA|.")
    branch: Literal[1, -1] = Field(1, description="Assembly branch (the sign in the loop closure's phi).")


class PlanarRRRPDesign(_CrankDesign):
    """The crank, the slider's line (world) and its pin ``B`` (moving frame), and the
    assembly ``branch``."""

    line_point: Vec2 = Field(description="A point of the slider's line, world frame.")
    line_direction: Vec2 = Field(description="The slider's line direction, world frame (any length but 0).")
    B: Vec2 = Field(description="The slider's pin, moving frame.")
    _check = field_validator("line_direction")(nonzero_direction)


class PlanarRRPRDesign(_CrankDesign):
    """The crank, the fixed pivot ``C`` (world) and the coupler's line through it (moving
    frame), and the assembly ``branch``."""

    C: Vec2 = Field(description="The pivot the coupler's line passes through, world frame.")
    line_point: Vec2 = Field(description="A point of the coupler's line, moving frame.")
    line_direction: Vec2 = Field(description="The coupler's line direction, moving frame (any length but 0).")
    _check = field_validator("line_direction")(nonzero_direction)


class SliderLoopFamily(PlanarFamily):
    """A slider four-bar's family: the crank's numerics (the planar RR's) and the designs.

    ``slider`` is the slider dyad's family; ``joint`` names its pivot as the loop names it
    (``"B"``, the pin, for PR; ``"C"``, the fixed pivot, for RP), ``dyad_field`` the field of
    its dyad design that holds that pivot.
    """

    seed_sources = ("exact", "algebraic")
    """The crank's and the slider's seeds, paired (:func:`solver.synthesis.starts.task_seeds`)."""

    def __init__(self, slider: SliderFamily, model: type[BaseModel], joint: str, dyad_field: str,
                 dyad_model: type[BaseModel]) -> None:
        self.slider = slider
        self.model = model
        self.joint = joint
        self.dyad_field = dyad_field
        self.dyad_model = dyad_model

    def as_rotary(self) -> None:  # type: ignore[override]
        """None: the driven joint slides (the transmission angle is the chain's own)."""
        return None

    def comparable_links(self, links: dict[str, Any]) -> None:  # type: ignore[override]
        """None: a slide has no length to compare with the crank's."""
        return None

    def bound_fields(self, closed: bool) -> tuple[str, ...]:
        return ("fixed_pivot", "moving_pivot", "link_length", "min_transmission_angle_deg",
                "line_direction", "line_point")

    def bound_terms(self, task: Any, bounds: Any, names: tuple[str, ...]) -> list[tuple[str, Term]]:
        return slider_bound_terms(task, bounds, names, self.slider, 5, True)

    def design_model(self, closed: bool) -> type[BaseModel]:
        return self.model

    def params_from_design(self, design: Any, closed: bool, length: float) -> tuple[Array, int]:
        fields = design.model_dump()
        crank = np.array([*design.O, *(-np.array(design.A)), design.a]) / length
        dyad = self.dyad_model.model_validate(fields | {self.dyad_field: fields[self.joint]})
        slider, _ = self.slider.params_from_design(dyad, False, length)
        return np.concatenate([crank, slider]), int(design.branch)

    def design(self, params: Array, closed: bool, branch: int, length: float) -> dict[str, Any]:
        p = np.asarray(params, dtype=float)
        O, A, a = p[0:2] * length, -p[2:4] * length, float(p[4] * length)
        slider = self.slider.design(p[5:], False, 1, length)
        slider[self.joint] = slider.pop(self.dyad_field)
        point, d = np.array(slider["line_point"]), np.array(slider["line_direction"])
        # The offset: the crank's pivot from the slider's line (RRRP, both world), or the
        # crank's pin from the coupler's line (RRPR, both moving frame).
        off = (O if self.joint == "B" else A) - point
        offset = float(d[0] * off[1] - d[1] * off[0])
        links = {"crank": abs(a)}
        if self.joint == "B":
            links["coupler"] = float(np.linalg.norm(A - np.array(slider["B"])))
        else:
            links["ground"] = float(np.linalg.norm(O - np.array(slider["C"])))
        other = links.get("coupler", links.get("ground", 0.0))
        return {"O": O.tolist(), "A": A.tolist(), "a": a, **slider, "branch": int(branch),
                "links": links, "offset": offset,
                "grashof": slider_class(abs(a), other, offset, self.joint == "C")}

    def joint_labels(self, closed: bool) -> tuple[list[str], list[tuple[str, str]]]:
        if self.joint == "B":
            return ["O", "A", "B", "line_point"], [("O", "A"), ("A", "B"), ("B", "line_point")]
        return ["O", "A", "C", "line_point"], [("O", "A"), ("A", "line_point"), ("line_point", "C"), ("C", "O")]

    def joint_points(self, p_dyad: Array, D: Array, frames: tuple[Array, Array], length: float,
                     dyad: int, closed: bool) -> tuple[dict[str, Array], dict[str, Array]]:
        if dyad == 0:
            return PLANAR_FAMILY.joint_points(p_dyad, D, frames, length, 0, True)
        pts, _ = self.slider.joint_points(p_dyad, D, frames, length, 1, False)
        own = "slider" if self.joint == "B" else "fixed_pivot"
        return {(self.joint if k == own else k): v for k, v in pts.items()}, {}

    def summary_lines(self, closed: bool, d: dict[str, Any]) -> list[str]:
        where = "world" if self.joint == "B" else "moving frame"
        pivot = ("pin B " + vector_text(d["B"]) + " (moving frame)" if self.joint == "B"
                 else "through C " + vector_text(d["C"]) + " (world)")
        return [f"crank O {vector_text(d['O'])} (world), A {vector_text(d['A'])} (moving frame); slider "
                f"line through {vector_text(d['line_point'])} along {vector_text(d['line_direction'])} "
                f"({where}), {pivot}",
                "links: " + ", ".join(f"{k} {v:.4g}" for k, v in d["links"].items())
                + f"; offset {d['offset']:.4g}; {d['grashof']}, branch {d['branch']:+d}"]


def slider_class(crank: float, link: float, offset: float, inverted: bool) -> str:
    """The Grashof class of a slider four-bar: the 4R's, with the slide a follower of
    infinite length.

    A slider-crank (RRRP; ``link`` the coupler ``l``) and an inverted one (RRPR; ``link``
    the ground ``g = |OC|``) are one kinematic chain, the crank ``r``, the other link and
    the offset ``e``, with another link fixed.  In the RRRP the pin's distance from the
    slide is ``e + r sin(theta) = l sin(psi)`` (crank and coupler angles from the slide),
    so the crank turns fully iff ``r + |e| < l`` and the coupler iff ``l + |e| < r``; in
    the RRPR the loop closes iff ``|AC| >= |e|``, and ``|AC|`` ranges over ``[|g - r|, g + r]``:
    the crank turns fully iff ``|e| < |g - r|``, and the guide (the coupler's line about
    ``C``) with it iff also ``g < r`` (``A`` then circles ``C``).  As a 4R whose ground and
    follower grow without end, their difference ``e``, Grashof's ``s + l < p + q`` is
    ``|e| < |r - link|``, and the shortest link names the class:

    - ``"crank-rocker"``: ``r + |e| < link``, the crank turns fully (the slider reciprocates,
      the RRPR's guide rocks);
    - ``"double-rocker"`` (RRRP): ``l + |e| < r``, the coupler turns fully, the crank rocks;
    - ``"double-crank"`` (RRPR): ``g + |e| < r``, crank and guide both turn fully;
    - ``"triple-rocker"``: ``|e| > |r - link|``, nothing turns fully;
    - ``"change-point"``: ``|e| = |r - link|`` to rounding (the branches meet).

    So ``require: ["grashof"]`` asks of an RRPR that its crank turn fully, and of an RRRP
    that its crank or its coupler do.
    """
    excess = abs(offset) - abs(crank - link)
    if abs(excess) <= 1e-9 * max(crank, link, abs(offset), 1e-300):
        return "change-point"
    if excess > 0:
        return "triple-rocker"
    if crank < link:
        return "crank-rocker"
    return "double-crank" if inverted else "double-rocker"


class SliderLoop(ClosedChain):
    """A slider four-bar: the 4R's closed chain with a slider dyad as its driven dyad.

    Its :attr:`drivings` are the crank at ``O`` (the loop's coordinate) and the slider
    dyad's joints (:attr:`inputs`): ``"slider"`` the slide (the pin's along the world line,
    RRRP; the coupler's line along ``C``, RRPR) and, for RRPR, ``"C"`` the coupler line's
    turn about ``C``.  Each is analysed along the crank's circuits
    (:func:`solver.synthesis.defects.input_defects`), which do not depend on the input.
    """

    family: SliderLoopFamily
    dyad2: OpenChain

    def __init__(self, name: str, family: SliderLoopFamily, slider: OpenChain, start_seconds: float,
                 kernels: LoopKernels | None = None) -> None:
        super().__init__(name, family, PLANAR_RR, start_seconds, kernels=kernels, dyad2=slider)
        self.inputs = (
            {"slider": "slide"} if family.joint == "B" else {"C": "angle", "slider": "slide"})
        """The slider dyad's joints that may drive the linkage, and their kinds."""
        self.drivings = ("O", *self.inputs)

    def driven(self, man: Manifold[ClosedChain], driving: str) -> Manifold[ClosedChain]:
        """The design itself: every driving is read off the crank's circuits."""
        if driving not in self.drivings:
            return super().driven(man, driving)
        return man

    def slide_state(self, man: Manifold[ClosedChain], joints: Array, branch: Array | None = None
                    ) -> tuple[Array, Array, Array, Array, Array, NDArray[np.bool_]]:
        """At crank joints (S, 1) on ``branch`` (S,; default the design's), where the loop
        closes (``valid`` (S,)): the crank's pin ``A`` and the driven joint (``B``, or
        ``C``) in the world (S', 2), the slide's unit normal there (S', 2), the slide (S',)
        in image units, and the coupler line's world angle (S',)."""
        D, valid = man.evaluate(joints, 0, branch)
        D = D[valid]
        nd = self.n_dyad
        p1, p2 = man.params[:nd], man.params[nd:]
        origin, R = PLANAR_FAMILY.poses(D)
        A = origin + R @ (-p1[2:4])
        line = p2[self.family.slider.line]
        if self.family.joint == "B":  # the pin on the world line
            joint = origin + R @ (-p2[2:4])
            n = np.broadcast_to(normal(line[0]), joint.shape)
            slide = (joint - line[1] * normal(line[0])) @ direction(line[0])
            turn = np.full(len(joint), float(line[0]))
        else:  # the fixed pivot on the coupler's line
            joint = np.broadcast_to(p2[0:2], A.shape)
            n = R @ normal(line[0])
            local = np.einsum("nji,nj->ni", R, joint - origin)
            slide = (local - line[1] * normal(line[0])) @ direction(line[0])
            turn = np.arctan2(R[:, 1, 0], R[:, 0, 0]) + line[0]
        return A, joint, n, slide, turn, valid

    def input_values(self, man: Manifold[ClosedChain], joints: Array, branch: Array,
                     driving: str) -> Array:
        """The input ``driving`` (one of :attr:`inputs`) at crank joints (S, 1) on
        ``branch`` (S,): the slide (image units) or the coupler line's world angle
        (radians, wrapped); NaN where the loop does not close."""
        _, _, _, slide, turn, valid = self.slide_state(man, joints, branch)
        out = np.full(len(joints), np.nan)
        out[valid] = slide if self.inputs[driving] == "slide" else turn
        return out

    def motion_report(self, man: Manifold[ClosedChain], joints: Array, length: float,
                      driving: str = "O", branch: Array | None = None) -> dict[str, Any]:
        """``transmission_angle_deg`` (min, max) and ``stroke`` (the slide's range, task
        units) over crank joints (S, 1) of the motion used, on ``branch`` (S,).

        Driven at the crank the angle is the module docstring's, at the driven joint.
        Driven from the slider dyad it is at the crank's pin ``A``, the passive joint that
        drives the crank, between ``A O`` and the line the coupler pushes ``A`` along: for
        a slide input the coupler's link from ``A`` to the driven joint (``B``, or ``C``
        on the moving line), for the turn of the line about ``C`` the line's normal; it is
        0 or 180 degrees at that input's dead points (``O``, ``A`` and the joint in line;
        the crank square to the line).
        """
        A, joint, n, slide, _, _ = self.slide_state(man, joints, branch)
        if slide.size == 0:
            return {"transmission_angle_deg": None, "stroke": None}
        link = joint - A
        if driving != "O":
            link, n = (link if self.inputs[driving] == "slide" else n), man.params[0:2] - A
            n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
        cos = np.einsum("ni,ni->n", link, n) / np.maximum(np.linalg.norm(link, axis=1), 1e-300)
        mu = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
        return {"transmission_angle_deg": {"min": float(mu.min()), "max": float(mu.max())},
                "stroke": float(np.ptp(slide) * length)}


RRRP_FAMILY = SliderLoopFamily(PLANAR_PR.family, PlanarRRRPDesign, "B", "moving_pivot", PlanarPRDesign)
RRPR_FAMILY = SliderLoopFamily(PLANAR_RP.family, PlanarRRPRDesign, "C", "fixed_pivot", PlanarRPDesign)

PLANAR_RRRP = SliderLoop("planar_rrrp", RRRP_FAMILY, PLANAR_PR, 0.017, kernels=RRRP_KERNELS)
PLANAR_RRPR = SliderLoop("planar_rrpr", RRPR_FAMILY, PLANAR_RP, 0.014, kernels=RRPR_KERNELS)
