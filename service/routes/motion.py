"""Motion: a fitted mechanism sampled along its circuit, for front ends that animate it."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Body, Depends, Query
from fastapi.exceptions import RequestValidationError

from service.bodies import strict_body
from service.deps import FinishedDep, SettingsDep, Solution, SynthesisId
from service.limits import admit, solver_slot
from service.schemas import BAD_BODY_RESPONSES, EVALUATE_EXAMPLES, FINISHED_RESPONSES, MotionView
from solver.errors import SolverError
from solver.synthesis import motion as mo
from solver.synthesis.schema import EvaluateRequest

router = APIRouter(tags=["motion"])

Samples = Annotated[int, Query(ge=2, le=mo.MAX_SAMPLES,
                               description="Samples along the circuit (each location adds one).")]


def _motion(request: Any, samples: int) -> dict[str, Any]:
    try:
        with solver_slot:
            return mo.motion(request, samples)
    except SolverError as exc:
        raise RequestValidationError(
            [{"loc": ("body", "design"), "msg": str(exc), "type": "value_error"}]
        ) from exc


@router.get("/v1/syntheses/{synthesis_id}/motion", responses=FINISHED_RESPONSES)
def synthesis_motion(
    synthesis_id: SynthesisId,
    finished: FinishedDep,
    solution: Solution = 1,
    samples: Samples = mo.DEFAULT_SAMPLES,
) -> MotionView:
    """The best design (or the `solution`-th distinct one) sampled along the circuit it moves on.

    Each sample gives the joint values, the moving frame's pose in the request's location
    format and the world coordinates of every joint; `locations` says which sample is each
    desired location's nearest point.
    """
    return MotionView.model_validate(
        _motion(finished.solution_request(solution), samples))


@router.post(
    "/v1/motion",
    dependencies=[Depends(strict_body(EvaluateRequest))],
    responses=BAD_BODY_RESPONSES,
)
def design_motion(
    # EvaluateRequest is a union solver.synthesis.schema builds from CHAINS at runtime: no type to mypy.
    request: Annotated[EvaluateRequest, Body(openapi_examples=EVALUATE_EXAMPLES)],
    settings: SettingsDep,
    samples: Samples = mo.DEFAULT_SAMPLES,
) -> MotionView:
    """The motion of a given design: the body `POST /v1/evaluate` takes."""
    admit(request, settings)
    return MotionView.model_validate(_motion(request, samples))
