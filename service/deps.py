"""Annotated dependency aliases for the routes (full-stack-fastapi-template's ``deps.py``).

The dependencies are ``async`` although none awaits anything: FastAPI runs a plain ``def``
dependency in its thread pool, and those hand-offs were a third of a submission's time.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Annotated, Any

from fastapi import Depends, HTTPException, Path, Query, Request
from fastapi.exceptions import RequestValidationError
from redis import Redis
from redis.asyncio import Redis as AsyncRedis

from service.auth import get_owner
from solver.synthesis.motion import solution_request
from solver.synthesis.schema import parse_evaluate
from worker.exceptions import NoSuchSynthesis
from worker.fanout import FarmOptions
from worker.memory import MemoryGauge
from worker.settings import Settings
from worker.storage import SynthesisMeta, SynthesisStore, read_async


async def get_settings(request: Request) -> Settings:
    """The settings the app was created with."""
    settings: Settings = request.app.state.settings
    return settings


async def get_redis(request: Request) -> Redis:
    """The app's Redis client (short timeouts: a dead Redis answers 503 fast)."""
    redis: Redis = request.app.state.redis
    return redis


async def get_async_redis(request: Request) -> AsyncRedis:
    """The app's ``redis.asyncio`` client, for the async routes."""
    redis: AsyncRedis = request.app.state.aredis
    return redis


async def get_memory_gauge(request: Request) -> MemoryGauge:
    """How full Redis is, cached (admission by memory)."""
    gauge: MemoryGauge = request.app.state.memory
    return gauge

SYNTHESIS_ID_PATTERN = "^[0-9a-f]{32}$"
"""What every synthesis id looks like: ``uuid.uuid4().hex`` (:func:`worker.fanout.submission`).

Checked before anything is read, so that a path such as ``{id}:chunks`` never reaches a
Redis key of another type (it answered 500), nor an ``{id}:request`` key of a synthesis'
own (503 and warnings that anyone could cause)."""

_SYNTHESIS_ID = re.compile(SYNTHESIS_ID_PATTERN)

SynthesisId = Annotated[
    str,
    # The pattern is documented, not enforced by FastAPI (which would answer 422): an id of
    # another shape is an unknown id, 404 (:func:`owned_synthesis`).
    Path(
        description="Id returned by POST /v1/syntheses.",
        json_schema_extra={"pattern": SYNTHESIS_ID_PATTERN},
    ),
]
"""The path parameter of every per-synthesis route."""

SettingsDep = Annotated[Settings, Depends(get_settings)]
RedisDep = Annotated[Redis, Depends(get_redis)]
AsyncRedisDep = Annotated[AsyncRedis, Depends(get_async_redis)]
MemoryGaugeDep = Annotated[MemoryGauge, Depends(get_memory_gauge)]
OwnerDep = Annotated[str | None, Depends(get_owner)]


async def get_store(redis: RedisDep) -> SynthesisStore:
    """Storage of syntheses, the only reader and writer of their keys."""
    return SynthesisStore(redis)


async def get_farm_options(settings: SettingsDep) -> FarmOptions:
    """How a new synthesis is split, queued, retried and kept."""
    return FarmOptions(
        queue_name=settings.queue_name,
        chunk_size=settings.chunk_size,
        job_timeout=settings.job_timeout,
        chunk_retries=settings.chunk_retries,
        result_ttl=settings.result_ttl,
        max_active_per_owner=settings.max_active_per_key,
        max_seconds=settings.max_synthesis_seconds,
        min_replica_acks=settings.redis_min_replica_acks,
        replica_ack_timeout=settings.redis_replica_ack_timeout,
    )


StoreDep = Annotated[SynthesisStore, Depends(get_store)]
FarmOptionsDep = Annotated[FarmOptions, Depends(get_farm_options)]


async def owned_synthesis(
    synthesis_id: SynthesisId, owner: OwnerDep, aredis: AsyncRedisDep
) -> SynthesisMeta:
    """The synthesis of the path, if the caller owns it; 404 otherwise, as for no synthesis.

    Every route under ``/v1/syntheses/{synthesis_id}`` takes :data:`OwnedSynthesis` to check
    ownership before it reads anything else.
    """
    if not _SYNTHESIS_ID.fullmatch(synthesis_id):
        raise NoSuchSynthesis(synthesis_id)
    replies = await read_async(aredis, SynthesisStore.metas_commands([synthesis_id]))
    (meta,) = SynthesisStore.parse_metas([synthesis_id], replies)
    if meta is None or meta.owner != owner:
        raise NoSuchSynthesis(synthesis_id)
    return meta


OwnedSynthesis = Annotated[SynthesisMeta, Depends(owned_synthesis)]
"""The metadata of a synthesis the caller owns."""


@dataclass(frozen=True)
class Finished:
    """What the per-synthesis pictures and motion are drawn from."""

    id: str
    result: dict[str, Any]
    request: dict[str, Any]

    def solution_request(self, solution: int) -> Any:
        """The validated evaluate request of the ``solution``-th distinct solution; a 422 on
        ``solution`` when there is none."""
        try:
            body = solution_request(self.result, self.request["locations"], solution)
        except ValueError as exc:
            raise RequestValidationError(
                [{"loc": ("query", "solution"), "msg": str(exc), "type": "value_error"}]
            ) from exc
        return parse_evaluate(body)


def get_finished(owned: OwnedSynthesis, store: StoreDep) -> Finished:
    """A finished synthesis' result and request, read as ``GET /v1/syntheses/{id}`` reads it."""
    synthesis_id = owned.id
    snapshot = store.snapshot(synthesis_id)
    if snapshot.meta.status != "finished" or snapshot.result is None:
        raise HTTPException(
            409,
            f"synthesis {synthesis_id!r} is {snapshot.meta.status}: its result, pictures and "
            "motion exist once it has finished",
        )
    return Finished(synthesis_id, snapshot.result, store.request(synthesis_id))


FinishedDep = Annotated[Finished, Depends(get_finished)]
Solution = Annotated[
    int, Query(ge=1, le=1000, description="Rank of the distinct solution (1: the best).")
]
