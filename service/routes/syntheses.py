"""Syntheses: submit (one, or a batch), list, read, trace, stream progress, cancel."""

from __future__ import annotations

import base64
import binascii
import hashlib
import json
import logging
import time
from collections.abc import AsyncIterator
from typing import Annotated, Any

import anyio
from fastapi import APIRouter, Depends, Header, HTTPException, Query, Response
from fastapi.exceptions import RequestValidationError
from fastapi.sse import EventSourceResponse, ServerSentEvent
from pydantic import TypeAdapter, ValidationError
from redis import Redis, RedisError

from service.auth import UNAUTHORIZED
from service.bodies import strict_body
from service.deps import (
    AsyncRedisDep,
    FarmOptionsDep,
    MemoryGaugeDep,
    OwnedSynthesis,
    OwnerDep,
    RedisDep,
    SettingsDep,
    StoreDep,
    SynthesisId,
)
from service.errors import error_item
from service.limits import admit
from service.schemas import (
    BAD_BODY_RESPONSES,
    BatchItem,
    BatchRequest,
    BatchResult,
    Links,
    Message,
    StartTrace,
    Status,
    SynthesisCreated,
    SynthesisList,
    SynthesisSummary,
    SynthesisView,
    TraceView,
    ValidationErrorBody,
)
from solver.chains import CHAINS
from solver.synthesis.schema import SynthesisRequest, parse_synthesis
from worker import events, fanout
from worker.exceptions import AlreadyClaimed, NoSuchSynthesis
from worker.settings import Settings
from worker.storage import Snapshot, SynthesisStore, read_async

log = logging.getLogger(__name__)

router = APIRouter(prefix="/v1/syntheses", tags=["syntheses"])

EVENT_IDLE_CHECK = 15.0
"""Seconds without a pushed event after which a stream re-reads the synthesis anyway: a
safety net should a message be lost with a dropped pub/sub connection."""

EVENT_MIN_GAP = 0.05
"""Seconds at least between two progress events of one stream: changes that come faster
are answered by one read and one event. Each costs the API about 2 ms of CPU, on the cores
the workers need: 256 planar_rr starts on two workers finish in under two seconds, and
without the gap made 244 events; at 20 ms, a 256-start planar_4r on two workers still made
about 200, 0.37 s of the API's CPU in 4.6 s. A change waits at most this long for its event."""

EVENT_WAIT = 1.0
"""Seconds one wait for a pub/sub message lasts (below the Redis client's socket timeout)."""

LIST_SCAN_ROUNDS = 10
"""Index pages read at most per listing call when filters reject most entries; the cursor
then points where the scan stopped."""

ChainName = Annotated[str, Query(description="Only syntheses of this chain.")]

_Responses = dict[int | str, dict[str, Any]]
_NOT_FOUND: _Responses = {
    404: {
        "model": Message,
        "description": "No synthesis with this id (or it belongs to another API key).",
    }
}
_QUOTA: _Responses = {
    429: {
        "model": Message,
        "description": "This API key has the most queued or running syntheses allowed.",
    }
}
_UNAVAILABLE: _Responses = {503: {"model": Message, "description": "Redis is unavailable."}}
_FULL: _Responses = {
    503: {
        "model": Message,
        "description": "Redis is unavailable, or too full to accept new work (see Retry-After).",
    }
}


