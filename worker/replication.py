"""Submissions that a replica holds before they are acknowledged (Redis Sentinel).

A Redis master replicates asynchronously: a write it answered may not have reached a
replica when it dies, and a replica promoted by the sentinels then lacks it. For a
submission that would be a synthesis answered 202 and lost. With
``MOTIONSYNTH_REDIS_MIN_REPLICA_ACKS`` > 0 the API sends ``WAIT`` after the submission's
transaction, on the same connection (``WAIT`` counts the replicas that acknowledged that
connection's writes), and answers 503 unless enough replicas acknowledged it in time.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from redis import Redis
from redis.client import Pipeline
from redis.exceptions import ConnectionError as RedisConnectionError

from worker import constants as c
from worker.exceptions import ReplicationShortfall


class _PinnedPipeline(Pipeline):
    """A transaction pipeline that keeps its connection past ``execute()`` (which resets
    a pipeline and hands its connection back to the pool), so that ``WAIT`` follows on
    the connection that wrote."""

    def reset(self) -> None:  # type: ignore[override]  # Pipeline.reset, not RESET
        """Reset the pipeline's state, keeping its connection (unwatched)."""
        kept: Any = self.connection
        if self.watching and kept is not None:
            # Pipeline.reset sends UNWATCH only to a connection it releases.
            try:
                kept.send_command("UNWATCH")
                kept.read_response()
            except RedisConnectionError:
                kept.disconnect()
        self.connection = None
        super().reset()
        self.connection = kept


@contextmanager
def pinned_pipeline(connection: Redis) -> Iterator[Pipeline]:
    """A transaction pipeline on one connection until the block ends."""
    pipe = _PinnedPipeline(connection.connection_pool, connection.response_callbacks, True, None)
    try:
        yield pipe
    finally:
        Pipeline.reset(pipe)  # unwatches, and hands the connection back to the pool


PROBE_KEY = f"{c.KEY_PREFIX}:replication-probe"
"""Written by :func:`confirm_replicated`: a write of its own to ``WAIT`` for."""


def confirm_replicated(pipe: Pipeline, replicas: int, timeout: float) -> None:
    """Make sure the replicas hold what the master wrote so far (a replayed submission's
    first request may have been answered 503 for want of replicas): a write of the probe
    key, then :func:`wait_for_replicas` for it; replication keeps order, so replicas that
    acknowledged it hold everything written before."""
    if replicas <= 0:
        return
    if pipe.watching:
        pipe.unwatch()
    pipe.set(PROBE_KEY, b"1", ex=60)
    pipe.execute()
    wait_for_replicas(pipe, replicas, timeout)


def wait_for_replicas(pipe: Pipeline, replicas: int, timeout: float) -> None:
    """``WAIT`` until ``replicas`` replicas acknowledged the pipeline's writes, for at most
    ``timeout`` seconds; raise :class:`ReplicationShortfall` when fewer did."""
    if replicas <= 0:
        return
    conn: Any = pipe.connection
    if conn is None:
        raise RuntimeError("wait_for_replicas follows a write on a pinned_pipeline")
    conn.send_command("WAIT", replicas, max(1, int(timeout * 1000)))
    acked = int(conn.read_response())
    if acked < replicas:
        raise ReplicationShortfall(acked, replicas, timeout)
