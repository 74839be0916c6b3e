"""Round-trip benchmark (not a test): how long a small synthesis takes through the service,
and where that time goes.

It runs the real processes (``motionsynth serve`` with ``REDIS_URL`` and two ``motionsynth
worker``) on a redis-server of its own, and for each case (a 1-start ``planar_rr`` on the
paper's task; the paper's ``planar_4r`` request as shipped, 32 starts) prints, over
``--rounds`` runs after one warm-up, the median of: the wall time from POST to the final
event on the client's event stream; the synthesis' own compute (``elapsed_s``); and where
the wall time went (:func:`phases`).

Usage::

    python bench/roundtrip_bench.py [--rounds 5] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from datetime import datetime
from pathlib import Path
from typing import Any

import httpx
from redis import Redis
from service_bench import EXAMPLES, await_final, bench_redis

from service.processes import LocalService
from worker.storage import SynthesisStore

CASES = {
    "planar_rr, 1 start": ("planar_rr.json", {"starts": 1}),
    "planar_4r, as shipped": ("planar_4r.json", {}),
}


def phases(redis_url: str, synthesis_id: str, wall: float) -> dict[str, float]:
    """Where a round trip's wall time went, from the stored records (seconds): creation to
    the first chunk's start (pickup and fork), the chunks, the last chunk's end to the
    result (the merge, with a fan-in job's pickup and fork where there is one), and the rest
    (the POST before creation, the final event's way to the client)."""
    with Redis.from_url(redis_url) as redis:
        store = SynthesisStore(redis)
        meta, chunks = store.meta(synthesis_id), store.chunks(synthesis_id)
    at = datetime.fromisoformat
    created, finished = at(meta.created_at or ""), at(meta.finished_at or "")
    first = min(at(r.started_at) for r in chunks if r.started_at)
    last = max(at(r.finished_at) for r in chunks if r.finished_at)
    return {"to first chunk": (first - created).total_seconds(),
            "chunks": (last - first).total_seconds(),
            "merge": (finished - last).total_seconds(),
            "API and events": wall - (finished - created).total_seconds()}


def round_trip(client: httpx.Client, redis_url: str, body: dict[str, Any]) -> dict[str, float]:
    """One synthesis from POST to its final event: wall, compute and phases (seconds)."""
    t0 = time.perf_counter()
    sid = client.post("/v1/syntheses", json=body).raise_for_status().json()["id"]
    await_final(client, sid, "events")
    wall = time.perf_counter() - t0
    view = client.get(f"/v1/syntheses/{sid}").raise_for_status().json()
    if view["status"] != "finished":
        raise RuntimeError(f"the synthesis ended {view['status']}: {view['error']}")
    return {"wall": wall, "compute": view["result"]["elapsed_s"], **phases(redis_url, sid, wall)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    with (
        bench_redis(None) as url,
        tempfile.TemporaryDirectory() as logs,
        LocalService(url, workers=args.workers, log_dir=Path(logs)) as service,
        httpx.Client(base_url=service.base_url, timeout=60) as client,
    ):
        for name, (example, change) in CASES.items():
            body = json.loads((EXAMPLES / example).read_text()) | change
            round_trip(client, url, body)  # warm-up: the horses' first fork, caches
            runs = [round_trip(client, url, body) for _ in range(args.rounds)]
            print(f"{name} ({args.workers} workers, median of {args.rounds}):")
            for key in runs[0]:
                values = [r.get(key, float("nan")) for r in runs]
                print(f"  {key:>15}: {statistics.median(values) * 1e3:8.1f} ms"
                      f"   (min {min(values) * 1e3:.1f}, max {max(values) * 1e3:.1f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