def _body_digest(body: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


@router.post(
    "",
    status_code=202,
    dependencies=[Depends(strict_body(SynthesisRequest))],
    responses={
        **BAD_BODY_RESPONSES,
        409: {"model": Message, "description": "Idempotency-Key reused with another body."},
        **_QUOTA,
        **_FULL,
    },
)
def create_synthesis(
    # SynthesisRequest is a union solver.synthesis.schema builds from CHAINS at runtime: no type to mypy.
    request: SynthesisRequest,
    redis: RedisDep,
    settings: SettingsDep,
    options: FarmOptionsDep,
    owner: OwnerDep,
    memory: MemoryGaugeDep,
    response: Response,
    idempotency_key: Annotated[
        str | None,
        Header(
            max_length=200,
            description="Retrying a POST with the same key returns the first one's synthesis.",
        ),
    ] = None,
) -> SynthesisCreated:
    """Validate, store and enqueue a synthesis; it runs on the workers.

    The body is the one `motionsynth solve` takes. Poll the `self` link, or follow the
    `events` link, until the status is final. With an `Idempotency-Key` header, a retry of
    the same request (same key, same body, within a day) answers the first one's id instead
    of starting a second synthesis.
    """
    # A plain def, run in the thread pool with the sync client: measured faster here than
    # the same transaction through redis.asyncio (bench/service_bench.py, docs/benchmarks.md).
    admit(request, settings)
    memory.admit()
    # The validated request, dumped, is what workers re-parse: the same fields and defaults
    # whoever reads it, which is what makes a chunked run equal the CLI's.
    body = request.model_dump(mode="json")
    claim = None
    if idempotency_key is not None:
        claim = fanout.IdempotencyClaim(
            SynthesisStore.idempotency_key(owner, idempotency_key), _body_digest(body)
        )
    try:
        # The key is stored with the synthesis, in one transaction: a retry finds both or
        # neither, whatever became of this request (a Redis pause, this process killed).
        meta = fanout.submit(redis, body, request, options, owner, claim)
    except AlreadyClaimed as first:
        assert claim is not None
        return _replay(redis, first, claim.digest, response)
    links = Links.for_id(meta.id)
    response.headers["Location"] = links.self_
    return SynthesisCreated(id=meta.id, status=meta.status, links=links)


def _replay(redis: Redis, first: AlreadyClaimed, digest: str, response: Response) -> SynthesisCreated:
    """The answer to a retry: the first request's synthesis, if the body is the same."""
    if first.digest != digest:
        raise HTTPException(409, "this Idempotency-Key was used with a different request body")
    raw = redis.hget(SynthesisStore.key(first.synthesis_id), "status") or b"queued"
    status = raw.decode() if isinstance(raw, bytes) else str(raw)
    links = Links.for_id(first.synthesis_id)
    response.headers["Location"] = links.self_
    response.headers["Idempotent-Replayed"] = "true"
    return SynthesisCreated(id=first.synthesis_id, status=status, links=links)


@router.post(
    ":batch",
    responses={**BAD_BODY_RESPONSES, **_QUOTA, **_FULL},
)
def create_batch(
    batch: BatchRequest,
    redis: RedisDep,
    settings: SettingsDep,
    options: FarmOptionsDep,
    owner: OwnerDep,
    memory: MemoryGaugeDep,
) -> BatchResult:
    """Submit several syntheses in one call, each validated on its own.

    Each item of the answer, in the order of `requests`, holds either the new synthesis'
    `id` (and `status`, `links`) or a 422 `error` whose `detail` names the item's fields
    (`["body", "requests", 3, "locations", 0, "x"]`). Valid items are stored together,
    and only if they all fit in the API key's quota (429 otherwise, with nothing stored).
    """
    if len(batch.requests) > settings.max_batch:
        raise RequestValidationError(
            [
                {
                    "loc": ("body", "requests"),
                    "msg": f"at most {settings.max_batch} requests per batch on this service, "
                    f"got {len(batch.requests)}",
                    "type": "too_long",
                }
            ]
        )
    answers: list[BatchItem | None] = []
    valid: list[tuple[int, dict[str, Any], Any]] = []
    for index, raw in enumerate(batch.requests):
        detail = _validate_item(raw, settings, index)
        if isinstance(detail, list):
            answers.append(BatchItem(index=index, status_code=422, detail=detail))
        else:
            answers.append(None)
            valid.append((index, detail.model_dump(mode="json"), detail))
    if valid:
        memory.admit()
    metas = fanout.submit_many(redis, [(b, r) for _, b, r in valid], options, owner) if valid else []
    for (index, _, _), meta in zip(valid, metas, strict=True):
        answers[index] = BatchItem(
            index=index,
            status_code=202,
            id=meta.id,
            status=meta.status,
            links=Links.for_id(meta.id),
        )
    return BatchResult(items=[a for a in answers if a is not None])


_STRICT_REQUEST: TypeAdapter[Any] = TypeAdapter(SynthesisRequest)


def _validate_item(raw: Any, settings: Settings, index: int) -> Any:
    """The validated request, or the list of its errors with paths from the batch body."""

    def located(error: Any) -> dict[str, Any]:
        item = error_item({**error, "loc": ("body", *error["loc"])})
        item["loc"] = ["body", "requests", index, *item["loc"][1:]]
        return item

    try:
        # Strict JSON mode first, as for a single POST (service.bodies): "2" is no count.
        _STRICT_REQUEST.validate_json(json.dumps(raw), strict=True)
        request = parse_synthesis(raw)
        admit(request, settings)
    except ValidationError as exc:
        return [located(e) for e in exc.errors(include_url=False)]
    except RequestValidationError as exc:
        return [located({**e, "loc": e["loc"][1:]}) for e in exc.errors()]
    return request


def _encode_cursor(created_us: int, synthesis_id: str) -> str:
    return base64.urlsafe_b64encode(f"{created_us}:{synthesis_id}".encode()).decode().rstrip("=")


def _decode_cursor(cursor: str) -> tuple[int, str]:
    try:
        text = base64.urlsafe_b64decode(cursor + "=" * (-len(cursor) % 4)).decode()
        created, _, synthesis_id = text.partition(":")
        if not synthesis_id:
            raise ValueError("no id")
        return int(created), synthesis_id
    except (ValueError, binascii.Error, UnicodeDecodeError):
        raise RequestValidationError(
            [
                {
                    "loc": ("query", "cursor"),
                    "msg": "not a cursor this service returned (use next_cursor as it is)",
                    "type": "value_error",
                }
            ]
        ) from None


@router.get("", responses={**_UNAVAILABLE})
async def list_syntheses(
    aredis: AsyncRedisDep,
    owner: OwnerDep,
    status: Annotated[Status | None, Query(description="Only syntheses in this status.")] = None,
    chain: Annotated[
        str | None, Query(description="Only syntheses of this chain.", max_length=64)
    ] = None,
    limit: Annotated[int, Query(ge=1, le=100, description="Most items in this page.")] = 20,
    cursor: Annotated[
        str | None, Query(max_length=200, description="`next_cursor` of the previous page.")
    ] = None,
) -> SynthesisList:
    """The caller's syntheses, newest first, a page at a time.

    Pass a page's `next_cursor` as `cursor` for the next one; `next_cursor` is null on the
    last page. With API keys, a caller sees only its own syntheses.
    """
    if chain is not None and chain not in CHAINS:
        raise RequestValidationError(
            [
                {
                    "loc": ("query", "chain"),
                    "msg": f"unknown chain; one of {', '.join(sorted(CHAINS))}",
                    "type": "enum",
                }
            ]
        )
    before = _decode_cursor(cursor) if cursor else None
    items: list[SynthesisSummary] = []
    exhausted = False
    for _ in range(LIST_SCAN_ROUNDS):
        (page_reply,) = await read_async(aredis, SynthesisStore.page_commands(owner, before, limit))
        page = SynthesisStore.parse_page([page_reply], before)[:limit]
        if not page:
            exhausted = True
            break
        ids = [sid for _, sid in page]
        metas = SynthesisStore.parse_metas(ids, await read_async(aredis, SynthesisStore.metas_commands(ids)))
        for (created_us, sid), meta in zip(page, metas, strict=True):
            before = (created_us, sid)
            if meta is None or (status and meta.status != status) or (chain and meta.chain != chain):
                continue
            items.append(SynthesisSummary.from_meta(meta))
            if len(items) == limit:
                break
        if len(items) == limit:
            break
    next_cursor = None if exhausted or before is None else _encode_cursor(*before)
    if len(items) == limit and next_cursor is not None:
        # Is there anything older at all? Saves the client a last, empty page.
        (more,) = await read_async(aredis, SynthesisStore.page_commands(owner, before, 1))
        if not SynthesisStore.parse_page([more], before):
            next_cursor = None
    return SynthesisList(items=items, next_cursor=next_cursor)


async def _snapshot(
    aredis: Any, synthesis_id: str, *, with_result: bool = True, with_chunks: bool = True
) -> Snapshot:
    commands = SynthesisStore.snapshot_commands(
        synthesis_id, with_result=with_result, with_chunks=with_chunks
    )
    replies = await read_async(aredis, commands)
    return SynthesisStore.parse_snapshot(synthesis_id, replies, with_chunks=with_chunks)


async def _progress(aredis: Any, synthesis_id: str) -> Snapshot:
    """What a progress event reports: status, done and best, without chunks or result."""
    return await _snapshot(aredis, synthesis_id, with_result=False, with_chunks=False)


@router.get("/{synthesis_id}", responses={**_NOT_FOUND, **_UNAVAILABLE})
async def read_synthesis(owned: OwnedSynthesis, aredis: AsyncRedisDep) -> SynthesisView:
    """Status, progress, best so far, timestamps and, once finished, the result."""
    return SynthesisView.from_snapshot(await _snapshot(aredis, owned.id))


@router.get("/{synthesis_id}/trace", responses={**_NOT_FOUND, **_UNAVAILABLE})
def read_trace(owned: OwnedSynthesis, store: StoreDep) -> TraceView:
    """Convergence traces (objective per outer iteration) of the starts finished so far."""
    synthesis_id = owned.id
    meta = store.meta(synthesis_id)
    starts = [
        StartTrace(
            index=s["index"],
            objective=s.get("objective"),
            iterations=s.get("iterations", 0),
            converged=bool(s.get("converged")),
            trace=s.get("trace", []),
            error=s.get("error"),
        )
        for s in store.start_results(synthesis_id)
    ]
    return TraceView(id=synthesis_id, status=meta.status, starts=starts)


@router.delete(
    "/{synthesis_id}",
    responses={
        **_NOT_FOUND,
        409: {"model": Message, "description": "Already finished or failed."},
        **_UNAVAILABLE,
    },
)
def cancel_synthesis(owned: OwnedSynthesis, redis: RedisDep, settings: SettingsDep) -> SynthesisView:
    """Cancel: queued chunks are dropped, running ones are stopped.

    Cancelling twice is harmless; a synthesis that already finished or failed answers 409.
    """
    synthesis_id = owned.id
    fanout.cancel(redis, synthesis_id, settings.queue_name)
    return SynthesisView.from_snapshot(SynthesisStore(redis).snapshot(synthesis_id))


async def _existing_snapshot(owned: OwnedSynthesis, aredis: AsyncRedisDep) -> Snapshot:
    # A dependency, so that an unknown (or another key's) id answers 404 before the event
    # stream starts.
    return await _progress(aredis, owned.id)


def _progress_data(snapshot: Snapshot, at: float | None) -> dict[str, Any]:
    return {
        "id": snapshot.meta.id,
        "status": snapshot.meta.status,
        "done": snapshot.done,
        "total": snapshot.meta.total,
        "best": snapshot.best,
        "at": at,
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
            "description": "A request FastAPI cannot read (an unknown id is a 404).",
            "content": {"application/json": {}},
        },
        503: {**_UNAVAILABLE[503], "content": {"application/json": {}}},
    },
)
async def stream_events(
    synthesis_id: SynthesisId,
    aredis: AsyncRedisDep,
    first: Annotated[Snapshot, Depends(_existing_snapshot)],
) -> AsyncIterator[ServerSentEvent]:
    """Server-sent events: `progress` whenever starts finish, then one final event.

    Workers push their progress over Redis pub/sub and the stream forwards it as it comes,
    at most one `progress` event every 50 ms (faster changes are reported together).
    A client that connects, or reconnects (with `Last-Event-ID` or not), first gets the
    current state. A `progress` event's `id` is the number of starts done, and `at` the
    time (Unix seconds) the worker recorded the change it reports (null for the first,
    current-state event). The final event is named after the final status (`finished`,
    `failed` or `canceled`) and carries the synthesis as `GET /v1/syntheses/{id}` returns
    it, without the result; then the stream closes. Each event's data is JSON.
    """
    pubsub = aredis.pubsub()
    try:
        await pubsub.subscribe(events.channel(synthesis_id))
        # Read after subscribing: a change between the dependency's read and the
        # subscription would otherwise be missed.
        snapshot = await _progress(aredis, synthesis_id)
        at: float | None = None
        last: tuple[int, str] | None = None
        sent = -EVENT_MIN_GAP
        idle = 0.0
        while True:
            if snapshot.meta.is_final:  # the final view shows the chunk records too
                snapshot = await _snapshot(aredis, synthesis_id, with_result=False)
            meta = snapshot.meta
            if (snapshot.done, meta.status) != last:
                last = (snapshot.done, meta.status)
                yield ServerSentEvent(
                    event="progress", data=_progress_data(snapshot, at), id=str(snapshot.done)
                )
                sent = time.monotonic()
            if meta.is_final:
                view = SynthesisView.from_snapshot(snapshot)
                yield ServerSentEvent(
                    event=meta.status, data=view.model_dump(mode="json", by_alias=True)
                )
                return
            message = await pubsub.get_message(ignore_subscribe_messages=True, timeout=EVENT_WAIT)
            if message is None:
                idle += EVENT_WAIT
                if idle < EVENT_IDLE_CHECK:
                    continue
            idle = 0.0
            # Starts faster than the gap get one event for them all; a status change (the
            # final one above all) ends the wait at once: a 1-start synthesis' final event
            # came up to a gap late behind the progress of its one start.
            deadline, hurry = sent + EVENT_MIN_GAP, False
            while message is not None:
                parsed = events.parse(message["data"])
                at = parsed.get("at") or at
                hurry = hurry or parsed.get("kind") == events.STATUS
                left = 0.0 if hurry else max(deadline - time.monotonic(), 0.0)
                message = await pubsub.get_message(ignore_subscribe_messages=True, timeout=left)
            snapshot = await _progress(aredis, synthesis_id)
    except NoSuchSynthesis:
        yield ServerSentEvent(event="failed", data={"id": synthesis_id, "detail": "expired"})
    except RedisError as exc:
        # Headers are long sent, a 503 is impossible: say it in the stream and close.
        log.warning("event stream of %s: Redis failed: %s", synthesis_id, exc)
        detail = "the job store (Redis) is unavailable; read the synthesis again later"
        yield ServerSentEvent(event="error", data={"id": synthesis_id, "detail": detail})
    finally:
        with anyio.CancelScope(shield=True):
            try:
                await pubsub.aclose()
            except RedisError:
                pass
