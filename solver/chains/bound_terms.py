"""The pieces the families write their bound terms with (:mod:`solver.synthesis.bounds`).

A bound term is a smooth function ``g(P)`` of a batch of designs ``P`` (B, n), complex so that
its gradient comes by complex-step differentiation: every piece here uses analytic operations
only (no ``abs``, no branches).  Each family builds its terms from these
(:meth:`Family.bound_terms <solver.chains.protocol.Family.bound_terms>`).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from solver.shared import Array

CArray = NDArray[np.complex128]
Term = Callable[[CArray], CArray]
"""A bound term: ``g(P)`` of a batch of designs, each row's values ``<= 0`` where it holds."""

BISECTIONS = 3
"""The transmission angle is penalised at ``2^BISECTIONS - 1`` crank angles between
consecutive locations."""


TRANSMISSION_MARGIN_DEG = 1.0
"""The penalty aims this much inside the transmission-angle bound: the simulated motion
between its samples dips a little lower."""


def squared(x: CArray) -> CArray:
    """``x . x`` over the last axis, without conjugation (analytic)."""
    return (x * x).sum(-1)


def unit_rows(x: CArray) -> CArray:
    return x / np.sqrt(squared(x))[..., None]


def axis_direction(lam: CArray, beta: CArray) -> CArray:
    """``(sin b cos l, sin b sin l, cos b)`` (..., 3)."""
    return np.stack([np.sin(beta) * np.cos(lam), np.sin(beta) * np.sin(lam), np.cos(beta)], -1)


def between_poses(t: CArray) -> CArray:
    """Unit directions (B, K, d) at location directions ``t`` (B, N, d) and
    ``2^BISECTIONS - 1`` points between consecutive ones, by repeated bisection of the
    shorter arc."""
    ends = [t[:, :-1], t[:, 1:]]  # the arcs' ends, split in halves BISECTIONS times
    out = [t]
    for _ in range(BISECTIONS):
        mids = [unit_rows(a + b) for a, b in itertools.pairwise(ends)]
        out += mids
        ends = [x for pair in zip(ends[:-1], mids) for x in pair] + [ends[-1]]
    return np.concatenate(out, 1)


def in_region(points: CArray, region: Any, length: float, centre: Array | None) -> CArray:
    """Scaled ``g`` (B, 4K or K) of points (B, K, 2), solver units, against a region given in
    the user's units (``centre``: the solver's origin in the user's frame, scaled)."""
    p = points * length if centre is None else (points + centre) * length
    if region.box is not None:
        lo, hi = np.asarray(region.box[0], float), np.asarray(region.box[1], float)
        h = float((hi - lo).min()) / 2
        return np.concatenate([(lo - p) / h, (p - hi) / h], -1).reshape(len(p), -1)
    c, r = np.asarray(region.circle.centre, float), float(region.circle.radius)
    return (squared(p - c) - r * r) / (r * r)


def squared_in_range(sq: CArray, lo: float, hi: float) -> CArray:
    return np.concatenate([(lo * lo - sq) / (hi * hi), (sq - hi * hi) / (hi * hi)], -1)


def cos_in_range(cos: CArray, lo_deg: float, hi_deg: float) -> CArray:
    lo, hi = np.cos(np.radians(lo_deg)), np.cos(np.radians(hi_deg))
    return np.concatenate([cos - lo, hi - cos], -1)


def crank_steps(t: CArray, axis: CArray | None = None) -> CArray:
    """Signed turns (B, N - 1) from each unit direction ``t`` (B, N, d) to the next, the
    shorter way: ``2 atan(sin / (1 + cos))`` (analytic; ``sin`` about ``axis`` (B, 3) in 3D)."""
    a, b = t[:, :-1], t[:, 1:]
    if axis is None:
        sin = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    else:
        sin = (np.cross(a, b) * axis[:, None]).sum(-1)
    return 2 * np.arctan(sin / (1 + (a * b).sum(-1)))


def monotone_turns(steps: CArray) -> CArray:
    """Scaled ``g`` (B, N) of crank turns that all go one way and add up to less than a
    turn: ``-d step_i / pi <= 0`` and ``(d sum steps - 2 pi) / pi <= 0``, with ``d`` the
    sense of their sum (the sense the motion mostly goes)."""
    d = np.where(steps.sum(1).real >= 0, 1.0, -1.0)[:, None]
    forward = d * steps
    return np.concatenate([-forward / np.pi, (forward.sum(1, keepdims=True) - 2 * np.pi) / np.pi], 1)


def dyads_of(P: CArray, nd: int) -> list[CArray]:
    return [P[:, k : k + nd] for k in range(0, P.shape[1], nd)]
