"""Redis' footprint per synthesis: what one finished synthesis keeps for its TTL.

Runs the real stack (``motionsynth serve`` and two workers) on a private redis-server,
submits ``--starts`` starts of an example request, waits for the result, and prints the
used memory it added and ``MEMORY USAGE`` per key group (the synthesis' own keys, rq's job
hashes and result streams). The figure in docs/benchmarks.md comes from::

    python bench/store_bench.py --chain planar_rr --starts 1024

and the bytes per start and location (a start's record holds its nearest point of each location) from
``--locations 100`` (the example's planar path resampled to 100 locations).
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import httpx
from redis import Redis

from service.embedded import start_redis_server
from service.processes import LocalService

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _group(key: str, synthesis_id: str) -> str:
    if synthesis_id not in key:
        return "other"
    if key.startswith("rq:results:"):
        return "rq results"
    if key.startswith("rq:"):
        return "rq jobs"
    return key.rsplit(":", 1)[-1] if key.count(":") > 2 else "meta"


def footprint(redis: Redis, synthesis_id: str) -> dict[str, int]:
    """``MEMORY USAGE`` summed per key group of one synthesis."""
    sizes: dict[str, int] = defaultdict(int)
    for raw in redis.scan_iter(count=1000):
        key = raw.decode()
        group = _group(key, synthesis_id)
        if group != "other":
            sizes[group] += int(redis.memory_usage(key, samples=0) or 0)
    return dict(sizes)


def resampled(locations: list[dict[str, float]], n: int) -> list[dict[str, float]]:
    """``n`` locations on the polyline through the planar ``locations`` (x, y, theta_deg)."""
    out = []
    for k in range(n):
        t = k * (len(locations) - 1) / (n - 1)
        i = min(int(t), len(locations) - 2)
        a, b, w = locations[i], locations[i + 1], t - i
        out.append({key: (1 - w) * a[key] + w * b[key] for key in ("x", "y", "theta_deg")})
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--chain", default="planar_rr")
    parser.add_argument("--starts", type=int, default=1024)
    parser.add_argument("--locations", type=int, default=None,
                        help="resample the planar example to this many locations")
    args = parser.parse_args()
    body = json.loads((EXAMPLES / f"{args.chain}.json").read_text())
    body.update(starts=args.starts, seed=1)
    if args.locations:
        body["locations"] = resampled(body["locations"], args.locations)
    executable = shutil.which("redis-server")
    if executable is None:
        raise SystemExit("needs redis-server on PATH")
    store = start_redis_server(executable)
    logs = Path(tempfile.mkdtemp(prefix="motionsynth-store-bench-"))
    try:
        with (
            Redis.from_url(store.url) as redis,
            LocalService(store.url, workers=2, log_dir=logs) as service,
            httpx.Client(base_url=service.base_url, timeout=60) as client,
        ):
            before = int(redis.info("memory")["used_memory"])
            sid = client.post("/v1/syntheses", json=body).raise_for_status().json()["id"]
            while client.get(f"/v1/syntheses/{sid}").json()["status"] not in (
                "finished", "failed", "canceled"
            ):
                time.sleep(0.2)
            time.sleep(1.0)  # the last rq bookkeeping
            after = int(redis.info("memory")["used_memory"])
            sizes = footprint(redis, sid)
    finally:
        store.stop()
        shutil.rmtree(logs, ignore_errors=True)
    n_locations = len(body["locations"])
    print(f"{args.chain}, {args.starts} starts, {n_locations} locations: used_memory grew by "
          f"{(after - before) / 1e6:.2f} MB, {(after - before) / (args.starts * n_locations):.0f} "
          "bytes per start and location")
    for group, size in sorted(sizes.items(), key=lambda kv: -kv[1]):
        print(f"  {group:<12} {size / 1e6:8.3f} MB")
    print(f"  {'all keys':<12} {sum(sizes.values()) / 1e6:8.3f} MB")


if __name__ == "__main__":
    main()
