"""Errors a designer reads: how far, in the task's length unit and in degrees, a design
misses each location at its nearest point.

The objective is a sum of squared image-space distances, which mixes rotation and
translation through the characteristic length ``L``.  Here the achieved pose (the nearest
manifold point) and the desired one are compared as rigid motions:

- ``position_error``: ``|t_desired - t_achieved|``, the distance between the moving
  frame's origins, in the request's length unit (planar and spatial chains);
- ``position_error_deg`` (spherical chains, which have no lengths): the angle between the
  desired and the achieved place of the moving frame's pole, the point ``(0, 0, 1)`` of the
  moving frame on the unit sphere;
- ``angle_error_deg``: the angle of the relative rotation ``R_desired^T R_achieved``.

Both are invariant under a rigid motion of the world, so they are the same in the user's
frame and the solver's (``options.frame = "centred"`` only moves the world origin).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from solver.chains.protocol import Family
from solver.shared import Array

POLE = np.array([0.0, 0.0, 1.0])
"""The moving frame's point whose place measures a spherical location's position error."""


def rotation_angles(Ra: Array, Rb: Array) -> Array:
    """Angles (N,) in degrees of the relative rotations ``Ra^T Rb`` of rotations (N, k, k),
    k = 2 or 3: ``atan2(|R - R^T|_F / (2 sqrt 2), (tr R - k + 2) / 2)``, accurate at small
    angles, where ``arccos`` of the trace alone loses half the digits."""
    R = np.einsum("nji,njk->nik", Ra, Rb)
    k = R.shape[-1]
    sin = np.linalg.norm(R - R.transpose(0, 2, 1), axis=(1, 2)) / (2 * np.sqrt(2))
    cos = (np.trace(R, axis1=1, axis2=2) - k + 2) / 2
    return np.degrees(np.arctan2(sin, cos))


def location_errors(family: Family, q: Array, D: Array, length: float) -> list[dict[str, float]]:
    """Per location, the position and angle errors (module docstring) of achieved image
    points ``D`` (N, k) against desired ones ``q`` (N, k), both with translations divided by
    ``length``."""
    Rq, tq = family.frames(q, length)
    RD, tD = family.frames(D, length)
    angle = rotation_angles(Rq, RD)
    if family.origins(q) is None:
        pq, pD = Rq @ POLE, RD @ POLE
        cos = np.einsum("ni,ni->n", pq, pD)
        sin = np.linalg.norm(np.cross(pq, pD), axis=1)
        return [{"position_error_deg": float(p), "angle_error_deg": float(a)}
                for p, a in zip(np.degrees(np.arctan2(sin, cos)), angle)]
    position = np.linalg.norm(tq - tD, axis=1)
    return [{"position_error": float(p), "angle_error_deg": float(a)} for p, a in zip(position, angle)]


def error_summary(locations: list[dict[str, Any]]) -> dict[str, float]:
    """A solution's ``errors``: the maxima and RMS over its ``locations`` rows
    (:func:`location_errors`) of ``position_max``, ``position_rms``, ``angle_max_deg`` and
    ``angle_rms_deg`` (spherical: ``position_max_deg``, ``position_rms_deg``)."""
    out = {}
    for field, name, unit in (("position_error", "position", ""),
                              ("position_error_deg", "position", "_deg"),
                              ("angle_error_deg", "angle", "_deg")):
        if locations and field in locations[0]:
            v = np.array([row[field] for row in locations])
            out[f"{name}_max{unit}"] = float(v.max())
            out[f"{name}_rms{unit}"] = float(np.sqrt(np.mean(v**2)))
    return out
