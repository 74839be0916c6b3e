"""The planar chains' bound terms: pivots in boxes or circles, link lengths, the 4R's
transmission angle and the crank's order (:mod:`solver.synthesis.bounds` says what each
term is)."""

from __future__ import annotations

from typing import Any

import numpy as np

from solver.chains.bound_terms import (
    TRANSMISSION_MARGIN_DEG,
    CArray,
    Term,
    between_poses,
    crank_steps,
    dyads_of,
    in_region,
    monotone_turns,
    squared,
    squared_in_range,
    unit_rows,
)
from solver.shared import Array


def crank_directions(task: Any, P: CArray) -> CArray:
    """The crank's unit directions (B, N, 2) from ``O = u`` to ``A = -v`` (its dyad, columns
    0-4 of ``P`` (B, n)) at each location's pose: the crank angles nearest the task."""
    origin, R = task.chain.family.poses(task.q)  # (N, 2), (N, 2, 2)
    at = origin[None] + np.einsum("nij,bj->bni", R, -P[:, 2:4])
    return unit_rows(at - P[:, None, 0:2])


def planar_bound_terms(task: Any, bounds: Any, names: tuple[str, ...]) -> list[tuple[str, Term]]:
    nd, L, centre = task.chain.n_dyad, task.length, task.centre
    closed = task.chain.closed
    terms: list[tuple[str, Term]] = []

    def crank_at(P: CArray) -> CArray:
        return crank_directions(task, P)

    if "order" in names:
        terms.append(("order", lambda P: monotone_turns(crank_steps(crank_at(P)))))
    # Fixed pivots u are world points (the frame's centre applies); moving pivots are -v.
    for name, sign, cols, shift in (("fixed_pivot", 1.0, slice(0, 2), centre),
                                    ("moving_pivot", -1.0, slice(2, 4), None)):
        region = getattr(bounds, name, None) if name in names else None
        if region is None:
            continue

        def pivots(P: CArray, region: Any = region, sign: float = sign, cols: slice = cols,
                   shift: Array | None = shift) -> CArray:
            return in_region(np.stack([sign * d[:, cols] for d in dyads_of(P, nd)], 1), region, L, shift)

        terms.append((name, pivots))
    if "link_length" in names and getattr(bounds, "link_length", None) is not None:
        lo, hi = bounds.link_length

        def lengths(P: CArray) -> CArray:
            ds = dyads_of(P, nd)
            sq = [d[:, 4] ** 2 for d in ds]
            if closed:
                (u1, v1), (u2, v2) = (ds[0][:, 0:2], ds[0][:, 2:4]), (ds[1][:, 0:2], ds[1][:, 2:4])
                sq += [squared(u2 - u1), squared(v1 - v2)]
            return squared_in_range(np.stack(sq, -1) * L * L, lo, hi)

        terms.append(("link_length", lengths))
    if (closed and "min_transmission_angle_deg" in names
            and getattr(bounds, "min_transmission_angle_deg", None) is not None):
        cos_min = np.cos(np.radians(bounds.min_transmission_angle_deg + TRANSMISSION_MARGIN_DEG))

        def transmission(P: CArray) -> CArray:
            d1, d2 = dyads_of(P, nd)
            O, A, a = d1[:, None, 0:2], -d1[:, 2:4], d1[:, 4]
            C, B, b = d2[:, None, 0:2], -d2[:, 2:4], d2[:, 4]
            crank = O + np.sqrt(a * a)[:, None, None] * between_poses(crank_at(P))
            c2, f2 = squared(A - B)[:, None], (b * b)[:, None]
            cos = (c2 + f2 - squared(crank - C)) / (2 * np.sqrt(c2) * np.sqrt(f2))
            return cos * cos - cos_min**2

        terms.append(("min_transmission_angle_deg", transmission))
    return terms
