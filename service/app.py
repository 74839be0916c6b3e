"""The FastAPI application factory.

``create_app()`` wires settings, one Redis client, CORS, the body-size limit, the error
handlers and one router per resource. Errors are always JSON: ``{"detail": ...}`` where a
validation error's detail is a list of ``{"loc", "msg", "type"}``.
"""

from __future__ import annotations

import json
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

import anyio
from fastapi import Depends, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.openapi.utils import get_openapi
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from redis import Redis, RedisError
from redis.asyncio import Redis as AsyncRedis
from redis.asyncio.retry import Retry as AsyncRetry
from redis.backoff import ExponentialBackoff
from redis.exceptions import OutOfMemoryError
from redis.retry import Retry
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match

from service.auth import UNAUTHORIZED, KeyGateMiddleware, check_access_mode, get_owner, is_open
from service.errors import error_item
from service.metrics import FarmCollector, Metrics, RequestTimingMiddleware
from service.middleware import BodySizeLimitMiddleware
from service.routes import chains, evaluate, health, metrics, motion, pictures, syntheses
from worker.connection import connect, connect_async
from worker.exceptions import (
    AlreadyFinal,
    NoSuchSynthesis,
    QuotaExceeded,
    ReplicationShortfall,
    StoreFull,
)
from worker.memory import MemoryGauge
from worker.settings import Settings
from worker.warmup import warm_solver

log = logging.getLogger(__name__)

API_VERSION = "1.0.0"
"""Version of the HTTP contract (v1 paths)."""


def make_redis(settings: Settings) -> Redis:
    """Return the API's Redis client.

    Timeouts are short and retries few, so that an unreachable Redis turns into a 503 within
    a few seconds instead of a hang (redis-py's default retries 10 times with backoff).
    """
    return connect(settings, **_client_options(settings, Retry))


def make_async_redis(settings: Settings) -> AsyncRedis:
    """The ``redis.asyncio`` twin of :func:`make_redis`, for the async routes."""
    return connect_async(settings, **_client_options(settings, AsyncRetry))


def _client_options(settings: Settings, retry: Any) -> dict[str, Any]:
    if not settings.external_redis:
        raise ValueError("the API needs settings.redis_url or redis_sentinels (the embedded "
                         "mode sets the URL)")
    return {
        "socket_connect_timeout": settings.redis_timeout,
        "socket_timeout": settings.redis_timeout,
        "retry": retry(ExponentialBackoff(cap=0.2, base=0.05), 1),
        "health_check_interval": 30,
    }


