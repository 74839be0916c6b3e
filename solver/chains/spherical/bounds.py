"""The axial chains' bound terms (spherical and spatial): axis directions in cones, link
angles, and for the spherical 4R the transmission angle and the crank's order
(:mod:`solver.synthesis.bounds` says what each term is)."""

from __future__ import annotations

from typing import Any

import numpy as np

from solver.algebra import matrix_from_quaternion
from solver.chains.bound_terms import (
    TRANSMISSION_MARGIN_DEG,
    CArray,
    Term,
    axis_direction,
    between_poses,
    cos_in_range,
    crank_steps,
    dyads_of,
    monotone_turns,
    unit_rows,
)
from solver.shared import Array


def axial_bound_terms(task: Any, bounds: Any, names: tuple[str, ...],
                      crank: bool) -> list[tuple[str, Term]]:
    """Spherical and spatial: the axes' directions and the link angles; with ``crank`` (the
    spherical chains, whose joints turn only) also the crank's order and the transmission
    angle."""
    chain = task.chain
    nd, nf, closed = chain.n_dyad, chain.family.n_frame, chain.closed
    terms: list[tuple[str, Term]] = []
    q = task.q[:, :4]
    R = matrix_from_quaternion(q / np.linalg.norm(q, axis=1, keepdims=True))

    def crank_at(P: CArray) -> tuple[CArray, CArray]:
        """The crank's fixed axis (B, 3) and the unit tangents (B, N, 3) normal to it toward
        its moving axis at each location's pose (spherical: the crank's angle)."""
        s1, w1 = axis_direction(P[:, 0], P[:, 1]), axis_direction(P[:, 2], P[:, 3])
        at = np.einsum("nij,bj->bni", R, w1)
        return s1, unit_rows(at - (at * s1[:, None]).sum(-1)[..., None] * s1[:, None])

    if "order" in names and crank:
        terms.append(("order", lambda P: monotone_turns(crank_steps(crank_at(P)[1], crank_at(P)[0]))))
    for name, offset in (("fixed_axis", 0), ("moving_axis", nf)):
        cone = getattr(bounds, name, None) if name in names else None
        if cone is None:
            continue
        axis = np.asarray(cone.axis, float) / np.linalg.norm(cone.axis)
        cos_h = np.cos(np.radians(cone.half_angle_deg))

        def directions(P: CArray, offset: int = offset, axis: Array = axis, cos_h: float = cos_h) -> CArray:
            d = np.stack([axis_direction(x[:, offset], x[:, offset + 1]) for x in dyads_of(P, nd)], 1)
            along = d @ axis
            return cos_h**2 - along * along

        terms.append((name, directions))
    if "twist_deg" in names and getattr(bounds, "twist_deg", None) is not None:
        lo, hi = bounds.twist_deg

        def twists(P: CArray) -> CArray:
            ds = dyads_of(P, nd)
            cos = [np.cos(d[:, 2 * nf]) for d in ds]
            if closed:
                s = [axis_direction(d[:, 0], d[:, 1]) for d in ds]
                w = [axis_direction(d[:, nf], d[:, nf + 1]) for d in ds]
                cos += [(s[0] * s[1]).sum(-1), (w[0] * w[1]).sum(-1)]
            return cos_in_range(np.stack(cos, -1), lo, hi)

        terms.append(("twist_deg", twists))
    if ("min_transmission_angle_deg" in names and closed and crank
            and getattr(bounds, "min_transmission_angle_deg", None) is not None):
        cos_min = np.cos(np.radians(bounds.min_transmission_angle_deg + TRANSMISSION_MARGIN_DEG))

        def transmission(P: CArray) -> CArray:
            d1, d2 = dyads_of(P, nd)
            s1, a1 = axis_direction(d1[:, 0], d1[:, 1]), d1[:, 4]
            w1, w2 = axis_direction(d1[:, 2], d1[:, 3]), axis_direction(d2[:, 2], d2[:, 3])
            s2, a2 = axis_direction(d2[:, 0], d2[:, 1]), d2[:, 4]
            sin1 = np.sqrt(np.sin(a1) ** 2)[:, None, None]
            crank = np.cos(a1)[:, None, None] * s1[:, None] + sin1 * between_poses(crank_at(P)[1])
            cos_c = (w1 * w2).sum(-1)[:, None]  # coupler
            cos_f, sin_f = np.cos(a2)[:, None], np.sqrt(np.sin(a2) ** 2)[:, None]  # follower
            cos_d = (crank * s2[:, None]).sum(-1)
            cos = (cos_d - cos_c * cos_f) / (np.sqrt(1 - cos_c * cos_c) * sin_f)
            return cos * cos - cos_min**2

        terms.append(("min_transmission_angle_deg", transmission))
    return terms
