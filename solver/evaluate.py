"""Distances of one given design to the desired locations (``motionsynth evaluate``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from solver.chains import CHAINS
from solver.errors import InfeasibleDesign
from solver.multistart import Task, image_points, location_report


def evaluate(request: Any) -> dict[str, Any]:
    """Objective and per-location distances of ``request.design`` on ``request.locations``.

    Returns
    -------
    dict
        ``chain``, ``objective`` (the paper's f: the sum of squared distances), ``design``
        (as the solver reports it, derived fields included), ``locations`` (per location:
        ``squared_distance``, ``distance``, ``joints``), ``characteristic_length``.

    Raises
    ------
    InfeasibleDesign
        When a closed chain's design cannot be assembled at all.
    """
    chain = CHAINS[request.chain]
    opts = request.options
    q, length = image_points(chain, request.locations, opts.characteristic_length)
    params, branch = chain.family.params_from_design(request.design, chain.closed, length)
    task = Task(request, chain, q, length, opts.inner, opts.grid, [], 0, 0, opts.max_iterations)
    rows, near = location_report(task, params, branch)
    if not np.all(np.isfinite(near.sqdist)):
        raise InfeasibleDesign("design: the linkage cannot be assembled at any crank angle")
    return {
        "chain": chain.name,
        "objective": near.objective,
        "design": chain.family.design(params, chain.closed, branch, length),
        "locations": rows,
        "characteristic_length": length,
        "options": {"inner": opts.inner, "grid": opts.grid},
    }
