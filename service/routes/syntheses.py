"""Syntheses: submit, read, trace, stream progress, cancel."""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from typing import Annotated, Any

import anyio
from fastapi import APIRouter, Depends, Response
from fastapi.sse import EventSourceResponse, ServerSentEvent
from redis import RedisError

from service.auth import UNAUTHORIZED, Owner, OwnedSynthesis
from service.deps import FarmOptionsDep, RedisDep, SettingsDep, StoreDep, SynthesisId
from service.bodies import strict_body
from service.limits import check_limits
from service.schemas import (
    BAD_BODY_RESPONSES,
    Links,
    Message,
    StartTrace,
    SynthesisCreated,
    SynthesisView,
    TraceView,
    ValidationErrorBody,
)
from solver.schema import SynthesisRequest
from worker import fanout
from worker.exceptions import NoSuchSynthesis
from worker.storage import Snapshot, SynthesisStore

log = logging.getLogger(__name__)

router = APIRouter(prefix="/v1/syntheses", tags=["syntheses"])

EVENT_POLL_INTERVAL = 0.25
"""Seconds between two reads of a synthesis while streaming its events."""

_Responses = dict[int | str, dict[str, Any]]
_NOT_FOUND: _Responses = {
    404: {
        "model": Message,
        "description": "No synthesis with this id (or it belongs to another API key).",
    }
}
_UNAVAILABLE: _Responses = {503: {"model": Message, "description": "Redis is unavailable."}}


@router.post(
    "",
    status_code=202,
    dependencies=[Depends(strict_body(SynthesisRequest))],
    responses={
        **BAD_BODY_RESPONSES,
        429: {
            "model": Message,
            "description": "This API key has the most queued or running syntheses allowed.",
        },
        **_UNAVAILABLE,
    },
)
def create_synthesis(
    request: SynthesisRequest,  # type: ignore[valid-type]  # a union built at runtime
    redis: RedisDep,
    settings: SettingsDep,
    options: FarmOptionsDep,
    owner: Owner,
    response: Response,
) -> SynthesisCreated:
    """Validate, store and enqueue a synthesis; it runs on the workers.

    The body is the one `motionsynth solve` takes. Poll the `self` link, or follow the
    `events` link, until the status is final.
    """
    check_limits(request, settings)
    # The validated request, dumped, is what workers re-parse: the same fields and defaults
    # whoever reads it, which is what makes a chunked run equal the CLI's.
    body = request.model_dump(mode="json")  # type: ignore[attr-defined]
    meta = fanout.submit(redis, body, request, options, owner=owner)
    links = Links.for_id(meta.id)
    response.headers["Location"] = links.self_
    return SynthesisCreated(id=meta.id, status=meta.status, links=links)  # type: ignore[arg-type]


@router.get("/{synthesis_id}", responses={**_NOT_FOUND, **_UNAVAILABLE})
def read_synthesis(meta: OwnedSynthesis, store: StoreDep) -> SynthesisView:
    """Status, progress, best so far, timestamps and, once finished, the result."""
    return SynthesisView.from_snapshot(store.snapshot(meta.id))


@router.get("/{synthesis_id}/trace", responses={**_NOT_FOUND, **_UNAVAILABLE})
def read_trace(meta: OwnedSynthesis, store: StoreDep) -> TraceView:
    """Convergence traces (objective per outer iteration) of the starts finished so far."""
    starts = [
        StartTrace(
            index=s["index"],
            objective=s.get("objective"),
            iterations=s.get("iterations", 0),
            converged=bool(s.get("converged")),
            trace=s.get("trace", []),
            error=s.get("error"),
        )
        for s in store.start_results(meta.id)
    ]
    return TraceView(id=meta.id, status=meta.status, starts=starts)  # type: ignore[arg-type]


@router.delete(
    "/{synthesis_id}",
    responses={
        **_NOT_FOUND,
        409: {"model": Message, "description": "Already finished or failed."},
        **_UNAVAILABLE,
    },
)
def cancel_synthesis(
    meta: OwnedSynthesis, redis: RedisDep, settings: SettingsDep
) -> SynthesisView:
    """Cancel: queued chunks are dropped, running ones are stopped.

    Cancelling twice is harmless; a synthesis that already finished or failed answers 409.
    """
    fanout.cancel(redis, meta.id, settings.queue_name)
    return SynthesisView.from_snapshot(SynthesisStore(redis).snapshot(meta.id))


def _existing_snapshot(meta: OwnedSynthesis, store: StoreDep) -> Snapshot:
    # A dependency, so that an unknown id answers 404 before the event stream starts.
    return store.snapshot(meta.id, with_result=False)


def _progress_data(snapshot: Snapshot) -> dict[str, Any]:
    return {
        "id": snapshot.meta.id,
        "status": snapshot.meta.status,
        "done": snapshot.done,
        "total": snapshot.meta.total,
        "best": snapshot.best,
    }


@router.get(
    "/{synthesis_id}/events",
    response_class=EventSourceResponse,
    # Errors are JSON, not an event stream.
    responses={
        401: {**UNAUTHORIZED[401], "content": {"application/json": {}}},
        404: {**_NOT_FOUND[404], "content": {"application/json": {}}},
        422: {
            "model": ValidationErrorBody,
            "description": "An id longer than any id.",
            "content": {"application/json": {}},
        },
        503: {**_UNAVAILABLE[503], "content": {"application/json": {}}},
    },
)
async def stream_events(
    synthesis_id: SynthesisId,
    store: StoreDep,
    first: Annotated[Snapshot, Depends(_existing_snapshot)],
) -> AsyncIterator[ServerSentEvent]:
    """Server-sent events: `progress` whenever starts finish, then one final event.

    The final event is named after the final status (`finished`, `failed` or `canceled`)
    and carries the synthesis as `GET /v1/syntheses/{id}` returns it, without the result;
    then the stream closes. Each event's data is JSON.
    """
    snapshot: Snapshot | None = first
    last: tuple[int, str] | None = None
    while snapshot is not None:
        meta = snapshot.meta
        if (snapshot.done, meta.status) != last:
            last = (snapshot.done, meta.status)
            yield ServerSentEvent(
                event="progress", data=_progress_data(snapshot), id=str(snapshot.done)
            )
        if meta.is_final:
            view = SynthesisView.from_snapshot(snapshot)
            yield ServerSentEvent(
                event=meta.status, data=view.model_dump(mode="json", by_alias=True)
            )
            return
        await anyio.sleep(EVENT_POLL_INTERVAL)
        try:
            snapshot = await anyio.to_thread.run_sync(
                lambda: store.snapshot(synthesis_id, with_result=False)
            )
        except NoSuchSynthesis:
            yield ServerSentEvent(event="failed", data={"id": synthesis_id, "detail": "expired"})
            snapshot = None
        except RedisError as exc:
            # Headers are long sent, a 503 is impossible: say it in the stream and close.
            log.warning("event stream of %s: Redis failed: %s", synthesis_id, exc)
            detail = "the job store (Redis) is unavailable; read the synthesis again later"
            yield ServerSentEvent(event="error", data={"id": synthesis_id, "detail": detail})
            snapshot = None
