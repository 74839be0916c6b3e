"""Rotations and spatial displacements as users write them, validated at the boundary.

A spherical location is one rotation, given in exactly one of three formats:

- ``{"axis": [x, y, z], "angle_deg": a}``: a rotation by ``a`` degrees about ``axis``
  (any non-zero length; it is normalised);
- ``{"quaternion": [x, y, z, w]}``: the unit quaternion, **vector first, scalar last**, as in
  eq. (2) of the paper, ``(s sin(t/2), cos(t/2))``; ``q`` and ``-q`` are the same rotation;
- ``{"matrix": [[...], [...], [...]]}``: the 3x3 rotation matrix, rows first, mapping
  moving-frame coordinates to world coordinates (``X = A x``).

A spatial location adds ``"translation": [dx, dy, dz]`` (the moving frame's origin in the
world, ``X = A x + d``) to any of these, or is one ``{"matrix": 4x4}`` homogeneous transform
``[[A, d], [0 0 0 1]]``.

Tolerances (see the constants): a quaternion whose norm is within
:data:`QUATERNION_NORM_TOLERANCE` of 1 is normalised, a farther one is rejected; a matrix
within :data:`MATRIX_TOLERANCE` of a rotation (orthonormal, determinant +1) is projected onto
the nearest rotation, a farther one is rejected.  Every rejection is a ``ValueError`` raised
in a model validator, so pydantic reports it at the location's path (``locations.3``) with
the reason.
"""

from __future__ import annotations

from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, PrivateAttr, Strict, model_validator

from solver.algebra import quaternion_from_axis_angle, quaternion_from_matrix
from solver.shared import Array

AXIS_MIN_NORM = 1e-9
"""An axis or direction shorter than this is 'zero' and rejected (it names no direction)."""

QUATERNION_NORM_TOLERANCE = 1e-2
"""A quaternion with ``| |q| - 1 | <= 1e-2`` is normalised; a farther one is rejected.

Quaternions typed with three or four decimals are off by up to about 2e-3; a norm off by more
than 1% is a mistake (a wrong component or a non-rotation), not rounding."""

MATRIX_TOLERANCE = 1e-3
"""A matrix with ``max |A^T A - I| <= 1e-3`` and ``|det A - 1| <= 1e-3`` is projected onto the
nearest rotation (by SVD); a farther one is rejected.  Four printed decimals give about 1e-4."""

HOMOGENEOUS_ROW_TOLERANCE = 1e-9
"""The last row of a 4x4 homogeneous matrix must be ``(0, 0, 0, 1)`` to within this."""

MAX_MAGNITUDE = 1e12
"""The largest magnitude of any number in a location or design: squares and products of such
numbers stay far inside a double's range, while 1e12 of any length unit (or degrees) is past
anything a mechanism needs.  A number beyond it is a 422 naming its field, not an overflow."""

Finite = Annotated[
    float, Strict(), Field(allow_inf_nan=False, ge=-MAX_MAGNITUDE, le=MAX_MAGNITUDE)
]
"""A finite number of a location or design, at most :data:`MAX_MAGNITUDE` in magnitude;
strict: a string (``"4.0"``) or a boolean (``true``, which would read as 1) is refused."""


def _whole(value: Any) -> Any:
    # A bool is an int to Python (and a Literal[1, -1] takes true as 1): refused first.
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError("Input should be 1 or -1 (an integer)")
    return value


Branch = Annotated[Literal[1, -1], BeforeValidator(_whole)]
"""A closed chain's assembly branch, strict as :data:`Finite` is."""
Vec3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]
Vec4 = Annotated[list[Finite], Field(min_length=4, max_length=4)]
MatrixRows = Annotated[
    list[Annotated[list[Finite], Field(min_length=3, max_length=4)]],
    Field(min_length=3, max_length=4),
]


