"""Annotated dependency aliases for the routes (full-stack-fastapi-template's ``deps.py``).

The dependencies are ``async`` although none awaits anything: FastAPI runs a plain ``def``
dependency in its thread pool, and those hand-offs were a third of a submission's time.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request
from redis import Redis
from redis.asyncio import Redis as AsyncRedis

from service.config import Settings
from worker.fanout import FarmOptions
from worker.storage import SynthesisStore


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


async def get_owner() -> str | None:
    """Who is calling: None in open mode (no API keys), which is one owner for all.

    Listing, idempotency keys and the scheduler's fair share are all per owner; an API-key
    dependency replaces this one to give each key its own.
    """
    return None


SettingsDep = Annotated[Settings, Depends(get_settings)]
RedisDep = Annotated[Redis, Depends(get_redis)]
AsyncRedisDep = Annotated[AsyncRedis, Depends(get_async_redis)]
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
        lease_ttl=settings.lease_ttl,
    )


StoreDep = Annotated[SynthesisStore, Depends(get_store)]
FarmOptionsDep = Annotated[FarmOptions, Depends(get_farm_options)]
