"""Service benchmark (not a test): farming speed-up over workers, and submission latency.

It runs the real processes (``motionsynth serve`` with ``REDIS_URL`` and ``motionsynth
worker``) on a real Redis database that it flushes, and prints:

1. the wall time of one 256-start ``planar_rr`` job on the paper's task, from POST to
   ``finished``, with 1 and with 2 workers, and the speed-up between them (plus the same
   starts in one process with ``solver.multistart.solve`` for reference);
2. the p50 and p99 latency of 200 POSTs sent by 20 concurrent clients (the API alone, no
   workers running, so that the figure is the API's and Redis', not CPU contention).

Usage::

    python bench/service_bench.py [--redis-url redis://127.0.0.1:6379/14] [--starts 256]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import threading
import time
from datetime import datetime
from pathlib import Path
from typing import Any

import httpx
from redis import Redis

from service.processes import LocalService
from solver.multistart import solve
from solver.schema import parse_synthesis
from worker.storage import SynthesisStore

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "planar_rr.json"


def farm_wall_time(
    redis_url: str, workers: int, body: dict[str, Any], log_dir: Path
) -> dict[str, Any]:
    """Seconds from POST to ``finished`` for one job, with ``workers`` workers."""
    with Redis.from_url(redis_url) as redis:
        redis.flushdb()
    service = LocalService(redis_url, workers=workers, log_dir=log_dir / f"w{workers}")
    with service, httpx.Client(base_url=service.base_url, timeout=30) as client:
        t0 = time.perf_counter()
        sid = client.post("/v1/syntheses", json=body).raise_for_status().json()["id"]
        while True:
            view = client.get(f"/v1/syntheses/{sid}").raise_for_status().json()
            if view["status"] in ("finished", "failed", "canceled"):
                break
            time.sleep(0.05)
        wall = time.perf_counter() - t0
    if view["status"] != "finished":
        raise RuntimeError(f"the job ended {view['status']}: {view['error']}")
    return {
        "wall_s": wall,
        "best": view["result"]["best"]["objective"],
        "chunks": view["chunks"]["total"],
        "workers": view["chunks"]["workers"],
        "busy": busy_seconds(redis_url, sid),
    }


def busy_seconds(redis_url: str, synthesis_id: str) -> dict[str, tuple[float, float]]:
    """Per worker: (wall, CPU) seconds spent in the chunks of a synthesis, from its records.

    CPU / wall is the share of a core the worker got: well below 1, the machine was busy
    with other work, which caps the speed-up whatever the service does.
    """
    busy: dict[str, tuple[float, float]] = {}
    with Redis.from_url(redis_url) as redis:
        for record in SynthesisStore(redis).chunks(synthesis_id):
            if record.worker and record.started_at and record.finished_at:
                spent = datetime.fromisoformat(record.finished_at) - datetime.fromisoformat(
                    record.started_at
                )
                wall, cpu = busy.get(record.worker, (0.0, 0.0))
                busy[record.worker] = (wall + spent.total_seconds(), cpu + (record.cpu_s or 0.0))
    return busy


def submission_latency(
    redis_url: str, body: dict[str, Any], log_dir: Path, clients: int = 20, total: int = 200
) -> tuple[list[float], float]:
    """Latencies (s) of ``total`` POSTs from ``clients`` threads, each with its own client,
    and the wall time of all of them."""
    with Redis.from_url(redis_url) as redis:
        redis.flushdb()
    latencies: list[float] = []
    lock = threading.Lock()
    with LocalService(redis_url, workers=0, log_dir=log_dir / "latency") as service:
        start = threading.Barrier(clients)

        def one_client(count: int) -> None:
            with httpx.Client(base_url=service.base_url, timeout=60) as client:
                client.get("/healthz")  # connect before the clock starts
                start.wait()
                for _ in range(count):
                    t0 = time.perf_counter()
                    client.post("/v1/syntheses", json=body).raise_for_status()
                    took = time.perf_counter() - t0
                    with lock:
                        latencies.append(took)

        per_client = [total // clients + (1 if k < total % clients else 0) for k in range(clients)]
        threads = [threading.Thread(target=one_client, args=(n,)) for n in per_client]
        t0 = time.perf_counter()
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        wall = time.perf_counter() - t0
    with Redis.from_url(redis_url) as redis:
        redis.flushdb()
    return latencies, wall


def percentile(values: list[float], q: float) -> float:
    """The q-quantile (0..1) with linear interpolation."""
    ordered = sorted(values)
    position = q * (len(ordered) - 1)
    lower = int(position)
    upper = min(lower + 1, len(ordered) - 1)
    return ordered[lower] + (ordered[upper] - ordered[lower]) * (position - lower)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--redis-url",
        default="redis://127.0.0.1:6379/14",
        help="a Redis database this benchmark may flush (default: db 14)",
    )
    parser.add_argument("--starts", type=int, default=256)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    body = dict(json.loads(EXAMPLE.read_text()), starts=args.starts, seed=args.seed)
    log_dir = Path(tempfile.mkdtemp(prefix="motionsynth-bench-"))
    print(f"planar_rr, paper's 10 locations, {args.starts} starts, seed {args.seed}")
    print(f"  process logs in {log_dir}")
    # Other work on the machine skews the speed-up; say how busy it was.
    print(f"  {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start")

    t0 = time.perf_counter()
    local = solve(parse_synthesis(body))
    in_process = time.perf_counter() - t0
    print(
        f"  in one process (solve):   {in_process:7.2f} s   best {local['best']['objective']:.6e}"
    )

    runs = {}
    for workers in (1, 2):
        runs[workers] = farm_wall_time(args.redis_url, workers, body, log_dir)
        r = runs[workers]
        print(
            f"  service, {workers} worker(s):      {r['wall_s']:7.2f} s   best {r['best']:.6e}"
            f"   {r['chunks']} chunks {r['workers']}"
        )
        for name, (wall, cpu) in sorted(r["busy"].items()):
            share = cpu / wall if wall else 0.0
            print(f"    {name}: {wall:6.2f} s in chunks, {cpu:6.2f} s CPU ({share:.0%} of a core)")
    print(f"  speed-up 1 -> 2 workers:  {runs[1]['wall_s'] / runs[2]['wall_s']:7.2f} x")
    same = runs[1]["best"] == runs[2]["best"] == local["best"]["objective"]
    print(f"  same best objective in all three runs: {same}")

    latency_body = dict(body, starts=32)
    latencies, wall = submission_latency(args.redis_url, latency_body, log_dir)
    print(
        f"submission latency, {len(latencies)} POSTs (32 starts each) from 20 concurrent clients:"
    )
    p50, p99 = (percentile(latencies, q) * 1e3 for q in (0.50, 0.99))
    mean, worst = statistics.fmean(latencies) * 1e3, max(latencies) * 1e3
    print(f"  p50 {p50:7.1f} ms   p99 {p99:7.1f} ms   mean {mean:7.1f} ms   max {worst:7.1f} ms")
    print(f"  throughput {len(latencies) / wall:7.0f} POST/s (one API process)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
