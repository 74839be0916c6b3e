"""The inner problem: for each desired image point, the nearest point of a chain's manifold.

:func:`nearest_points` is what a descent's objective evaluates, :func:`global_nearest` what a
reported design is searched with, :func:`refine` the Newton steps both end in.  The numpy
reference lives in :mod:`solver.nearest.points`; a chain's compiled kernels, where it has
them, compute the same numbers (:mod:`solver.chains.kernels`).
"""

from solver.nearest.points import (
    GLOBAL_MAX_POINTS,
    GRID_DEFAULT,
    GRID_MAX_POINTS,
    design_size,
    global_nearest,
    grid_distances,
    grid_points,
    joint_grid,
    nearest_points,
    refine,
    walk_on,
)
from solver.shared import Nearest

__all__ = [
    "GLOBAL_MAX_POINTS",
    "GRID_DEFAULT",
    "GRID_MAX_POINTS",
    "Nearest",
    "design_size",
    "global_nearest",
    "grid_distances",
    "grid_points",
    "joint_grid",
    "nearest_points",
    "refine",
    "walk_on",
]
