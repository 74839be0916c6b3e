"""How full Redis is, for admitting new work by memory (issue 21).

Under ``noeviction`` a Redis at its ``maxmemory`` refuses every write. The API therefore
stops accepting syntheses while the used memory is above a fraction of ``maxmemory``
(``MOTIONSYNTH_ADMISSION_MEMORY_FRACTION``), and the headroom above that fraction is what
the accepted ones write while they run; their writes wait for room rather than fail
(:mod:`worker.patient`). A Redis without a ``maxmemory`` has no limit to admit by.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any

from redis.exceptions import ResponseError

from worker.exceptions import StoreFull


@dataclass(frozen=True)
class StoreMemory:
    """Redis' used memory against its limit, as ``INFO memory`` reports them."""

    used: int
    """Bytes Redis counts against ``maxmemory`` (``used_memory``)."""
    limit: int
    """``maxmemory`` in bytes; 0 when none is set."""

    @property
    def fraction(self) -> float | None:
        """``used / limit``; None without a limit."""
        return self.used / self.limit if self.limit else None

    def over(self, threshold: float) -> bool:
        """Whether the used memory is above ``threshold`` of the limit (never without one)."""
        fraction = self.fraction
        return fraction is not None and fraction > threshold


def read_memory(connection: Any) -> StoreMemory:
    """One ``INFO memory`` of a sync client (a read: a full Redis answers it).

    A store without ``INFO`` (fakeredis, the embedded mode's fallback) has no limit to
    admit by: it reads as no ``maxmemory``.
    """
    try:
        info = connection.info("memory")
    except ResponseError:
        return StoreMemory(used=0, limit=0)
    return StoreMemory(
        used=int(info.get("used_memory") or 0), limit=int(info.get("maxmemory") or 0)
    )


class MemoryGauge:
    """:func:`read_memory`, cached for ``max_age`` seconds so that a submission seldom pays
    a round trip for it; shared by the threads of one API process.

    Parameters
    ----------
    connection : redis.Redis
        The API's sync client.
    threshold : float
        Fraction of ``maxmemory`` above which :meth:`full` is true.
    max_age : float
        Seconds a reading is used before ``INFO`` is asked again.
    """

    def __init__(self, connection: Any, threshold: float, max_age: float) -> None:
        self._connection = connection
        self.threshold = threshold
        self._max_age = max_age
        self._lock = threading.Lock()
        self._reading: StoreMemory | None = None
        self._read_at = -float("inf")

    def reading(self) -> StoreMemory:
        """The latest reading, read again when older than ``max_age``; raises
        ``redis.RedisError`` when Redis does not answer."""
        with self._lock:
            if time.monotonic() - self._read_at >= self._max_age or self._reading is None:
                self._reading = read_memory(self._connection)
                self._read_at = time.monotonic()
            return self._reading

    def full(self) -> bool:
        """Whether new work must wait: the used memory is above the threshold."""
        return self.reading().over(self.threshold)

    def admit(self) -> None:
        """Raise :class:`~worker.exceptions.StoreFull` when new work must wait."""
        reading = self.reading()
        if reading.over(self.threshold):
            raise StoreFull(reading.fraction or 1.0, self.threshold)
