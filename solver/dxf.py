"""A planar design as a DXF drawing for CAD (``motionsynth plot -o FILE.dxf``, ``design.dxf``).

The mechanism is drawn in one assembly pose, the nearest point of location 1, at true scale:
one drawing unit is one length unit of the request (the header's ``$INSUNITS`` is 0,
unitless, since a request names no unit).  What is drawn is asked of the chain's family, not
of the chain's name: its joints and links (:meth:`Family.joint_labels
<solver.chains.protocol.Family.joint_labels>`) at their world places
(:meth:`~solver.chains.protocol.Family.joint_points`), read by the names the pictures use
(:mod:`solver.plot`): ``O``, ``C`` and ``fixed_pivot`` are fixed pivots, a ``line*_point``
is a slide's line (the point of it nearest the origin of the frame that carries it), and
every other joint is a moving pivot.  A line point is carried by the world unless it is
linked to a fixed pivot (an RP dyad's, an RRPR's line turns about its pivot); a link from a
line point to a joint of the other body is that slide, whose block is that joint.  Entities
sit on named layers:

- ``GROUND_PIVOTS``: a circle at each fixed pivot;
- ``MOVING_PIVOTS``: a circle at each moving pivot;
- ``LINKS``: a line per link between two pivots not both moving (the ground ``OC``, a
  crank ``OA``, a follower ``CB``);
- ``COUPLER``: the moving body, a closed polyline through its moving joints (pivots and the
  points of its lines) and the moving frame's origin, with the frame's x axis as a line;
- ``SLIDES``: each slide's line, over the stroke used (the block's places on it at every
  location's nearest point, carried into the pose drawn) and :data:`SLIDE_MARGIN` beyond;
- ``BLOCKS``: each slide's block, a rectangle on its line at the pose drawn;
- ``DIMENSIONS``: an aligned linear dimension of every link between two pivots (4R: ground,
  crank, coupler ``AB``, follower; a dyad: its crank; a PRRP: its coupler), whose
  measurement is the design's link length, and of every slide's stroke;
- ``LABELS``: the pivots' names.

Spherical and spatial chains are refused (:class:`NotPlanar`): their links are arcs on a
sphere and lines in space, which a flat drawing at true scale cannot hold.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from typing import Any

import numpy as np

from solver.errors import NotPlanar
from solver.shared import Array
from solver.synthesis import motion as mo

MEDIA_TYPE = "application/dxf"

LAYERS = {"GROUND_PIVOTS": 3, "MOVING_PIVOTS": 1, "LINKS": 7, "COUPLER": 5, "SLIDES": 4, "BLOCKS": 6,
          "DIMENSIONS": 8, "LABELS": 2}
"""Layer name -> ACI colour."""

FIXED_JOINTS = ("O", "C", "fixed_pivot")
"""The fixed pivots' names (as in :mod:`solver.plot`)."""

PIVOT_RADIUS = 0.03
"""Pivot circles' radius, as a fraction of the drawing's size (its longest link or stroke)."""

DIMENSION_OFFSET = 0.08
"""How far a dimension line stands off its link, as a fraction of the drawing's size."""

SLIDE_MARGIN = 0.15
"""How far a slide's line reaches past its stroke at each end, as a fraction of the
drawing's size."""

BLOCK_SIZE = (0.12, 0.07)
"""A block's length along its line and width across it, as fractions of the drawing's size."""

COLLINEAR = 1e-9
"""Relative spread below which a slide's places are one point (no stroke to read a direction from)."""


def is_line_point(name: str) -> bool:
    """Whether a joint is a slide's line point (``line_point``, ``line1_point``, ...)."""
    return name.startswith("line") and name.endswith("_point")


@dataclass
class Slide:
    """One slide at the pose drawn, world (2,) vectors.

    ``point`` is its line's point, ``block`` the block's place, ``direction`` the line's unit
    direction (None when the block never leaves one point of the line: no stroke and the
    block at the line's point), ``stroke`` (N, 2) the block's places at every location's
    nearest point carried into the pose drawn, and ``world`` whether the world carries the
    line (else the moving body does).
    """

    point: Array
    block: Array
    direction: Array | None
    stroke: Array
    world: bool

    def span(self) -> tuple[float, float]:
        """The stroke as ``(lo, hi)`` along :attr:`direction` from :attr:`point`."""
        if self.direction is None:
            return 0.0, 0.0
        s = (self.stroke - self.point) @ self.direction
        return float(s.min()), float(s.max())


@dataclass
class Drawing:
    """What a planar design's DXF draws, at the pose of location 1 (world (2,) vectors)."""

    pivots: dict[str, Array]
    fixed: set[str]
    links: list[tuple[str, str]]
    body: list[Array]
    slides: list[Slide]
    origin: Array
    x_axis: Array


