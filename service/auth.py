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
from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Receive, Scope, Send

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


class AccessModeError(ValueError):
    """The settings ask for keys and give none, or for open mode and give keys."""


def check_access_mode(settings: Settings) -> None:
    """Refuse settings whose access mode is not what the operator chose.

    ``MOTIONSYNTH_OPEN`` unset keeps the demo's behaviour (open without keys, with a warning);
    ``MOTIONSYNTH_OPEN=0`` (docker-compose.yml's default) needs keys; ``MOTIONSYNTH_OPEN=1``
    with keys is a contradiction, refused rather than resolved either way.

    Raises
    ------
    AccessModeError
        With what to set, when the settings contradict themselves.
    """
    if settings.open is False and not settings.api_keys:
        raise AccessModeError(
            "MOTIONSYNTH_OPEN=0 requires API keys: set MOTIONSYNTH_API_KEYS_FILE (or "
            "MOTIONSYNTH_API_KEYS), or MOTIONSYNTH_OPEN=1 to run without authentication"
        )
    if settings.open is True and settings.api_keys:
        raise AccessModeError(
            "MOTIONSYNTH_OPEN=1 and API keys are both set: remove the keys to run open, or "
            "MOTIONSYNTH_OPEN to require them"
        )


UNAUTHORIZED_DETAIL = f"a valid API key is required in the {API_KEY_HEADER} header"
UNAUTHORIZED_HEADERS = {"WWW-Authenticate": f'APIKey header="{API_KEY_HEADER}"'}


class KeyGateMiddleware:
    """Answer 401 to a ``/v1`` request without a valid key before anything reads its body.

    FastAPI parses a JSON body before it runs the route's dependencies, so with the key
    checked only in :func:`get_owner`, a request with no key and bad JSON got a 422 with the
    parser's detail: an unauthenticated caller learnt how the body is read. :func:`get_owner`
    still checks the key (and derives the owner) for the routes themselves.
    """

    def __init__(self, app: ASGIApp, settings: Settings) -> None:
        self.app = app
        self.keys = tuple(k.get_secret_value() for k in settings.api_keys)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if (
            self.keys
            and scope["type"] == "http"
            and (scope["path"] == "/v1" or scope["path"].startswith("/v1/"))
            and scope["method"] != "OPTIONS"  # CORS preflights carry no key, by the standard
        ):
            header = API_KEY_HEADER.lower().encode("latin-1")
            presented = next((v for k, v in scope.get("headers", []) if k == header), b"")
            if not presented or match_key(presented.decode("latin-1"), self.keys) is None:
                response = JSONResponse(
                    {"detail": UNAUTHORIZED_DETAIL}, status_code=401, headers=UNAUTHORIZED_HEADERS
                )
                await response(scope, receive, send)
                return
        await self.app(scope, receive, send)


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
            status_code=401, detail=UNAUTHORIZED_DETAIL, headers=UNAUTHORIZED_HEADERS
        )
    return owner_of(key, await _owner_secret(request))
