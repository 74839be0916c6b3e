"""Round-trip benchmark (not a test): how long a small synthesis takes through the service,
and where that time goes.

It runs the real processes (``motionsynth serve`` with ``REDIS_URL`` and two ``motionsynth
worker``) on a redis-server of its own, and for each case (a 1-start ``planar_rr`` on the
paper's task; the paper's ``planar_4r`` request as shipped, 32 starts) prints, over
``--rounds`` runs after one warm-up, the median of: the wall time from POST to the final
event on the client's event stream; the synthesis' own compute (``elapsed_s``); and where
the wall time went (:func:`phases`).

``--against PATH`` runs a second service beside the first, on its own redis-server, from
the checkout at PATH (its ``PYTHONPATH``), and alternates the two within each round (each
round opened by the next one), so that the before and the after meet the same load;
phases that PATH's records lack print nan.
``--simple`` runs a service whose workers are rq's ``SimpleWorker`` (``bench/simple_worker.py``:
every job in the worker's process) beside this checkout's, the same way.

Usage::

    python bench/roundtrip_bench.py [--rounds 5] [--workers 2] [--against /work/main] [--simple]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from datetime import datetime
from pathlib import Path
from typing import Any

import httpx
from redis import Redis
from rq import Worker
from service_bench import EXAMPLES, await_final, bench_redis

from service.processes import LocalService, service_env, spawn, stop, wait_until
from worker.storage import SynthesisStore

CASES = {
    "planar_rr, 1 start": ("planar_rr.json", {"starts": 1}),
    "planar_4r, as shipped": ("planar_4r.json", {}),
}


def phases(redis_url: str, synthesis_id: str, wall: float) -> dict[str, float]:
    """Where a round trip's wall time went, from the stored records (seconds).

    From the synthesis' creation (stamped as the API builds its transaction), the first
    chunk's pickup (the transaction, the enqueue and the waiting worker's wake-up), fork
    (rq's bookkeeping and the fork of a horse, or the start of a small chunk's thread, to
    the job function) and claim (its record marked
    running); over all chunks, the slowest one's task set-up, the starts' compute and
    their writes (sums over the chunks), and the chunks' span as a whole; the last chunk's end to the result (the
    merge, with a fan-in job's pickup and fork where there is one); and the rest (the POST
    before creation, the final event's way to the client).
    """
    with Redis.from_url(redis_url) as redis:
        store = SynthesisStore(redis)
        meta, chunks = store.meta(synthesis_id), store.chunks(synthesis_id)
    at = datetime.fromisoformat
    created, finished = at(meta.created_at or ""), at(meta.finished_at or "")
    ran = [r for r in chunks if r.started_at and r.finished_at]
    opener = min(ran, key=lambda r: at(r.started_at or ""))
    first = at(opener.started_at or "")
    last = max(at(r.finished_at or "") for r in ran)
    return {"pickup": opener.phases.get("pickup", float("nan")),
            "fork": opener.phases.get("fork", float("nan")),
            "claim": opener.phases.get("claim", float("nan")),
            "setup": max(r.phases.get("setup", float("nan")) for r in ran),
            "starts": sum(r.phases.get("starts", float("nan")) for r in ran),
            "records": sum(r.phases.get("records", float("nan")) for r in ran),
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


@contextlib.contextmanager
def simple_workers(url: str, count: int, log_dir: Path) -> Iterator[None]:
    """``count`` workers of ``bench/simple_worker.py`` on ``url``, registered, then stopped."""
    names = [f"simple-{k + 1}" for k in range(count)]
    log_dir.mkdir(parents=True, exist_ok=True)
    with contextlib.ExitStack() as stack:
        processes = []
        for name in names:
            log = stack.enter_context(open(log_dir / f"{name}.log", "ab"))
            argv = [sys.executable, str(Path(__file__).with_name("simple_worker.py")), "--name", name]
            processes.append(spawn(argv, stdout=log, stderr=subprocess.STDOUT, env=service_env(url)))
        try:
            with Redis.from_url(url) as redis:
                wait_until(lambda: {w.name for w in Worker.all(connection=redis)} >= set(names),
                           120, f"workers {names} to register", interval=0.1)
            yield
        finally:
            for name, process in zip(names, processes):
                stop(process, name, timeout=2.0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--against", type=Path, default=None,
                        help="a checkout to run beside this one, round by round")
    parser.add_argument("--simple", action="store_true",
                        help="run rq SimpleWorkers (no fork) beside this checkout's workers")
    args = parser.parse_args(argv)
    trees: dict[str, Path | None] = {"this checkout": None}
    if args.against:
        trees[f"{args.against}"] = args.against
    if args.simple:
        trees["SimpleWorker"] = None
    with contextlib.ExitStack() as stack:
        logs = Path(stack.enter_context(tempfile.TemporaryDirectory()))
        services = {}
        for label, tree in trees.items():
            url = stack.enter_context(bench_redis(None))
            env = {"PYTHONPATH": str(tree.resolve())} if tree else {}
            simple = label == "SimpleWorker"
            service = stack.enter_context(LocalService(
                url, workers=0 if simple else args.workers, log_dir=logs / str(len(services)),
                role_env={"api": env, "worker": env},
            ))  # fmt: skip
            if simple:
                stack.enter_context(simple_workers(url, args.workers, logs / str(len(services))))
            client = stack.enter_context(httpx.Client(base_url=service.base_url, timeout=60))
            services[label] = (client, url)
        for name, (example, change) in CASES.items():
            body = json.loads((EXAMPLES / example).read_text()) | change
            runs: dict[str, list[dict[str, float]]] = {label: [] for label in services}
            for client, url in services.values():
                round_trip(client, url, body)  # warm-up: the horses' first fork, caches
            for round_ in range(args.rounds):
                # A new seed each round, as each edit of a live session is a new task: a
                # worker's caches of seeds and pools (a SimpleWorker keeps them) do not help.
                seeded = body | {"seed": body.get("seed", 0) + 1 + round_}
                # Each round starts with the next service: the first of a round was measured
                # slower (a warm page cache, an idle core?), whichever tree it ran.
                order = list(services.items())
                for label, (client, url) in order[round_ % len(order):] + order[:round_ % len(order)]:
                    runs[label].append(round_trip(client, url, seeded))
            for label, trips in runs.items():
                print(f"{name}, {label} ({args.workers} workers, median of {args.rounds}):")
                for key in trips[0]:
                    values = [r.get(key, float("nan")) for r in trips]
                    print(f"  {key:>15}: {statistics.median(values) * 1e3:8.1f} ms"
                          f"   (min {min(values) * 1e3:.1f}, max {max(values) * 1e3:.1f})")
            base = statistics.median(r["wall"] for r in runs["this checkout"])
            for label, trips in list(runs.items())[1:]:
                other = statistics.median(r["wall"] for r in trips)
                print(f"  wall, this checkout / {label}: {base / other:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
