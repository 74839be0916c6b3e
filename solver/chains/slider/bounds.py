"""The slider chains' bound terms: the slider's line (its direction within a cone, its point
within a box or a circle) and the pivots, as :mod:`solver.synthesis.bounds` takes them.

A line is held by its frame's parameters ``(alpha, l)``: direction ``d = (cos alpha, sin alpha)``
and the point ``l n(alpha)`` (:mod:`solver.chains.slider.family`), in the frame the dyad
defines it in (world: PR; moving frame: RP).

- ``line_direction`` (a cone: a direction ``c`` and a half angle ``h``, the line taken in
  either sense): ``g = cos^2(h) - (d . c)^2 <= 0``;
- ``line_point`` (a region): the line's point nearest the region's centre,
  ``l n + ((m - l n) . d) d`` for the centre ``m``, lies in the region; for a circle this is
  exactly that the line meets the disc;
- ``fixed_pivot``, ``moving_pivot``: the dyads' pivots, as the planar chains take them
  (a PR dyad's pin is its moving pivot, an RP dyad's pivot its fixed one; a slider
  four-bar's crank adds ``O`` and ``A``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from solver.chains.bound_terms import CArray, Term, in_region
from solver.shared import Array


def slider_bound_terms(task: Any, bounds: Any, names: tuple[str, ...], fam: Any, at: int,
                       crank: bool) -> list[tuple[str, Term]]:
    """Bound terms of a slider dyad whose parameters start at column ``at`` (0: a dyad; 5: a
    slider four-bar's driven dyad, whose crank, with ``crank``, is columns 0-4).

    ``fam`` is the slider dyad's :class:`solver.chains.slider.family.SliderFamily`.
    """
    L, centre = task.length, task.centre
    world_line = fam.line == slice(0, 2)
    line = slice(at + fam.line.start, at + fam.line.stop)
    pivot = slice(at + fam.pivot.start, at + fam.pivot.stop)
    terms: list[tuple[str, Term]] = []

    def wanted(name: str) -> Any:
        return getattr(bounds, name, None) if name in names else None

    cone = wanted("line_direction")
    if cone is not None:
        c = np.asarray(cone.direction, float) / np.linalg.norm(cone.direction)
        cos_h = np.cos(np.radians(cone.half_angle_deg))

        def directions(P: CArray) -> CArray:
            alpha = P[:, line.start]
            along = np.cos(alpha) * c[0] + np.sin(alpha) * c[1]
            return (cos_h**2 - along * along)[:, None]

        terms.append(("line_direction", directions))
    through = wanted("line_point")
    if through is not None:
        m_user = (np.asarray(through.circle.centre, float) if through.circle is not None
                  else np.mean(np.asarray(through.box, float), 0))
        shift = centre if world_line else None
        m = m_user / L - (shift if shift is not None else 0.0)  # solver frame and units

        def points(P: CArray) -> CArray:
            alpha, l = P[:, line.start], P[:, line.start + 1]
            d = np.stack([np.cos(alpha), np.sin(alpha)], -1)
            foot = l[:, None] * np.stack([-np.sin(alpha), np.cos(alpha)], -1)
            near = foot + ((m - foot) * d).sum(-1)[:, None] * d
            return in_region(near[:, None, :], through, L, shift)

        terms.append(("line_point", points))
    # Pivots: (name, columns, sign, world) of each dyad's fixed and moving pivot.
    pivots: list[tuple[str, slice, float, bool]] = []
    if crank:
        pivots += [("fixed_pivot", slice(0, 2), 1.0, True), ("moving_pivot", slice(2, 4), -1.0, False)]
    pivots.append(("moving_pivot", pivot, -1.0, False) if world_line else ("fixed_pivot", pivot, 1.0, True))
    for name in ("fixed_pivot", "moving_pivot"):
        region = wanted(name)
        mine = [(cols, sign, world) for n, cols, sign, world in pivots if n == name]
        if region is None or not mine:
            continue

        def held(P: CArray, region: Any = region, mine: list[tuple[slice, float, bool]] = mine) -> CArray:
            world = mine[0][2]
            shift: Array | None = centre if world else None
            return in_region(np.stack([sign * P[:, cols] for cols, sign, _ in mine], 1), region, L, shift)

        terms.append((name, held))
    return terms
