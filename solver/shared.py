"""Types and tolerances that every layer of the solver shares; it imports nothing of the package.

The nearest points of a manifold (:class:`Nearest`) are what the chains' kernels return and
what the nearest-point search, the descent and the reports pass on, so they are defined
here, below all of them, with the Newton tolerances that every implementation of the
inner problem (the numpy reference and the compiled kernels) must share to agree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
"""A float64 array; docstrings give its shape."""

MAX_HALVINGS = 6
"""Step halvings per Newton step before a point is left where it is (blocked or converged)."""

CIRCUIT_HALVINGS = 4
"""Step halvings on a closed chain's circuit (each trial is projected, which costs more)."""

GRID_DEFAULT = {"refined": {False: 24, True: 180}, "grid": {False: 360, True: 3600}}
"""Joint grid points per angle (:mod:`solver.nearest.points`): by mode, then by closed chain
(one angle) or not (two); here for the compiled 4R objective too."""

CANDIDATES = 4
"""Grid basins refined per point in the refined mode."""

NEWTON_MAX_STEPS = 25
"""Newton steps on one point's joints at most."""

NEWTON_TOL = 1e-13
"""Newton stops when a step would lower a distance by less than this (absolute)."""

NEWTON_RTOL = 1e-12
"""Newton stops when a step would lower a distance by less than this fraction of it."""

DEAD_POINT_RATE = 1e8
"""Joints where ``|dphi/dtheta|`` exceeds this are treated as dead points (not usable)."""


@dataclass
class Nearest:
    """Nearest manifold points, one per desired location.

    Attributes
    ----------
    joints : ndarray, shape (N, n_joints)
    sign : ndarray, shape (N,)
        +1 or -1: the nearest of ``q`` and ``-q``.
    D : ndarray, shape (N, k)
    sqdist : ndarray, shape (N,)
        ``|D - sign q|^2``; ``inf`` where a closed chain cannot be assembled at all.
    branch : ndarray, shape (N,), or None
        A closed chain's closure branch at each point (a circuit that does not turn fully
        round passes through both branches); None for open chains.
    """

    joints: Array
    sign: Array
    D: Array
    sqdist: Array
    branch: Array | None = None

    @property
    def objective(self) -> float:
        return float(self.sqdist.sum())
