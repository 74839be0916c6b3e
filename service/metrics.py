"""Prometheus metrics of the farm, through ``prometheus-client``.

Most figures live in Redis, because workers run in other processes and on other machines:
queue depths, syntheses by status, registered workers, and the chunk and fan-in durations
that workers add up (:mod:`worker.stats`). A collector reads them at scrape time. API
request latency is observed here, per process (with several API processes, each scrape
sees the one that answered).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

from prometheus_client import CollectorRegistry, Histogram
from prometheus_client.core import (
    CounterMetricFamily,
    GaugeMetricFamily,
    HistogramMetricFamily,
    Metric,
)
from prometheus_client.registry import Collector
from redis import Redis
from rq import Worker
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from worker import constants as c
from worker import scheduler, stats
from worker.storage import SynthesisStore


class FarmCollector(Collector):
    """Reads the farm's state from Redis on every scrape."""

    def __init__(self, connection: Redis, queue_name: str) -> None:
        self.connection = connection
        self.queue_name = queue_name

    def collect(self) -> Iterator[Metric]:
        depth = GaugeMetricFamily(
            "motionsynth_queue_depth", "Jobs waiting in each rq queue.", labels=["queue"]
        )
        for name, count in scheduler.queue_depths(self.connection, self.queue_name).items():
            depth.add_metric([name], count)
        yield depth

        counts = SynthesisStore(self.connection).status_counts()
        by_status = GaugeMetricFamily(
            "motionsynth_syntheses",
            "Syntheses by status (finished, failed and canceled ones stay counted after expiry).",
            labels=["status"],
        )
        for status in c.STATUSES:
            by_status.add_metric([status], max(0, counts.get(status, 0)))
        yield by_status

        yield GaugeMetricFamily(
            "motionsynth_workers_alive",
            "rq workers registered on this Redis (a dead one drops out after its TTL).",
            value=Worker.count(connection=self.connection),
        )

        chunks = stats.read(self.connection, stats.CHUNKS)
        yield _histogram(
            "motionsynth_chunk_duration_seconds", "Wall time of one chunk job.", "chain", chunks
        )
        starts = CounterMetricFamily(
            "motionsynth_starts", "Starts run by the workers.", labels=["chain"]
        )
        rate = GaugeMetricFamily(
            "motionsynth_starts_per_second",
            "Starts per second of chunk time, per worker (starts over the chunks' summed time).",
            labels=["chain"],
        )
        for chain, series in sorted(chunks.items()):
            starts.add_metric([chain], series["starts"])
            rate.add_metric([chain], series["starts"] / series["sum"] if series["sum"] else 0.0)
        yield starts
        yield rate

        yield _histogram(
            "motionsynth_fanin_latency_seconds",
            "Seconds from a synthesis' last chunk settled to its result written.",
            None,
            stats.read(self.connection, stats.FANIN),
        )


def _histogram(
    name: str, documentation: str, label: str | None, series: dict[str, dict[str, Any]]
) -> HistogramMetricFamily:
    family = HistogramMetricFamily(name, documentation, labels=[label] if label else None)
    for value, data in sorted(series.items()):
        family.add_metric([value] if label else [], data["buckets"], data["sum"])
    return family


class Metrics:
    """The registry of one app: the API's request latency, and the farm collector once the
    app has its Redis client."""

    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        self.request_seconds = Histogram(
            "motionsynth_api_request_duration_seconds",
            "Time to answer an HTTP request, by route template, method and status.",
            ["method", "route", "status"],
            buckets=(0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5),
            registry=self.registry,
        )


class RequestTimingMiddleware:
    """Observe every HTTP request's latency, labelled by its route template (not its path,
    which holds ids and would make a series per synthesis). A stream counts until its
    headers are sent."""

    def __init__(self, app: ASGIApp, metrics: Metrics) -> None:
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        t0 = time.perf_counter()

        async def timed_send(message: Message) -> None:
            if message["type"] == "http.response.start":
                route = scope.get("route")
                self.metrics.request_seconds.labels(
                    scope["method"], getattr(route, "path", "unmatched"), str(message["status"])
                ).observe(time.perf_counter() - t0)
            await send(message)

        await self.app(scope, receive, timed_send)
