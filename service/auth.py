"""API keys and owners: who may call ``/v1``, and whose synthesis is whose.

With ``MOTIONSYNTH_API_KEYS`` set, every ``/v1`` route needs one of those keys in the
``X-API-Key`` header (401 otherwise). Each synthesis belongs to the key that created it, and
is stored with its *owner*: an HMAC-SHA256 of the key under a secret kept in Redis, never the
key itself, so that neither a Redis dump nor a log holds a usable key. Another key gets 404
for it, exactly as for an id that does not exist, so ids cannot be probed
(:func:`service.deps.owned_synthesis`). With no keys set, the service is open and every owner
is None.
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import secrets
from typing import Annotated, Any

from fastapi import HTTPException, Request, Security
from fastapi.security import APIKeyHeader

from service.schemas import Message
from worker import constants as c
from worker.settings import Settings

log = logging.getLogger(__name__)

API_KEY_HEADER = "X-API-Key"
"""The request header that carries the key."""

OWNER_SECRET_KEY = f"{c.KEY_PREFIX}:owner-secret"
"""Redis key of the HMAC secret: made once by whichever API process comes first, shared by
all, so an owner hash is the same across restarts and replicas."""

_api_key = APIKeyHeader(
    name=API_KEY_HEADER,
    auto_error=False,
    description="One of the keys in the service's MOTIONSYNTH_API_KEYS.",
)

UNAUTHORIZED: dict[int | str, dict[str, Any]] = {
    401: {"model": Message, "description": "No API key, or an unknown one."}
}
"""The OpenAPI answer of every ``/v1`` route."""


def is_open(settings: Settings) -> bool:
    """Whether the service runs without API keys."""
    return not settings.api_keys


def match_key(presented: str, keys: tuple[str, ...]) -> str | None:
    """Return the configured key equal to ``presented``, or None.

    Every key is compared, each in constant time, so the answer's timing tells nothing about
    which key, or how much of one, matched.
    """
    found = None
    given = presented.encode()
    for key in keys:
        if hmac.compare_digest(given, key.encode()):
            found = key
    return found


def owner_of(key: str, secret: bytes) -> str:
    """The owner stored with a synthesis: a keyed hash of the API key (hex)."""
    return hmac.new(secret, key.encode(), hashlib.sha256).hexdigest()


async def _owner_secret(request: Request) -> bytes:
    cached: bytes | None = getattr(request.app.state, "owner_secret", None)
    if cached is None:
        redis = request.app.state.aredis
        await redis.set(OWNER_SECRET_KEY, secrets.token_hex(32), nx=True)
        raw = await redis.get(OWNER_SECRET_KEY)
        cached = raw if isinstance(raw, bytes) else str(raw).encode()
        request.app.state.owner_secret = cached
    return cached


async def get_owner(
    request: Request,
    presented: Annotated[str | None, Security(_api_key)],
) -> str | None:
    """The caller's owner hash; None in open mode. Raises 401 without a valid key.

    Every ``/v1`` router depends on it; a route that needs the owner takes
    :data:`service.deps.OwnerDep` too (FastAPI runs the dependency once per request).
    """
    settings: Settings = request.app.state.settings
    if is_open(settings):
        return None
    keys = tuple(k.get_secret_value() for k in settings.api_keys)
    key = match_key(presented, keys) if presented else None
    if key is None:
        # The presented key is never logged, nor echoed.
        raise HTTPException(
            status_code=401,
            detail=f"a valid API key is required in the {API_KEY_HEADER} header",
            headers={"WWW-Authenticate": f'APIKey header="{API_KEY_HEADER}"'},
        )
    return owner_of(key, await _owner_secret(request))