async def _on_validation_error(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    return JSONResponse(status_code=422, content={"detail": [error_item(e) for e in exc.errors()]})


def _state_limits(schema: dict[str, Any], settings: Settings) -> None:
    """Write this service's caps into the request schemas, so that the schema tells clients
    (and generators) the real limits rather than the solver's hard ones."""
    for name, component in schema.get("components", {}).get("schemas", {}).items():
        fields = component.get("properties", {})
        if name.endswith(("SynthesisRequest", "EvaluateRequest")):
            _cap(fields, "locations", "maxItems", settings.max_locations)
        if name.endswith("SynthesisRequest"):
            _cap(fields, "starts", "maximum", settings.max_starts)
            _cap(fields, "initial_guesses", "maxItems", settings.max_starts)
        if name.endswith("Options"):  # Options, PlanarRrOptions, ...
            _cap(fields, "max_iterations", "maximum", settings.max_iterations)
            length = fields.get("characteristic_length", {})
            for variant in length.get("anyOf", []):
                if variant.get("type") == "number":  # the other variant is "auto"
                    variant.pop("exclusiveMinimum", None)
                    variant["minimum"] = settings.min_characteristic_length
                    variant["maximum"] = settings.max_characteristic_length


def _cap(fields: dict[str, Any], field: str, keyword: str, limit: float) -> None:
    # The tighter of the model's own limit and this service's: both are enforced.
    if field in fields:
        fields[field][keyword] = min(fields[field].get(keyword, limit), limit)


async def _on_redis_error(request: Request, exc: Exception) -> JSONResponse:
    # The cause stays in the log: it names Redis' host and port, which clients need not know.
    log.warning("Redis unavailable: %s: %s", type(exc).__name__, exc)
    return JSONResponse(
        status_code=503,
        content={"detail": "the job store (Redis) is unavailable, try again later"},
        headers={"Retry-After": "5"},
    )


def _refused_for_now(retry_after: int) -> Any:
    # A full store: accepted syntheses go on (their writes wait for room), new ones wait.
    # Too few replicas: the client retries, with its Idempotency-Key if it sent one.
    async def handler(request: Request, exc: Exception) -> JSONResponse:
        detail = STORE_FULL if isinstance(exc, OutOfMemoryError) else str(exc)
        return JSONResponse(
            status_code=503, content={"detail": detail}, headers={"Retry-After": str(retry_after)}
        )

    return handler


STORE_FULL = "the job store is full (Redis refused the write for memory); retry later"
"""The answer when Redis itself refuses a write for memory: the store filled within the
memory gauge's ``memory_check_interval``, before the gauge saw it (StoreFull's answer)."""


async def _on_quota_exceeded(request: Request, exc: Exception) -> JSONResponse:
    return JSONResponse(status_code=429, content={"detail": str(exc)}, headers={"Retry-After": "10"})


async def _on_unexpected(request: Request, exc: Exception) -> JSONResponse:
    # A bug, or MemoryError: the traceback goes to the log, the client gets JSON it can parse
    # and nothing of the internals.
    log.error("unhandled %s on %s %s", type(exc).__name__, request.method, request.url.path,
              exc_info=exc)
    return JSONResponse(status_code=500, content={"detail": "internal error; it was logged"})


async def _on_http_error(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, StarletteHTTPException)
    headers = dict(exc.headers or {})
    if exc.status_code == 400 and exc.detail == _FASTAPI_BODY_ERROR:
        # FastAPI's answer to a body json.loads cannot read for another reason than bad JSON
        # syntax: bytes that are not UTF-8, or nesting too deep for the parser.
        return JSONResponse(
            status_code=422,
            content={
                "detail": [
                    {
                        "loc": ["body"],
                        "msg": "the body is not readable JSON (UTF-8, nested at most a few "
                        "hundred levels)",
                        "type": "json_invalid",
                    }
                ]
            },
        )
    if exc.status_code == 405:
        # Starlette's Allow names only the first route that matched the path; a path with
        # GET and DELETE routes must list both.
        headers["Allow"] = ", ".join(_allowed_methods(request))
    return JSONResponse(
        status_code=exc.status_code, content={"detail": exc.detail}, headers=headers
    )


_FASTAPI_BODY_ERROR = "There was an error parsing the body"


_METHODS = ("GET", "POST", "PUT", "PATCH", "DELETE")


def _allowed_methods(request: Request) -> list[str]:
    # A method is allowed when some route (included routers among them) fully matches the
    # path with it.
    methods = {
        method
        for method in _METHODS
        for route in request.app.router.routes
        if route.matches({**request.scope, "method": method})[0] == Match.FULL
    }
    if "GET" in methods:
        methods.add("HEAD")
    return sorted(methods)


async def _on_no_such_synthesis(request: Request, exc: Exception) -> JSONResponse:
    return JSONResponse(status_code=404, content={"detail": str(exc)})


async def _on_already_final(request: Request, exc: Exception) -> JSONResponse:
    return JSONResponse(status_code=409, content={"detail": str(exc)})


def _mount_docs(app: FastAPI) -> None:
    """``/docs``: Swagger UI from the assets a Python package ships, so that it renders offline."""
    import swagger_ui_bundle

    app.mount("/docs/assets", StaticFiles(directory=swagger_ui_bundle.swagger_ui_path),
              name="swagger-ui")

    @app.get("/docs", include_in_schema=False)
    def docs() -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url=app.openapi_url or "/openapi.json",
            title=f"{app.title}: API",
            swagger_js_url="/docs/assets/swagger-ui-bundle.js",
            swagger_css_url="/docs/assets/swagger-ui.css",
            swagger_favicon_url="/docs/assets/favicon-32x32.png",
        )


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the app.

    Parameters
    ----------
    settings : Settings, optional
        Defaults to ``Settings()`` read from the environment; ``redis_url`` must be set.
    """
    settings = settings or Settings()
    check_access_mode(settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        app.state.redis = make_redis(settings)
        app.state.aredis = make_async_redis(settings)
        app.state.memory = MemoryGauge(
            app.state.redis, settings.admission_memory_fraction, settings.memory_check_interval
        )
        app.state.metrics.registry.register(
            FarmCollector(app.state.redis, settings.queue_name)
        )
        # /v1/evaluate, pictures and motion run the solver in this process: its compiled
        # kernels are loaded (or, once per install, compiled) now, never inside a request.
        await anyio.to_thread.run_sync(warm_solver)
        try:
            yield
        finally:
            await app.state.aredis.aclose()
            app.state.redis.close()

    app = FastAPI(
        title="motionsynth",
        version=API_VERSION,
        summary="Approximate motion synthesis of dyads and closed chains, farmed over rq workers.",
        lifespan=lifespan,
        docs_url=None,  # served below from local assets: no CDN
        redoc_url=None,
    )
    app.state.settings = settings
    app.state.metrics = Metrics()
    # Innermost, so that a 401 is timed like any answer; still before the app reads a body.
    app.add_middleware(KeyGateMiddleware, settings=settings)
    app.add_middleware(RequestTimingMiddleware, metrics=app.state.metrics)
    app.add_middleware(BodySizeLimitMiddleware, max_bytes=settings.max_body_bytes)
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origins,
            allow_methods=["GET", "POST", "DELETE"],
            allow_headers=["*"],
        )
    app.add_exception_handler(RequestValidationError, _on_validation_error)
    app.add_exception_handler(RedisError, _on_redis_error)
    app.add_exception_handler(NoSuchSynthesis, _on_no_such_synthesis)
    app.add_exception_handler(AlreadyFinal, _on_already_final)
    app.add_exception_handler(QuotaExceeded, _on_quota_exceeded)
    app.add_exception_handler(StoreFull, _refused_for_now(settings.full_retry_after))
    app.add_exception_handler(OutOfMemoryError, _refused_for_now(settings.full_retry_after))
    app.add_exception_handler(ReplicationShortfall, _refused_for_now(5))
    app.add_exception_handler(StarletteHTTPException, _on_http_error)
    app.add_exception_handler(Exception, _on_unexpected)
    for module in (syntheses, pictures, motion, evaluate, chains):
        # Every /v1 route: an API key when keys are set (get_owner answers 401 otherwise).
        app.include_router(module.router, dependencies=[Depends(get_owner)], responses=UNAUTHORIZED)
    for module in (health, metrics):  # open: probes and Prometheus' scraper carry no key
        app.include_router(module.router)
    if is_open(settings):
        log.warning("no MOTIONSYNTH_API_KEYS set: the service is open, without authentication")
    else:
        log.info("API keys required on /v1 (%d configured)", len(settings.api_keys))

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = get_openapi(
                title=app.title, version=app.version, summary=app.summary, routes=app.routes
            )
            _state_limits(schema, settings)
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]  # FastAPI's documented way to extend the schema

    _mount_docs(app)
    static = Path(__file__).with_name("static")
    app.mount("/static", StaticFiles(directory=static), name="static")
    index = static / "index.html"

    examples = Path(__file__).resolve().parents[1] / "examples"

    @app.get("/examples", include_in_schema=False)
    def shipped_examples() -> dict[str, Any]:
        """The shipped example requests by name, for the page (empty outside a source tree)."""
        files = sorted(examples.glob("*.json")) if examples.is_dir() else []
        return {f.stem: json.loads(f.read_text(encoding="utf-8")) for f in files}

    @app.get("/favicon.ico", include_in_schema=False)
    def favicon() -> FileResponse:
        """The page's icon (an SVG: every browser the page supports reads one)."""
        return FileResponse(static / "favicon.svg", media_type="image/svg+xml")

    @app.get("/", include_in_schema=False)
    def home() -> HTMLResponse:
        """The small web page, if it is installed."""
        if not index.is_file():
            return HTMLResponse('<p>motionsynth: see <a href="/docs">/docs</a></p>')
        return HTMLResponse(index.read_text(encoding="utf-8"))

    return app