def drawing(request: Any) -> Drawing:
    """The pivots, links, moving body and slides of a validated evaluate request's planar
    design at the nearest point of location 1 (module docstring).

    A moving line's block is the fixed pivot it turns about: at location ``k`` (pose
    ``R_k``, ``t_k``) the pivot ``p`` sits at ``R_k^T (p - t_k)`` on the body, which the
    drawn pose carries to ``R_1 R_k^T (p - t_k) + t_1``; a world line's block is a moving
    pin, whose places need no carrying.  The line's direction is the principal axis of
    those places (collinear to rounding), or where they are one point the block's offset
    from the line's point.

    Raises
    ------
    NotPlanar
        For a spherical or spatial chain.
    InfeasibleDesign
        When a closed chain's design cannot be assembled at all.
    """
    fitted = mo.fit(request)
    if fitted.chain.family.name != "planar":
        raise NotPlanar(f"a DXF drawing is for planar chains; {fitted.chain.name} is "
                        f"{fitted.chain.family.name} (its links do not lie in a plane)")
    D = fitted.near.D
    every, _ = mo.joint_points(fitted, D)
    R, t = mo.frames(fitted.chain, D, fitted.length)
    names, links = mo.joint_names(fitted)
    at = {n: every[n][0] for n in names}
    partners = {n: {b if a == n else a for a, b in links if n in (a, b)} for n in names}
    fixed = {n for n in names if n in FIXED_JOINTS}
    world_lines = {n for n in names if is_line_point(n) and not partners[n] & fixed}
    ground = fixed | world_lines

    def carried(n: str) -> Array:
        """Joint ``n``'s places (N, 2) on the moving body, in the pose drawn."""
        local = np.einsum("kji,kj->ki", R, every[n] - t)
        return t[0] + local @ R[0].T

    slides, drawn = [], []
    for a, b in links:
        line = a if is_line_point(a) else b if is_line_point(b) else None
        block = b if line == a else a
        if line is None or is_line_point(block):
            if line is None:
                drawn.append((a, b))
            continue
        if (line in ground) == (block in ground):
            continue  # the line's own body (an RRPR coupler's pin to its line): drawn as the body
        world = line in world_lines
        stroke = every[block] if world else carried(block)
        slides.append(Slide(at[line], at[block], _direction(stroke, at[block] - at[line]), stroke, world))
    pivots = {n: at[n] for n in names if not is_line_point(n)}
    body = [at[n] for n in names if n not in ground]
    return Drawing(pivots, fixed, drawn, body, slides, t[0], R[0][:, 0])


def _direction(stroke: Array, offset: Array) -> Array | None:
    """The unit direction of a line through the points ``stroke`` (N, 2), or of ``offset``
    (2,) (a point of the line less another) where the points are one; None where both fail."""
    spread = stroke - stroke.mean(0)
    size = max(float(np.abs(stroke).max()), float(np.abs(offset).max()), 1.0)
    _, sv, vt = np.linalg.svd(spread)
    if sv[0] > COLLINEAR * size:
        return vt[0]
    norm = float(np.linalg.norm(offset))
    return offset / norm if norm > COLLINEAR * size else None


def design_dxf(request: Any) -> bytes:
    """The DXF drawing (module docstring) of a validated evaluate request's planar design."""
    import ezdxf  # loaded with the first drawing, not with the app
    from ezdxf.enums import TextEntityAlignment

    d = drawing(request)
    lengths = [float(np.linalg.norm(d.pivots[b] - d.pivots[a])) for a, b in d.links]
    lengths += [hi - lo for lo, hi in (s.span() for s in d.slides)]
    lengths += [float(np.linalg.norm(s.block - s.point)) for s in d.slides]
    scale = max(lengths, default=0.0) or 1.0
    doc = ezdxf.new("R2010", setup=True)
    doc.header["$INSUNITS"] = 0
    for name, colour in LAYERS.items():
        doc.layers.add(name, color=colour)
    msp = doc.modelspace()

    def xy(p: Array) -> tuple[float, float]:
        return float(p[0]), float(p[1])

    def dimension(p: Array, q: Array) -> None:
        if np.linalg.norm(q - p) > 0:
            msp.add_aligned_dim(p1=xy(p), p2=xy(q), distance=DIMENSION_OFFSET * scale,
                                dxfattribs={"layer": "DIMENSIONS"}).render()

    for name, p in d.pivots.items():
        layer = "GROUND_PIVOTS" if name in d.fixed else "MOVING_PIVOTS"
        msp.add_circle(xy(p), PIVOT_RADIUS * scale, dxfattribs={"layer": layer})
        msp.add_text(name, height=PIVOT_RADIUS * scale, dxfattribs={"layer": "LABELS"}).set_placement(
            xy(p + 1.5 * PIVOT_RADIUS * scale), align=TextEntityAlignment.BOTTOM_LEFT)
    for a, b in d.links:
        if a in d.fixed or b in d.fixed:
            msp.add_line(xy(d.pivots[a]), xy(d.pivots[b]), dxfattribs={"layer": "LINKS"})
        dimension(d.pivots[a], d.pivots[b])
    msp.add_lwpolyline([xy(p) for p in [*d.body, d.origin]], close=True, dxfattribs={"layer": "COUPLER"})
    msp.add_line(xy(d.origin), xy(d.origin + 2 * PIVOT_RADIUS * scale * d.x_axis), dxfattribs={"layer": "COUPLER"})
    for s in d.slides:
        u = s.direction if s.direction is not None else d.x_axis
        n = np.array([-u[1], u[0]])
        if s.direction is not None:
            lo, hi = s.span()
            margin = SLIDE_MARGIN * scale
            msp.add_line(xy(s.point + (lo - margin) * u), xy(s.point + (hi + margin) * u),
                         dxfattribs={"layer": "SLIDES"})
            dimension(s.point + lo * u, s.point + hi * u)
        half = 0.5 * np.array(BLOCK_SIZE) * scale
        corners = [s.block + i * half[0] * u + j * half[1] * n for i, j in ((1, 1), (-1, 1), (-1, -1), (1, -1))]
        msp.add_lwpolyline([xy(c) for c in corners], close=True, dxfattribs={"layer": "BLOCKS"})
    stream = io.StringIO()
    doc.write(stream)
    return stream.getvalue().encode("utf-8")
