"""``python -m worker.health``: exit 0 while a worker of this host is registered with rq.

docker-compose.yml's worker healthcheck. rq keeps a live worker's registration
(``rq:worker:<name>``) alive with heartbeats and lets it expire ``worker_ttl`` seconds after
they stop, so a registration that names this container's hostname is a worker that is
running and reaches Redis. A worker that hangs, lost Redis for good, or died without its
container noticing shows as unhealthy, with the reason on stderr.
"""

from __future__ import annotations

import socket
import sys

from redis import Redis, RedisError
from rq import Worker


def workers_of(connection: Redis, hostname: str) -> list[str]:
    """Names of the workers rq has registered from ``hostname``.

    Parameters
    ----------
    connection : redis.Redis
        The workers' Redis.
    hostname : str
        As rq records it (``socket.gethostname()`` of the worker's machine or container).
    """
    return sorted(w.name for w in Worker.all(connection=connection) if w.hostname == hostname)


def main() -> int:
    """Check this host's registration; 0 when healthy, 1 otherwise (a message on stderr)."""
    from worker.settings import Settings  # the shared settings: REDIS_URL and its password file

    settings = Settings()
    if not settings.redis_url:
        print("worker.health: REDIS_URL is not set", file=sys.stderr)
        return 1
    hostname = socket.gethostname()
    try:
        with Redis.from_url(settings.redis_url, socket_timeout=5, socket_connect_timeout=5) as redis:
            names = workers_of(redis, hostname)
    except RedisError as exc:  # never the URL: it holds the password
        print(f"worker.health: Redis failed: {type(exc).__name__}", file=sys.stderr)
        return 1
    if not names:
        print(f"worker.health: no worker of {hostname} is registered", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
