"""Annotated dependency aliases for the routes (full-stack-fastapi-template's ``deps.py``)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Path, Request
from redis import Redis

from service.config import Settings
from worker.fanout import FarmOptions
from worker.storage import SynthesisStore


def get_settings(request: Request) -> Settings:
    """The settings the app was created with."""
    settings: Settings = request.app.state.settings
    return settings


def get_redis(request: Request) -> Redis:
    """The app's Redis client (short timeouts: a dead Redis answers 503 fast)."""
    redis: Redis = request.app.state.redis
    return redis


SynthesisId = Annotated[
    str,
    Path(description="Id returned by POST /v1/syntheses.", max_length=64),
]
"""The path parameter of every per-synthesis route."""

SettingsDep = Annotated[Settings, Depends(get_settings)]
RedisDep = Annotated[Redis, Depends(get_redis)]


def get_store(redis: RedisDep) -> SynthesisStore:
    """Storage of syntheses, the only reader and writer of their keys."""
    return SynthesisStore(redis)


def get_farm_options(settings: SettingsDep) -> FarmOptions:
    """How a new synthesis is split, queued, retried and kept."""
    return FarmOptions(
        queue_name=settings.queue_name,
        chunk_size=settings.chunk_size,
        job_timeout=settings.job_timeout,
        chunk_retries=settings.chunk_retries,
        result_ttl=settings.result_ttl,
        max_active_per_owner=settings.max_active_per_key,
        max_seconds=settings.max_synthesis_seconds,
    )


StoreDep = Annotated[SynthesisStore, Depends(get_store)]
FarmOptionsDep = Annotated[FarmOptions, Depends(get_farm_options)]
