"""Distances of one given design to the desired locations (``motionsynth evaluate``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from solver.errors import InfeasibleDesign
from solver.synthesis.errors import error_summary
from solver.synthesis.report import assess, design_report
from solver.synthesis.task import from_user, task_from


def evaluate(request: Any) -> dict[str, Any]:
    """Objective and per-location distances of ``request.design`` on ``request.locations``.

    With a synthesis result's ``options``, a reported design gives its reported objective:
    both come from :func:`solver.synthesis.report.design_report` on the same metric.

    Returns
    -------
    dict
        ``chain``, ``objective`` (the paper's f: the sum of squared distances), ``design``
        (as the solver reports it, derived fields included), ``locations`` (per location:
        ``squared_distance``, ``distance``, ``joints``, position and angle errors), ``errors``
        (their maxima and RMS: :mod:`solver.synthesis.errors`), ``defects``, ``degeneracy`` and
        ``degenerate`` (as a synthesis reports them: :func:`solver.synthesis.report.assess`),
        ``characteristic_length``, ``options`` and ``warnings``.

    Raises
    ------
    InfeasibleDesign
        When a closed chain's design cannot be assembled at all.
    """
    task = task_from(request, request.locations, request.options)
    chain, fam = task.chain, task.chain.family
    params, branch = from_user(task, *fam.params_from_design(request.design, chain.closed, task.length))
    rows, near = design_report(task, params, branch)
    if not np.all(np.isfinite(near.sqdist)):
        raise InfeasibleDesign("design: the linkage cannot be assembled at any crank angle")
    design = fam.design(fam.params_from_design(request.design, chain.closed, task.length)[0],
                        chain.closed, branch, task.length)
    return {
        "chain": chain.name,
        "objective": near.objective,
        "design": design,
        "locations": rows,
        "errors": error_summary(rows),
        # defects, degeneracy, degenerate: what a solution reports (solver.synthesis.defects)
        **assess(task, params, branch, near, near.sqdist, design),
        "characteristic_length": task.length,
        "options": task.options,
        "warnings": task.warnings,
    }
