"""A planar design as a DXF drawing for CAD (``motionsynth plot -o FILE.dxf``, ``design.dxf``).

The mechanism is drawn in one assembly pose, the nearest point of location 1, at true scale:
one drawing unit is one length unit of the request (the header's ``$INSUNITS`` is 0,
unitless, since a request names no unit).  Entities sit on named layers:

- ``GROUND_PIVOTS``: a circle at each fixed pivot (``O``, ``C``; a dyad's ``fixed_pivot``);
- ``MOVING_PIVOTS``: a circle at each moving pivot (``A``, ``B``; ``moving_pivot``);
- ``LINKS``: a line per link between pivots (4R: ground ``OC``, crank ``OA``, follower
  ``CB``; a dyad: its crank);
- ``COUPLER``: the moving body, a closed polyline through its moving pivots and the moving
  frame's origin, with the frame's x axis as a line;
- ``DIMENSIONS``: an aligned linear dimension of every link (4R: ground, crank, coupler
  ``AB``, follower; a dyad: its crank), whose measurement is the design's link length;
- ``LABELS``: the pivots' names.

Spherical and spatial chains are refused (:class:`NotPlanar`): their links are arcs on a
sphere and lines in space, which a flat drawing at true scale cannot hold.
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np

from solver.errors import NotPlanar
from solver.synthesis import motion as mo

MEDIA_TYPE = "application/dxf"

LAYERS = {"GROUND_PIVOTS": 3, "MOVING_PIVOTS": 1, "LINKS": 7, "COUPLER": 5, "DIMENSIONS": 8, "LABELS": 2}
"""Layer name -> ACI colour."""

PIVOT_RADIUS = 0.03
"""Pivot circles' radius, as a fraction of the longest link."""

DIMENSION_OFFSET = 0.08
"""How far a dimension line stands off its link, as a fraction of the longest link."""


def links_of(chain_closed: bool) -> list[tuple[str, str, str]]:
    """The dimensioned links ``(name, from, to)`` of a planar 4R or dyad: the names of
    the design's ``links`` (a dyad's: ``crank_length``)."""
    if chain_closed:
        return [("ground", "O", "C"), ("crank", "O", "A"), ("coupler", "A", "B"), ("follower", "C", "B")]
    return [("crank", "fixed_pivot", "moving_pivot")]


def pose_points(request: Any) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """The pivots (name -> (2,)), the moving frame's origin (2,) and x axis (2,) at the
    nearest point of location 1, in the request's units.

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
    D = fitted.near.D[:1]
    points, _ = mo.joint_points(fitted, D)
    R, t = mo.frames(fitted.chain, D, fitted.length)
    return {k: v[0] for k, v in points.items()}, t[0], R[0][:, 0]


def design_dxf(request: Any) -> bytes:
    """The DXF drawing (module docstring) of a validated evaluate request's planar design."""
    import ezdxf  # loaded with the first drawing, not with the app
    from ezdxf.enums import TextEntityAlignment

    pivots, origin, x_axis = pose_points(request)
    closed = "O" in pivots
    links = links_of(closed)
    longest = max(float(np.linalg.norm(pivots[b] - pivots[a])) for _, a, b in links)
    scale = longest if longest > 0 else 1.0
    doc = ezdxf.new("R2010", setup=True)
    doc.header["$INSUNITS"] = 0
    for name, colour in LAYERS.items():
        doc.layers.add(name, color=colour)
    msp = doc.modelspace()

    def xy(p: np.ndarray) -> tuple[float, float]:
        return float(p[0]), float(p[1])

    ground = ("O", "C") if closed else ("fixed_pivot",)
    for name, p in pivots.items():
        layer = "GROUND_PIVOTS" if name in ground else "MOVING_PIVOTS"
        msp.add_circle(xy(p), PIVOT_RADIUS * scale, dxfattribs={"layer": layer})
        msp.add_text(name, height=0.5 * PIVOT_RADIUS * scale * 2, dxfattribs={"layer": "LABELS"}).set_placement(
            xy(p + 1.5 * PIVOT_RADIUS * scale), align=TextEntityAlignment.BOTTOM_LEFT)
    for name, a, b in links:
        if name != "coupler":
            msp.add_line(xy(pivots[a]), xy(pivots[b]), dxfattribs={"layer": "LINKS"})
    body = [pivots["A"], pivots["B"]] if closed else [pivots["moving_pivot"]]
    msp.add_lwpolyline([xy(p) for p in [*body, origin]], close=True, dxfattribs={"layer": "COUPLER"})
    msp.add_line(xy(origin), xy(origin + 2 * PIVOT_RADIUS * scale * x_axis), dxfattribs={"layer": "COUPLER"})
    for _, a, b in links:
        if np.linalg.norm(pivots[b] - pivots[a]) > 0:
            msp.add_aligned_dim(p1=xy(pivots[a]), p2=xy(pivots[b]), distance=DIMENSION_OFFSET * scale,
                                dxfattribs={"layer": "DIMENSIONS"}).render()
    stream = io.StringIO()
    doc.write(stream)
    return stream.getvalue().encode("utf-8")
