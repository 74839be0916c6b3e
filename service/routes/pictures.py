"""Pictures: a synthesis' mechanism and convergence, and any design a client sends."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Body, Depends, Query, Response
from fastapi.exceptions import RequestValidationError

from service.bodies import strict_body
from service.deps import FinishedDep, OwnedSynthesis, SettingsDep, Solution, StoreDep, SynthesisId
from service.limits import admit, solver_slot
from service.schemas import BAD_BODY_RESPONSES, EVALUATE_EXAMPLES, FINISHED_RESPONSES
from solver.errors import SolverError
from solver.synthesis.schema import EvaluateRequest

router = APIRouter(tags=["pictures"])

Format = Annotated[Literal["svg", "png"], Query(description="Picture format.")]

_Responses = dict[int | str, dict[str, Any]]


def _picture_responses(media: tuple[str, ...]) -> _Responses:
    return {
        200: {"content": {m: {"schema": {"type": "string", "format": "binary"}} for m in media},
              "description": "The picture."},
    }


def _picture(request: Any, fmt: str) -> Response:
    from solver import plot  # matplotlib loads with the first picture, not with the app

    try:
        with solver_slot:
            data = plot.design_picture(request, fmt)
    except SolverError as exc:  # a closed chain that cannot be assembled at all
        raise RequestValidationError(
            [{"loc": ("body", "design"), "msg": str(exc), "type": "value_error"}]
        ) from exc
    return Response(data, media_type=plot.FORMATS[fmt])


@router.get(
    "/v1/syntheses/{synthesis_id}/plot.svg",
    response_class=Response,
    responses={**_picture_responses(("image/svg+xml",)), **FINISHED_RESPONSES},
)
def synthesis_plot_svg(synthesis_id: SynthesisId, finished: FinishedDep, solution: Solution = 1) -> Response:
    """The mechanism of the best design (or the `solution`-th distinct one) on its locations, as SVG.

    Each desired location, achieved location and pivot is an SVG group with an id
    (`desired-<i>`, `achieved-<i>`, `pivot-<name>`), for front ends that restyle it.
    """
    return _picture(finished.solution_request(solution), "svg")


@router.get(
    "/v1/syntheses/{synthesis_id}/plot.png",
    response_class=Response,
    responses={**_picture_responses(("image/png",)), **FINISHED_RESPONSES},
)
def synthesis_plot_png(synthesis_id: SynthesisId, finished: FinishedDep, solution: Solution = 1) -> Response:
    """The picture of `plot.svg`, as PNG."""
    return _picture(finished.solution_request(solution), "png")


@router.get(
    "/v1/syntheses/{synthesis_id}/design.dxf",
    response_class=Response,
    responses={**_picture_responses(("application/dxf",)), **FINISHED_RESPONSES},
)
def synthesis_design_dxf(synthesis_id: SynthesisId, finished: FinishedDep, solution: Solution = 1) -> Response:
    """The best planar design (or the `solution`-th distinct one) as a DXF drawing for CAD.

    The mechanism in one assembly pose (the nearest point of location 1) at true scale, one
    drawing unit per request length unit: layers `GROUND_PIVOTS`, `MOVING_PIVOTS`, `LINKS`,
    `COUPLER`, `SLIDES` (each slide's line over its stroke), `BLOCKS` (each slide's block),
    `DIMENSIONS` (an aligned dimension of every link and stroke) and `LABELS`. Spherical
    and spatial chains answer 422 on `chain`: their links do not lie in a plane.
    """
    from solver import dxf

    try:
        with solver_slot:
            data = dxf.design_dxf(finished.solution_request(solution))
    except SolverError as exc:
        raise RequestValidationError(
            [{"loc": ("chain",), "msg": str(exc), "type": "value_error"}]
        ) from exc
    return Response(data, media_type=dxf.MEDIA_TYPE, headers={
        "Content-Disposition": f'attachment; filename="{synthesis_id}-{solution}.dxf"'})


@router.get(
    "/v1/syntheses/{synthesis_id}/trace.svg",
    response_class=Response,
    responses={**_picture_responses(("image/svg+xml",)),
               **{k: v for k, v in FINISHED_RESPONSES.items() if k not in (409, 422)}},
)
def synthesis_trace_svg(owned: OwnedSynthesis, store: StoreDep) -> Response:
    """Objective against iteration for every start finished so far (log scale), the best start
    highlighted and, once finished, the distinct optima marked."""
    from solver import plot

    synthesis_id = owned.id
    snapshot = store.snapshot(synthesis_id)
    solutions = (snapshot.result or {}).get("solutions") or []
    starts = [{"index": s["index"], "trace": s.get("trace") or []}
              for s in store.start_results(synthesis_id)]
    return Response(plot.trace_picture(starts, solutions, "svg"), media_type=plot.FORMATS["svg"])


@router.post(
    "/v1/plot",
    response_class=Response,
    dependencies=[Depends(strict_body(EvaluateRequest))],
    responses={**_picture_responses(("image/svg+xml", "image/png")), **BAD_BODY_RESPONSES},
)
def plot_design(
    # EvaluateRequest is a union solver.synthesis.schema builds from CHAINS at runtime: no type to mypy.
    request: Annotated[EvaluateRequest, Body(openapi_examples=EVALUATE_EXAMPLES)],
    settings: SettingsDep,
    format: Format = "svg",
) -> Response:
    """The picture of a given design on its locations: the body `POST /v1/evaluate` takes.

    A front end can draw a design that it edited itself.
    """
    admit(request, settings)
    return _picture(request, format)