# -- checks at the boundary: plain functions raising ValueError ----------------------------------
def unit_vector(v: Any, what: str = "axis") -> Array:
    """``v / |v|`` for a 3-vector; ``ValueError`` naming ``what`` when ``v`` is (nearly) zero.

    Parameters
    ----------
    v : array_like, shape (3,)
    what : str
        The field's name in the message.

    Returns
    -------
    ndarray, shape (3,)
    """
    v = np.asarray(v, dtype=float)
    if v.shape != (3,):
        raise ValueError(f"{what} must have 3 components, got shape {v.shape}")
    norm = float(np.linalg.norm(v))
    if not norm > AXIS_MIN_NORM:
        raise ValueError(f"{what} is zero (norm {norm:.3g}): it names no direction")
    return v / norm


def check_quaternion(q: Any, what: str = "quaternion") -> Array:
    """A unit quaternion ``(x, y, z, w)``, scalar last, from a nearly unit one.

    Raises ``ValueError`` when ``| |q| - 1 | > QUATERNION_NORM_TOLERANCE``.

    Parameters
    ----------
    q : array_like, shape (4,)

    Returns
    -------
    ndarray, shape (4,)
    """
    q = np.asarray(q, dtype=float)
    if q.shape != (4,):
        raise ValueError(f"{what} must have 4 components [x, y, z, w], got shape {q.shape}")
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise ValueError(
            f"{what} is not a unit quaternion: its norm is {norm:.6g}, more than "
            f"{QUATERNION_NORM_TOLERANCE:g} from 1 (components are [x, y, z, w], scalar last)"
        )
    return q / norm


def check_rotation_matrix(a: Any, what: str = "matrix") -> Array:
    """The rotation nearest to a nearly orthonormal 3x3 matrix with determinant +1.

    Raises ``ValueError`` naming the reason (shape, not orthonormal, a reflection) when ``a``
    is farther than :data:`MATRIX_TOLERANCE` from a rotation.

    Parameters
    ----------
    a : array_like, shape (3, 3)

    Returns
    -------
    ndarray, shape (3, 3)
        ``U V^T`` of the SVD ``a = U S V^T``: the nearest rotation in the Frobenius norm.
    """
    a = np.asarray(a, dtype=float)
    if a.shape != (3, 3):
        raise ValueError(f"{what} must be 3x3, got shape {a.shape}")
    det = float(np.linalg.det(a))
    if det < 0:
        raise ValueError(f"{what} is not a rotation: its determinant is {det:.6g} < 0 (a reflection)")
    err = float(np.abs(a.T @ a - np.eye(3)).max())
    if err > MATRIX_TOLERANCE:
        raise ValueError(
            f"{what} is not a rotation: max |A^T A - I| = {err:.3g} exceeds {MATRIX_TOLERANCE:g} "
            "(its rows and columns must be orthonormal)"
        )
    if abs(det - 1.0) > MATRIX_TOLERANCE:
        raise ValueError(f"{what} is not a rotation: det = {det:.6g}, not 1 within {MATRIX_TOLERANCE:g}")
    u, _, vt = np.linalg.svd(a)
    return u @ vt


def _matrix_shape(rows: list[list[float]]) -> tuple[int, ...]:
    lengths = {len(r) for r in rows}
    return (len(rows), lengths.pop()) if len(lengths) == 1 else (len(rows), -1)


