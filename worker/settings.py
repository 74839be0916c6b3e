"""The one settings class, shared by the API and the workers.

It lives in the worker package, the lower of the two layers, so that both import it and the
worker imports nothing of the service. It loads pydantic-settings only, no web framework.

Every field reads from the environment as ``MOTIONSYNTH_<FIELD>`` (``MOTIONSYNTH_CHUNK_SIZE``
and so on), except the Redis URL which is the conventional ``REDIS_URL``. An unset or empty
``REDIS_URL`` means the embedded mode of ``motionsynth serve``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    AliasChoices,
    Field,
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    SecretStr,
    ValidationInfo,
    field_validator,
)
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from solver.synthesis.defects import MAX_LINK_RATIO, MAX_SIZE, MIN_TRAVEL_DEG
from worker import constants as c
from worker import secret_file


class Settings(BaseSettings):
    """Service and worker configuration."""

    model_config = SettingsConfigDict(
        env_prefix="MOTIONSYNTH_", extra="ignore", populate_by_name=True, frozen=True
    )

    redis_password_file: Path | None = Field(
        default=None,
        validation_alias=AliasChoices("REDIS_PASSWORD_FILE", "MOTIONSYNTH_REDIS_PASSWORD_FILE"),
        description="A file holding the Redis password (a Docker secret), put into "
        "REDIS_URL, which then names at most the user: the password stays out of the "
        "environment and of command lines.",
    )
    redis_url: str | None = Field(
        default=None,
        validation_alias=AliasChoices("REDIS_URL", "MOTIONSYNTH_REDIS_URL"),
        description="Redis to queue on and store in; None runs the embedded store.",
    )
    redis_sentinels: Annotated[list[str], NoDecode] = Field(
        default_factory=list,
        validation_alias=AliasChoices("REDIS_SENTINELS", "MOTIONSYNTH_REDIS_SENTINELS"),
        description="Redis Sentinels as host:port, comma separated in the environment; when "
        "set, API and workers find the master through them and REDIS_URL is not used.",
    )
    redis_sentinel_master: str = Field(
        default="motionsynth",
        min_length=1,
        validation_alias=AliasChoices("REDIS_SENTINEL_MASTER", "MOTIONSYNTH_REDIS_SENTINEL_MASTER"),
        description="The master's name in the sentinels' configuration.",
    )
    redis_sentinel_password: SecretStr | None = Field(
        default=None,
        validation_alias=AliasChoices(
            "REDIS_SENTINEL_PASSWORD", "MOTIONSYNTH_REDIS_SENTINEL_PASSWORD"
        ),
        description="Password of the sentinels (none: they need none).",
    )
    redis_password: SecretStr | None = Field(
        default=None,
        validation_alias=AliasChoices("REDIS_PASSWORD", "MOTIONSYNTH_REDIS_PASSWORD"),
        description="Password of the master and replicas that sentinels name (with REDIS_URL "
        "the password is the URL's, and this one is not used).",
    )
    redis_min_replica_acks: NonNegativeInt = Field(
        default=0,
        description="Replicas that must hold a submission before it is answered 202 (Redis "
        "WAIT); 0: none. With Sentinel, 1 keeps a failover from losing an accepted synthesis.",
    )
    redis_replica_ack_timeout: PositiveFloat = Field(
        default=1.0,
        description="Seconds a submission waits for those replicas (below redis_timeout); "
        "503 when fewer acknowledged it.",
    )
    redis_db: NonNegativeInt = Field(
        default=0, description="Database number on the master that sentinels name."
    )
    queue_name: str = Field(default=c.DEFAULT_QUEUE_NAME, min_length=1, description="rq queue.")
    result_ttl: PositiveInt = Field(
        default=c.DEFAULT_RESULT_TTL, description="Seconds requests, results and traces are kept."
    )
    chunk_size: PositiveInt | None = Field(
        default=None,
        description="Starts per chunk; unset: about 0.5 s of compute at the chain's hint, 8 to 64, "
        "at most an even share among the workers idle at submission (worker.constants.chunk_size_for).",
    )
    job_timeout: PositiveInt = Field(
        default=c.DEFAULT_JOB_TIMEOUT, description="Seconds one chunk or fan-in job may run."
    )
    chunk_retries: NonNegativeInt = Field(
        default=c.DEFAULT_CHUNK_RETRIES, description="Retries of a failed or abandoned chunk."
    )
    maintenance_interval: PositiveInt = Field(
        default=c.DEFAULT_MAINTENANCE_INTERVAL,
        description="Seconds between a worker's maintenance passes (requeues abandoned jobs).",
    )
    job_monitoring_interval: PositiveInt = Field(
        default=c.DEFAULT_JOB_MONITORING_INTERVAL, description="Seconds between heartbeats."
    )
    cors_origins: Annotated[list[str], NoDecode] = Field(
        default_factory=list,
        description="Origins allowed by CORS, comma separated in the environment; '*' for any.",
    )
    max_starts: PositiveInt = Field(default=4096, description="Most starts per request.")
    max_locations: PositiveInt = Field(default=1000, description="Most locations per request.")
    max_body_bytes: PositiveInt = Field(
        default=1_000_000, description="Largest request body in bytes (413 above)."
    )
    redis_timeout: PositiveFloat = Field(
        default=2.0,
        description="Socket timeout of the API's Redis client, so a dead Redis answers 503.",
    )
    admission_memory_fraction: float = Field(
        default=0.8,
        gt=0,
        le=1,
        description="Fraction of Redis' maxmemory above which new syntheses are refused (503 "
        "with Retry-After) and /readyz says not ready; the rest is room for the accepted ones.",
    )
    memory_check_interval: PositiveFloat = Field(
        default=1.0, description="Seconds the API reuses one reading of Redis' used memory."
    )
    full_retry_after: PositiveInt = Field(
        default=30, description="Retry-After seconds of a submission refused for memory."
    )
    embedded_store: Literal["auto", "redis-server", "fakeredis"] = Field(
        default="auto",
        description="Store of the embedded mode: a redis-server on PATH, else fakeredis.",
    )

    # -- farming at scale: batches, API processes ----------------------------
    max_batch: PositiveInt = Field(
        default=c.DEFAULT_MAX_BATCH, description="Most requests in one POST /v1/syntheses:batch."
    )
    api_workers: PositiveInt = Field(
        default=1, description="API processes `motionsynth serve` runs (uvicorn workers)."
    )

    # -- access and resource caps: a service on a network (issue 8) --------------------------
    open: bool | None = Field(
        default=None,
        description="Access mode: unset runs open when no API keys are set (the demo); 0 "
        "requires keys (the API refuses to start without); 1 runs open, and refuses keys.",
    )
    api_keys_file: Path | None = Field(
        default=None,
        description="A file of API keys, one a line or comma separated (a Docker secret); "
        "added to MOTIONSYNTH_API_KEYS.",
    )
    api_keys: Annotated[tuple[SecretStr, ...], NoDecode] = Field(
        default=(),
        validate_default=True,  # so that keys from api_keys_file are read without any here
        description="API keys, comma separated in the environment; none: the service is open.",
    )
    max_active_per_key: PositiveInt = Field(
        default=16, description="Most queued or running syntheses per API key (429 above)."
    )
    max_grid_cells: PositiveInt = Field(
        default=2**23,
        description="Most joint-grid points times locations of one request (the grid search's "
        "memory: a few floats per cell).",
    )
    max_iterations: PositiveInt = Field(
        default=1000, description="Most outer iterations per start (options.max_iterations)."
    )
    max_start_locations: PositiveInt = Field(
        default=500_000, description="Most starts times locations of one synthesis."
    )
    max_synthesis_seconds: PositiveInt = Field(
        default=3600, description="Seconds a synthesis may take before it is failed."
    )
    worker_memory_mb: NonNegativeInt = Field(
        default=4096,
        description="Address space in MiB one forked job of a worker may use (0: no limit); a "
        "synthesis that needs more fails with the reason (a chunk small enough to run in the "
        "worker's thread, inline_cells, runs without it).",
    )
    inline_cells: NonNegativeInt = Field(
        default=2**20,
        description="A chunk whose search has at most this many grid cells (as "
        "max_grid_cells counts them) runs in a thread of its worker instead of a forked job "
        "process; 0: every job forks. Such a chunk needs well under 200 MB, far below "
        "worker_memory_mb, and skips the fork's 10-15 ms.",
    )
    worker_nice: int = Field(
        default=10, ge=0, le=19,
        description="Niceness of a worker's job processes (0-19): above the API's, so that "
        "the API answers at once while the jobs take every core.",
    )
    min_characteristic_length: PositiveFloat = Field(
        default=1e-6, description="Smallest options.characteristic_length accepted."
    )
    max_characteristic_length: PositiveFloat = Field(
        default=1e6, description="Largest options.characteristic_length accepted."
    )

    # -- the service's defaults for what a request leaves unset (issue 11) ------------------
    degenerate_min_travel_deg: float = Field(
        default=MIN_TRAVEL_DEG, ge=0, le=360,
        description="options.degenerate.min_travel_deg when a request does not set it.",
    )
    degenerate_max_link_ratio: float = Field(
        default=MAX_LINK_RATIO, ge=1,
        description="options.degenerate.max_link_ratio when a request does not set it.",
    )
    degenerate_max_size: PositiveFloat = Field(
        default=MAX_SIZE,
        description="options.degenerate.max_size when a request does not set it.",
    )

    @field_validator("api_keys", mode="before")
    @classmethod
    def _split_keys(cls, value: Any, info: ValidationInfo) -> Any:
        if isinstance(value, str):
            value = _split(value)
        path = info.data.get("api_keys_file")
        if path is not None:  # declared before api_keys, so already validated
            value = (*value, *_split(secret_file.read(path)))
        return value

    @field_validator("redis_url", mode="before")
    @classmethod
    def _empty_url_is_none(cls, value: Any) -> Any:
        return None if isinstance(value, str) and not value.strip() else value

    @field_validator("redis_sentinels", mode="before")
    @classmethod
    def _split_sentinels(cls, value: Any) -> Any:
        if isinstance(value, str):
            return [entry.strip() for entry in value.split(",") if entry.strip()]
        return value

    @property
    def external_redis(self) -> bool:
        """Whether a Redis is configured (a URL or sentinels); otherwise the embedded mode."""
        return bool(self.redis_url or self.redis_sentinels)

    @field_validator("redis_url")
    @classmethod
    def _password_from_file(cls, value: str | None, info: ValidationInfo) -> str | None:
        path = info.data.get("redis_password_file")
        if value is None or path is None:
            return value
        return secret_file.with_password(value, secret_file.read(path))

    @field_validator("cors_origins", mode="before")
    @classmethod
    def _split_origins(cls, value: Any) -> Any:
        if isinstance(value, str):
            return [origin.strip() for origin in value.split(",") if origin.strip()]
        return value


def _split(keys: str) -> tuple[str, ...]:
    # Commas or line breaks: a keys file may hold one key a line.
    return tuple(key.strip() for key in keys.replace("\n", ",").split(",") if key.strip())
