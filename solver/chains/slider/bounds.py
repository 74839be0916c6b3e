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

A slider four-bar (crank ``O = u``, ``A = -v``, length ``a``: columns 0-4) also takes:

- ``link_length``: ``(lo^2 - l^2) / hi^2 <= 0`` and ``(l^2 - hi^2) / hi^2 <= 0`` for its
  three links (:func:`slider_links`): the crank ``a``; the coupler ``|A - B|`` (RRRP) or
  the ground ``|O - C|`` (RRPR); and the offset ``e``, signed, whose square is taken: the
  distance ``n(alpha) . O - l`` of ``O`` from the slide (RRRP, world), or
  ``n(beta) . A - l`` of ``A`` from the coupler's line (RRPR, moving frame);
- ``min_transmission_angle_deg``: ``cos^2(mu) - cos^2(mu_min) <= 0`` at the crank angles
  nearest each location's pose and seven between consecutive ones, as the 4R's
  (:mod:`solver.chains.planar.bounds`), with ``A`` on the crank's circle there.  ``mu`` is
  the angle between the coupler's link from ``A`` and the slide's normal
  (:mod:`solver.chains.slider.loop`), and the component of that link along the normal is
  the driven joint's distance from ``A`` across the line: ``cos(mu) = (l - n . A) / |A - B|``
  (RRRP: ``B`` lies on the world line ``n . x = l``), ``cos(mu) = -e / |C - A|`` (RRPR:
  ``C`` lies on the coupler's line, ``A`` at the offset ``e`` from it).  Both are smooth in
  the design and need no assembly branch.

A PRRP (two PR dyads, columns 0-3 and 4-7, pins ``B_i = -v_i``, lines ``n_i . x = l_i``)
takes them too (:func:`prrp_bound_terms`):

- ``link_length``: its one link, the coupler ``c = |B1 - B2|`` (moving frame); the slides'
  strokes and the lines' places are not links;
- ``min_transmission_angle_deg``: ``cos^2(mu) - cos^2(mu_min) <= 0`` at the first slide's
  place ``s_k = d1 . B1_k`` nearest each location's pose of ``B1``.  ``mu`` is the angle at
  ``B2`` between ``B2 - B1`` and ``n2`` (:mod:`solver.chains.slider.prrp`); its component
  along ``n2`` is ``B1``'s distance across the second line, so with ``B1 = l1 n1 + s d1``,
  ``cos(mu) = (l2 - l1 n2 . n1 - s n2 . d1) / c``: affine in ``s``, so over a stretch of the
  slide its extremes are at the stretch's ends, and the locations' places are all the
  samples there are (no samples between, unlike a crank's).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from solver.chains.bound_terms import (
    TRANSMISSION_MARGIN_DEG,
    CArray,
    Term,
    between_poses,
    in_region,
    squared,
    squared_in_range,
)
from solver.chains.planar.bounds import crank_directions
from solver.shared import Array


def slider_links(P: CArray, fam: Any) -> CArray:
    """A slider four-bar's three links (B, 3), solver units, of parameters ``P`` (B, 9):
    the crank ``a``, the coupler ``|A - B|`` (RRRP) or the ground ``|O - C|`` (RRPR), and the
    signed offset ``e`` (module docstring; the readable design's ``offset``, and the length
    the mobility class compares, :func:`solver.chains.slider.loop.slider_class`).

    Written with analytic operations only, so that complex steps pass through it; the
    link lengths are ``sqrt`` of squares (the principal root: a real design's lengths).
    """
    line = slice(5 + fam.line.start, 5 + fam.line.stop)
    angle, l = P[:, line.start], P[:, line.start + 1]
    n = np.stack([-np.sin(angle), np.cos(angle)], -1)
    if fam.line == slice(0, 2):  # RRRP: the pin B = -v2, the world line; O from it
        other = squared(P[:, 2:4] - P[:, 7:9])
        e = (n * P[:, 0:2]).sum(-1) - l
    else:  # RRPR: C = u2; A = -v from the coupler's line (moving frame)
        other = squared(P[:, 0:2] - P[:, 5:7])
        e = -(n * P[:, 2:4]).sum(-1) - l
    return np.stack([np.sqrt(P[:, 4] * P[:, 4]), np.sqrt(other), e], -1)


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
    if crank and wanted("link_length") is not None:
        lo, hi = bounds.link_length

        def lengths(P: CArray) -> CArray:
            return squared_in_range(slider_links(P, fam) ** 2 * L * L, lo, hi)

        terms.append(("link_length", lengths))
    if crank and wanted("min_transmission_angle_deg") is not None:
        cos_min = np.cos(np.radians(bounds.min_transmission_angle_deg + TRANSMISSION_MARGIN_DEG))

        def transmission(P: CArray) -> CArray:
            a = np.sqrt(P[:, 4] * P[:, 4])[:, None, None]
            A = P[:, None, 0:2] + a * between_poses(crank_directions(task, P))  # (B, K, 2) world
            angle, l = P[:, line.start, None], P[:, line.start + 1, None]
            if world_line:  # cos = (l - n . A) / |A - B|
                n = np.stack([-np.sin(angle), np.cos(angle)], -1)
                cos2 = (l - (n * A).sum(-1)) ** 2 / squared(P[:, 2:4] - P[:, 7:9])[:, None]
            else:  # cos = -e / |C - A|
                cos2 = slider_links(P, fam)[:, 2:3] ** 2 / squared(P[:, None, 5:7] - A)
            return cos2 - cos_min**2

        terms.append(("min_transmission_angle_deg", transmission))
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


def prrp_bound_terms(task: Any, bounds: Any, names: tuple[str, ...]) -> list[tuple[str, Term]]:
    """A PRRP's ``link_length`` and ``min_transmission_angle_deg`` terms, of its parameters
    ``P`` (B, 8) (module docstring): (B, 2) and (B, N) for ``N`` locations."""
    L = task.length
    terms: list[tuple[str, Term]] = []

    def coupler2(P: CArray) -> CArray:
        return squared(P[:, 2:4] - P[:, 6:8])  # (B,) solver units

    if "link_length" in names and getattr(bounds, "link_length", None) is not None:
        lo, hi = bounds.link_length
        terms.append(("link_length", lambda P: squared_in_range(coupler2(P)[:, None] * L * L, lo, hi)))
    if "min_transmission_angle_deg" in names and getattr(bounds, "min_transmission_angle_deg", None) is not None:
        cos_min = np.cos(np.radians(bounds.min_transmission_angle_deg + TRANSMISSION_MARGIN_DEG))
        origin, R = task.chain.family.poses(task.q)  # (N, 2), (N, 2, 2)

        def transmission(P: CArray) -> CArray:
            a1, l1, a2, l2 = (P[:, k, None] for k in (0, 1, 4, 5))
            B1 = origin[None] + np.einsum("nij,bj->bni", R, -P[:, 2:4])  # (B, N, 2) world
            s = np.cos(a1) * B1[..., 0] + np.sin(a1) * B1[..., 1]  # d1 . B1_k
            # n2 . n1 = cos(a2 - a1), n2 . d1 = -sin(a2 - a1)
            across = l2 - l1 * np.cos(a2 - a1) + s * np.sin(a2 - a1)
            return across * across / coupler2(P)[:, None] - cos_min**2

        terms.append(("min_transmission_angle_deg", transmission))
    return terms
