"""The one settings class, shared by the API and the workers.

Every field reads from the environment as ``MOTIONSYNTH_<FIELD>`` (``MOTIONSYNTH_CHUNK_SIZE``
and so on), except the Redis URL which is the conventional ``REDIS_URL``. An unset or empty
``REDIS_URL`` means the embedded mode of ``motionsynth serve``.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import (
    AliasChoices,
    Field,
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    field_validator,
)
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from worker import constants as c


class Settings(BaseSettings):
    """Service and worker configuration."""

    model_config = SettingsConfigDict(
        env_prefix="MOTIONSYNTH_", extra="ignore", populate_by_name=True, frozen=True
    )

    redis_url: str | None = Field(
        default=None,
        validation_alias=AliasChoices("REDIS_URL", "MOTIONSYNTH_REDIS_URL"),
        description="Redis to queue on and store in; None runs the embedded store.",
    )
    queue_name: str = Field(default=c.DEFAULT_QUEUE_NAME, min_length=1, description="rq queue.")
    result_ttl: PositiveInt = Field(
        default=c.DEFAULT_RESULT_TTL, description="Seconds requests, results and traces are kept."
    )
    chunk_size: PositiveInt = Field(default=c.DEFAULT_CHUNK_SIZE, description="Starts per chunk.")
    job_timeout: PositiveInt = Field(
        default=c.DEFAULT_JOB_TIMEOUT, description="Seconds one chunk or fan-in job may run."
    )
    chunk_retries: NonNegativeInt = Field(
        default=c.DEFAULT_CHUNK_RETRIES, description="Retries of a failed or abandoned chunk."
    )
    lease_ttl: PositiveInt = Field(
        default=c.DEFAULT_LEASE_TTL, description="Seconds after which a silent job is abandoned."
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

    @field_validator("redis_url", mode="before")
    @classmethod
    def _empty_url_is_none(cls, value: Any) -> Any:
        return None if isinstance(value, str) and not value.strip() else value

    @field_validator("cors_origins", mode="before")
    @classmethod
    def _split_origins(cls, value: Any) -> Any:
        if isinstance(value, str):
            return [origin.strip() for origin in value.split(",") if origin.strip()]
        return value
