"""Redis clients of the API and the workers: one URL, or the master that Sentinel names.

With ``REDIS_SENTINELS`` (``host:port,host:port,...``) the clients ask those sentinels for
the address of the master named ``REDIS_SENTINEL_MASTER`` and ask again whenever a
connection fails or the node they reach has become a replica: after a failover they follow
the promoted replica by themselves (redis-py's ``redis.sentinel``, which rq accepts as its
connection). Otherwise they connect to ``REDIS_URL``.

The workers' client is a :class:`worker.patient.PatientRedis` (writes wait for room in a
full store) that also rides out a lost connection for a while
(:data:`worker.constants.WORKER_RETRY_ATTEMPTS`): a
failover takes seconds, and a chunk whose write failed over it would be retried whole.
"""

from __future__ import annotations

from typing import Any, Protocol

from redis import Redis
from redis.asyncio import Redis as AsyncRedis
from redis.asyncio.sentinel import Sentinel as AsyncSentinel
from redis.backoff import ExponentialBackoff
from redis.retry import Retry
from redis.sentinel import Sentinel

from worker import constants as c
from worker.patient import PatientRedis


class RedisSettings(Protocol):
    """The settings a client is built from (the fields of ``Settings`` of that name)."""

    @property
    def redis_url(self) -> str | None: ...
    @property
    def redis_sentinels(self) -> list[str]: ...
    @property
    def redis_sentinel_master(self) -> str: ...
    @property
    def redis_sentinel_password(self) -> Any: ...
    @property
    def redis_password(self) -> Any: ...
    @property
    def redis_db(self) -> int: ...


def sentinel_addresses(entries: list[str]) -> list[tuple[str, int]]:
    """``["host:port", ...]`` as ``[(host, port), ...]``; raises ValueError naming a bad one."""
    addresses = []
    for entry in entries:
        host, sep, port = entry.strip().rpartition(":")
        if not sep or not host or not port.isdigit():
            raise ValueError(f"a sentinel is host:port, got {entry!r}")
        addresses.append((host.strip("[]"), int(port)))
    return addresses


def _secret(value: Any) -> str | None:
    if value is None:
        return None
    text = value.get_secret_value() if hasattr(value, "get_secret_value") else str(value)
    return text or None


def _sentinel_arguments(settings: RedisSettings, options: dict[str, Any]) -> dict[str, Any]:
    # The sentinels get the same timeouts as the data connections, their own password.
    timeouts = {k: v for k, v in options.items() if k.startswith("socket_")}
    return {
        "sentinels": sentinel_addresses(settings.redis_sentinels),
        "sentinel_kwargs": {**timeouts, "password": _secret(settings.redis_sentinel_password)},
        "password": _secret(settings.redis_password),
        "db": settings.redis_db,
        **options,
    }


def connect(settings: RedisSettings, client_class: type[Redis] = Redis, **options: Any) -> Redis:
    """A sync client of ``client_class`` for the settings' Redis (see the module notes).

    ``options`` are redis-py connection arguments (timeouts, retry).
    """
    if settings.redis_sentinels:
        sentinel = Sentinel(**_sentinel_arguments(settings, options))
        client: Redis = sentinel.master_for(settings.redis_sentinel_master, redis_class=client_class)
        return client
    if not settings.redis_url:
        raise ValueError("neither REDIS_URL nor REDIS_SENTINELS is set")
    # The URL carries its own password: a REDIS_PASSWORD exported for docker compose in
    # the same shell must not be sent to a Redis that has none.
    return client_class.from_url(settings.redis_url, **options)


def connect_async(settings: RedisSettings, **options: Any) -> AsyncRedis:
    """As :func:`connect`, a ``redis.asyncio`` client (the API's async routes)."""
    if settings.redis_sentinels:
        sentinel = AsyncSentinel(**_sentinel_arguments(settings, options))
        master: AsyncRedis = sentinel.master_for(settings.redis_sentinel_master)
        return master
    if not settings.redis_url:
        raise ValueError("neither REDIS_URL nor REDIS_SENTINELS is set")
    return AsyncRedis.from_url(settings.redis_url, **options)


def connect_worker(settings: RedisSettings) -> PatientRedis:
    """The workers' client: patient with a full store, and riding out a failover."""
    retry = Retry(
        ExponentialBackoff(cap=c.WORKER_RETRY_MAX_DELAY, base=c.WORKER_RETRY_MIN_DELAY),
        c.WORKER_RETRY_ATTEMPTS,
    )
    client = connect(settings, PatientRedis, retry=retry)
    assert isinstance(client, PatientRedis)
    return client

