"""Liveness and readiness probes."""

from __future__ import annotations

import logging

from fastapi import APIRouter
from fastapi.responses import JSONResponse
from redis import RedisError

from service.deps import MemoryGaugeDep, StoreDep
from service.schemas import Health
from worker.reasons import describe

log = logging.getLogger(__name__)

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health)
def healthz() -> Health:
    """Liveness: the API process answers (Redis is not consulted)."""
    return Health(status="ok")


@router.get(
    "/readyz",
    response_model=Health,
    responses={
        503: {"model": Health, "description": "Redis does not answer, or is too full for new work."}
    },
)
def readyz(store: StoreDep, memory: MemoryGaugeDep) -> Health | JSONResponse:
    """Readiness: the API can reach Redis and Redis has room, so it can accept syntheses.

    A Redis too full to admit new work is not ready, although syntheses can still be read.
    """
    try:
        store.ping()
        reading = memory.reading()
    except RedisError as exc:
        # Anyone may ask, without a key: the answer names no address; the log does.
        log.warning("not ready: Redis failed: %s: %s", type(exc).__name__, exc)
        body = Health(status="unavailable", redis=describe(exc))
        return JSONResponse(status_code=503, content=body.model_dump())
    if reading.over(memory.threshold):
        full = f"full: {reading.fraction:.0%} of maxmemory used, over {memory.threshold:.0%}"
        return JSONResponse(status_code=503, content=Health(status="unavailable", redis=full).model_dump())
    return Health(status="ready", redis="ok")
