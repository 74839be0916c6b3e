"""Load benchmark (not a test): 500 syntheses from 50 concurrent clients over 5 API keys.

It starts everything on loopback: a redis-server of its own (AOF, as docker-compose.yml
runs it, in a temporary directory), ``motionsynth serve`` with five API keys, and two
``motionsynth worker`` processes. Each client thread submits its share of small syntheses
(the paper's planar RR task, 2 starts, 20 iterations), retrying a 503 or 429 after a pause,
then every synthesis is polled until it ends. It prints:

- accepted, completed, failed and lost (accepted but never final, or gone);
- submission latency p50 and p99 (the last, successful attempt of each POST);
- completions per second, from the first POST to the last completion;
- fairness: after the first n completions a key's fair turn is n/5; the largest lead any key
  had over it, in completions and as a share of all completions.

``--fault worker`` SIGKILLs a worker (and its horse) once half the syntheses completed and
starts it again; ``--fault redis`` SIGKILLs Redis then and starts it again from its AOF.

Usage::

    python bench/load_bench.py [--fault none|worker|redis] [--syntheses 500] [--clients 50]
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import tempfile
import threading
import time
from collections import Counter
from datetime import datetime
from pathlib import Path
from typing import Any

import httpx
from redis import Redis

from service.processes import DurableRedis, LocalService, stop

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "planar_rr.json"
KEYS = [f"load-bench-key-{k}" for k in range(5)]
FINAL = {"finished", "failed", "canceled"}
ATTEMPTS = 200
"""Most POST attempts per synthesis (each 503/429/connection error waits 0.25-1 s)."""
WAIT_LIMIT = 900.0
"""Seconds to wait for every accepted synthesis to end before counting the rest as lost."""


def submit(
    base_url: str, key: str, body: dict[str, Any], n: int, out: list[dict[str, Any]]
) -> None:
    with httpx.Client(base_url=base_url, timeout=30, headers={"X-API-Key": key}) as client:
        for _ in range(n):
            record: dict[str, Any] = {"key": key, "id": None, "latency": None, "retries": 0}
            for _attempt in range(ATTEMPTS):
                t0 = time.perf_counter()
                try:
                    response = client.post("/v1/syntheses", json=body)
                except httpx.TransportError:
                    record["retries"] += 1
                    time.sleep(0.5)
                    continue
                if response.status_code == 202:
                    record["id"] = response.json()["id"]
                    record["latency"] = time.perf_counter() - t0
                    break
                record["retries"] += 1
                time.sleep(min(1.0, float(response.headers.get("retry-after", "1")) / 4))
            out.append(record)


def poll(base_url: str, records: list[dict[str, Any]], deadline: float) -> dict[str, dict[str, Any]]:
    views: dict[str, dict[str, Any]] = {}
    pending = [r for r in records if r["id"]]
    clients = {k: httpx.Client(base_url=base_url, timeout=30, headers={"X-API-Key": k}) for k in KEYS}
    try:
        while pending and time.monotonic() < deadline:
            still = []
            for record in pending:
                try:
                    response = clients[record["key"]].get(f"/v1/syntheses/{record['id']}")
                except httpx.TransportError:
                    still.append(record)
                    continue
                if response.status_code == 200 and response.json()["status"] in FINAL:
                    views[record["id"]] = response.json()
                elif response.status_code == 404:
                    views[record["id"]] = {"status": "gone"}
                else:
                    still.append(record)
            pending = still
            if pending:
                time.sleep(0.5)
    finally:
        for client in clients.values():
            client.close()
    return views


def fairness(records: list[dict[str, Any]], views: dict[str, dict[str, Any]]) -> tuple[int, int]:
    """Largest lead of a key over its fair turn (n/5 after n completions), and when."""
    key_of = {r["id"]: r["key"] for r in records if r["id"]}
    done = sorted(
        (datetime.fromisoformat(v["finished_at"]), key_of[sid])
        for sid, v in views.items()
        if v.get("status") == "finished"
    )
    counts: Counter[str] = Counter()
    lead, at = 0.0, 0
    for n, (_, key) in enumerate(done, 1):
        counts[key] += 1
        ahead = max(counts.values()) - n / len(KEYS)
        if ahead > lead:
            lead, at = ahead, n
    return round(lead), at


def run(args: argparse.Namespace) -> None:
    body = dict(json.loads(EXAMPLE.read_text()), starts=2, options={"max_iterations": 20})
    workdir = tempfile.mkdtemp(prefix="load-bench-")
    try:
        redis = DurableRedis(workdir, maxmemory="512mb")
    except FileNotFoundError as exc:
        sys.exit(f"load_bench: {exc}")
    redis.start()
    settings = {"api_keys": ",".join(KEYS), "max_active_per_key": 100, "chunk_size": 8}
    service = LocalService(redis.url, workers=2, log_dir=Path(workdir), settings=settings)
    records: list[dict[str, Any]] = []
    try:
        with service:
            per_client = args.syntheses // args.clients
            t0 = time.monotonic()
            threads = [
                threading.Thread(
                    target=submit,
                    args=(service.base_url, KEYS[k % len(KEYS)], body, per_client, records),
                )
                for k in range(args.clients)
            ]
            for thread in threads:
                thread.start()
            fault_done = args.fault == "none"
            while not fault_done:
                time.sleep(0.5)
                try:
                    with Redis.from_url(redis.url) as conn:
                        finished = sum(
                            1 for k in conn.scan_iter("motionsynth:syn:*", count=1000)
                            if k.count(b":") == 2 and conn.hget(k, "status") == b"finished"
                        )
                except Exception:
                    continue
                if finished >= args.syntheses // 2:
                    if args.fault == "worker":
                        service.kill("worker-1")
                        service.restart("worker-1")
                    else:
                        redis.kill()
                        time.sleep(1.0)
                        redis.start()
                    print(f"fault: {args.fault} killed and restarted after {finished} "
                          f"completions, {time.monotonic() - t0:.1f} s in", flush=True)
                    fault_done = True
            for thread in threads:
                thread.join()
            views = poll(service.base_url, records, time.monotonic() + WAIT_LIMIT)
            statuses = Counter(v["status"] for v in views.values())
            last = max(
                (datetime.fromisoformat(v["finished_at"]) for v in views.values()
                 if v.get("finished_at")),
                default=None,
            )
            first = min(
                (datetime.fromisoformat(v["created_at"]) for v in views.values()
                 if v.get("created_at")),
                default=None,
            )
    finally:
        if redis.process is not None:
            stop(redis.process, "redis-server")
        shutil.rmtree(workdir, ignore_errors=True)
    accepted = [r for r in records if r["id"]]
    latencies = sorted(r["latency"] for r in accepted)
    lost = len(accepted) - sum(statuses[s] for s in FINAL)
    span = (last - first).total_seconds() if last and first else float("nan")
    lead, at = fairness(records, views)
    print(f"fault: {args.fault}; {args.syntheses} syntheses from {args.clients} clients over "
          f"{len(KEYS)} keys, 2 workers")
    print(f"accepted {len(accepted)}  completed {statuses['finished']}  failed "
          f"{statuses['failed']}  lost {lost}  (not accepted after {ATTEMPTS} attempts: "
          f"{len(records) - len(accepted)}; POST retries after 503/429/refused: "
          f"{sum(r['retries'] for r in records)})")
    if latencies:
        p99 = latencies[min(len(latencies) - 1, int(0.99 * len(latencies)))]
        print(f"submission latency p50 {statistics.median(latencies) * 1000:.1f} ms  "
              f"p99 {p99 * 1000:.1f} ms")
    print(f"completions per second {statuses['finished'] / span:.2f}  "
          f"({statuses['finished']} in {span:.1f} s, first POST to last completion)")
    print(f"fairness: largest lead of one key over its fair turn {lead} completions "
          f"(after the first {at}), {100 * lead / max(1, len(accepted)):.1f}% of all")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--fault", choices=["none", "worker", "redis"], default="none")
    parser.add_argument("--syntheses", type=int, default=500)
    parser.add_argument("--clients", type=int, default=50)
    run(parser.parse_args())


if __name__ == "__main__":
    main()