# -- location models ------------------------------------------------------------------------------
class SphericalLocation(BaseModel):
    """One rotation of the workpiece: axis and angle, a quaternion, or a 3x3 matrix.

    Exactly one format: ``axis`` with ``angle_deg``, or ``quaternion`` ([x, y, z, w], scalar
    last, as in the paper's eq. 2), or ``matrix`` (3x3, moving-frame to world).
    """

    model_config = ConfigDict(extra="forbid")
    axis: Vec3 | None = Field(None, description="Rotation axis (normalised; not zero), with angle_deg.")
    angle_deg: Finite | None = Field(None, description="Rotation angle about axis, degrees.")
    quaternion: Vec4 | None = Field(
        None, description="Unit quaternion [x, y, z, w], scalar last (paper eq. 2)."
    )
    matrix: MatrixRows | None = Field(None, description="3x3 rotation matrix, rows first.")

    _rotation: Array = PrivateAttr(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))

    _allow_homogeneous: ClassVar[bool] = False  # whether a 4x4 matrix is a format

    @model_validator(mode="after")
    def _one_rotation(self) -> SphericalLocation:
        given = [name for name, value in (("axis", self.axis), ("quaternion", self.quaternion),
                                          ("matrix", self.matrix)) if value is not None]
        if (self.axis is None) != (self.angle_deg is None):
            raise ValueError("axis and angle_deg go together: give both or neither")
        if len(given) != 1:
            raise ValueError(
                "give exactly one rotation format: axis with angle_deg, quaternion, or matrix"
                + (f" (got {' and '.join(given)})" if given else " (got none)")
            )
        translation = None
        if self.axis is not None and self.angle_deg is not None:
            q = quaternion_from_axis_angle(unit_vector(self.axis, "axis"), np.radians(self.angle_deg))
        elif self.quaternion is not None:
            q = check_quaternion(self.quaternion)
        else:
            assert self.matrix is not None
            shape = _matrix_shape(self.matrix)
            if shape == (4, 4) and self._allow_homogeneous:
                a = np.asarray(self.matrix, dtype=float)
                row = a[3]
                if np.abs(row - [0.0, 0.0, 0.0, 1.0]).max() > HOMOGENEOUS_ROW_TOLERANCE:
                    raise ValueError(f"a 4x4 matrix must end with the row [0, 0, 0, 1], got {row.tolist()}")
                q = quaternion_from_matrix(check_rotation_matrix(a[:3, :3], "matrix[:3, :3]"))
                translation = a[:3, 3]
            elif shape != (3, 3):
                want = "3x3 (or 4x4 homogeneous)" if self._allow_homogeneous else "3x3"
                got = "ragged rows" if shape[1] < 0 else f"{shape[0]}x{shape[1]}"
                raise ValueError(f"matrix must be {want}, got {got}")
            else:
                q = quaternion_from_matrix(check_rotation_matrix(self.matrix))
        self._rotation = q
        self._check_translation(translation)
        return self

    def _check_translation(self, from_matrix: Array | None) -> None:
        """Hook for :class:`SpatialLocation`; a spherical location has no translation."""

    @property
    def rotation(self) -> Array:
        """The validated unit quaternion ``(x, y, z, w)``, shape (4,)."""
        return self._rotation


class SpatialLocation(SphericalLocation):
    """One spatial displacement: a rotation (any spherical format) and ``translation``, or
    one 4x4 homogeneous ``matrix`` ``[[A, d], [0, 0, 0, 1]]``.  ``X = A x + d``."""

    translation: Vec3 | None = Field(
        None, description="The moving frame's origin in the world (X = A x + d); a length."
    )
    _translation: Array = PrivateAttr(default_factory=lambda: np.zeros(3))

    _allow_homogeneous: ClassVar[bool] = True

    def _check_translation(self, from_matrix: Array | None) -> None:
        if from_matrix is not None:
            if self.translation is not None:
                raise ValueError("a 4x4 matrix already holds the translation: do not give translation too")
            self._translation = np.asarray(from_matrix, dtype=float)
        elif self.translation is None:
            raise ValueError("a spatial location needs a translation (or a 4x4 homogeneous matrix)")
        else:
            self._translation = np.asarray(self.translation, dtype=float)

    @property
    def translation_vector(self) -> Array:
        """The validated translation ``d``, shape (3,)."""
        return self._translation


SPHERICAL_FORMATS = {
    "axis_angle": {"axis": "unit vector (normalised)", "angle_deg": "degrees"},
    "quaternion": {"quaternion": "[x, y, z, w], scalar last (unit; normalised within 1e-2)"},
    "matrix": {"matrix": "3x3 rotation, rows first (orthonormal within 1e-3, det +1)"},
}
"""The spherical location formats, as ``GET /v1/chains`` lists them."""

SPATIAL_FORMATS = {
    **{name: {**fields, "translation": "length"} for name, fields in SPHERICAL_FORMATS.items()},
    "homogeneous": {"matrix": "4x4 [[A, d], [0, 0, 0, 1]]; d is a length"},
}
"""The spatial location formats: a rotation plus a translation, or a 4x4 matrix."""
