"""A redis-server brought near or past its ``maxmemory`` (``noeviction``), for the full-store
tests.

Each test that fills a Redis starts its own (:class:`service.processes.DurableRedis`), never
the suite's shared one, whose other tests would then fail. A store is made full by writing
ballast and then setting ``maxmemory`` below the used memory by half the ballast: Redis
counts client buffers as used memory, which come and go by tens of kB, and a store filled
exactly to its limit let small writes through once a client disconnected. Deleting the
ballast makes room again.
"""

from __future__ import annotations

from redis import Redis

BALLAST_PREFIX = "test-ballast:"
"""Keys of the ballast."""

BALLAST_BYTES = 16_384
"""Size of one ballast value."""


def used_memory(redis: Redis) -> int:
    """Bytes Redis counts as used."""
    return int(redis.info("memory")["used_memory"])


def counted_memory(redis: Redis) -> int:
    """Bytes Redis holds against ``maxmemory``: the used memory less what it does not count
    (its AOF buffer among them). Under load, an ``everysec`` server postpones writing that
    buffer while a background fsync runs, and a limit set from the used memory alone then let
    writes through once the buffer was written."""
    info = redis.info("memory")
    return int(info["used_memory"]) - int(info.get("mem_not_counted_for_evict", 0))


def limit_at(redis: Redis, fraction: float) -> int:
    """Set ``maxmemory`` so that the counted memory is ``fraction`` of it (``noeviction``)."""
    limit = int(counted_memory(redis) / fraction)
    redis.config_set("maxmemory-policy", "noeviction")
    redis.config_set("maxmemory", limit)
    return limit


def make_full(redis: Redis, ballast: int) -> int:
    """Write ``ballast`` bytes, then set ``maxmemory`` half of it below the used memory:
    every write is refused until :func:`empty` runs. Returns the ``maxmemory`` set."""
    redis.config_set("maxmemory-policy", "noeviction")
    redis.config_set("maxmemory", 0)  # room for the ballast itself
    value = b"\0" * BALLAST_BYTES
    count = -(-ballast // BALLAST_BYTES)
    for k in range(0, count, 64):
        with redis.pipeline(transaction=False) as pipe:
            for i in range(k, min(k + 64, count)):
                pipe.set(f"{BALLAST_PREFIX}{i}", value)
            pipe.execute()
    limit = counted_memory(redis) - ballast // 2
    redis.config_set("maxmemory", limit)
    return limit


def empty(redis: Redis) -> int:
    """Delete every ballast key (a delete is never refused); return how many there were."""
    keys = list(redis.scan_iter(match=BALLAST_PREFIX + "*", count=1000))
    for i in range(0, len(keys), 1000):
        redis.delete(*keys[i : i + 1000])
    return len(keys)
