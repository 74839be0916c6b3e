"""Synchronous evaluation of one design."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends
from fastapi.exceptions import RequestValidationError

from service.bodies import strict_body
from service.deps import SettingsDep
from service.limits import admit, solver_slot
from service.schemas import BAD_BODY_RESPONSES
from solver.errors import SolverError
from solver.synthesis.evaluate import evaluate
from solver.synthesis.schema import EvaluateRequest

router = APIRouter(prefix="/v1", tags=["evaluate"])

@router.post(
    "/evaluate",
    dependencies=[Depends(strict_body(EvaluateRequest))],
    responses=BAD_BODY_RESPONSES,
)
def evaluate_design(
    # EvaluateRequest is a union solver.synthesis.schema builds from CHAINS at runtime: no type to mypy.
    request: EvaluateRequest,
    settings: SettingsDep,
) -> dict[str, Any]:
    """Objective and per-location distances of a given design (the CLI's ``evaluate``).

    It runs in the API process (one inner problem per location: milliseconds), so it needs
    no worker.
    """
    admit(request, settings)
    try:
        with solver_slot:
            result: dict[str, Any] = evaluate(request)
    except SolverError as exc:  # e.g. a closed chain that cannot be assembled at all
        raise RequestValidationError(
            [{"loc": ("body", "design"), "msg": str(exc), "type": "value_error"}]
        ) from exc
    return result
