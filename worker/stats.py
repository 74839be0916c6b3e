"""Durations that workers observe, kept in Redis so that the API's ``/metrics`` can export them.

Workers are separate processes, often on other machines, so they cannot share an in-process
Prometheus registry; they add to histogram buckets in Redis instead, and the API reads them
at scrape time (:mod:`service.metrics`). One hash per series:

``motionsynth:stats:<series>:<label>``  hash: ``count``, ``sum``, ``starts`` and one
                                        ``le:<bound>`` count per histogram bucket
"""

from __future__ import annotations

import bisect
from typing import Any

from redis import Redis

from worker import constants as c

BUCKETS = (0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 120.0, 300.0, 900.0, 1800.0)
"""Upper bounds (seconds) of the histogram buckets; a last, infinite one is implied."""

CHUNKS = "chunk"
"""Series: wall time of one chunk, labelled by chain (with the starts it ran)."""

FANIN = "fanin"
"""Series: seconds from the last chunk settled to the result written, one label ``all``."""


def _key(series: str, label: str) -> str:
    return f"{c.KEY_PREFIX}:stats:{series}:{label}"


def observe(connection: Redis, series: str, label: str, seconds: float, starts: int = 0) -> None:
    """Add one observation (and the starts it covered) to a series."""
    position = bisect.bisect_left(BUCKETS, seconds)
    bound = f"{BUCKETS[position]:g}" if position < len(BUCKETS) else "+Inf"
    key = _key(series, label)
    with connection.pipeline(transaction=False) as pipe:
        pipe.hincrby(key, f"le:{bound}", 1)
        pipe.hincrby(key, "count", 1)
        pipe.hincrbyfloat(key, "sum", seconds)
        if starts:
            pipe.hincrby(key, "starts", starts)
        pipe.execute()


def read(connection: Redis, series: str) -> dict[str, dict[str, Any]]:
    """Every label of a series: ``{label: {"buckets": [(bound, cumulative)], "count", "sum",
    "starts"}}``, buckets cumulative as Prometheus wants them."""
    prefix = _key(series, "")
    out: dict[str, dict[str, Any]] = {}
    for raw_key in connection.scan_iter(match=prefix + "*", count=100):
        key = raw_key.decode() if isinstance(raw_key, bytes) else raw_key
        fields = {
            (k.decode() if isinstance(k, bytes) else k): float(v)
            for k, v in connection.hgetall(key).items()
        }
        running = 0.0
        buckets = []
        for bound in [*(f"{b:g}" for b in BUCKETS), "+Inf"]:
            running += fields.get(f"le:{bound}", 0.0)
            buckets.append((bound, running))
        out[key[len(prefix) :]] = {
            "buckets": buckets,
            "count": fields.get("count", 0.0),
            "sum": fields.get("sum", 0.0),
            "starts": fields.get("starts", 0.0),
        }
    return out
