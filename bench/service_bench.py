"""Service benchmark (not a test): farming speed-up, fairness under mixed load, submission
latency under 50 concurrent clients.

It runs the real processes (``motionsynth serve`` with ``REDIS_URL`` and ``motionsynth
worker``) on a redis-server of its own (started on a free port in a temporary directory,
unless ``--redis-url`` names a database it may flush), and prints:

1. the wall time of one 256-start job (``planar_rr`` on the paper's task, or the example of
   ``--chain``), from POST to ``finished``, with 1 and with 2 workers, and the speed-up
   between them (plus the same starts in one process with ``solver.synthesis.multistart.solve`` for
   reference, and in two forked processes of half the starts each, without the service:
   the machine's own ceiling for two cores); the client waits on the synthesis' event
   stream (``--wait poll`` polls its view every 50 ms instead, ``--wait poll,events`` runs
   both); ``--rounds N`` repeats it all and ends with the medians of the rounds' ratios;
2. the mixed load: the six shipped examples submitted at once to two workers; per
   synthesis its wall time from submission to result, its own compute (``elapsed_s``) and
   its fan-in latency (last chunk settled to result written);
3. a status read's CPU in this process with redis-py's pure-Python reply parser and with
   hiredis (``--only reads``);
4. submission latency (``--only latency``): 50 clients, each on its own keep-alive
   connection, each POSTing every 0.5 s (open loop, 100 POST/s in all) while every worker
   computes (``--workers``, 2 by default, busy with a 256-start ``planar_4r`` job submitted
   first), in ``--latency-rounds`` runs (5) of a fresh service each; per run p50, p99, max
   and throughput, then every run's p99. ``--only latency-idle`` gives the older figures:
   no workers (the API's and Redis' own), closed loop then open loop, for one API process
   and for ``MOTIONSYNTH_API_WORKERS=2``. Either way the queue window is full after the
   first POST, as on a busy farm;
5. a submission's own cost (``--only submit``, in this process, no API): the median of
   :func:`worker.fanout.submit` with 100 to 2000 syntheses queued, alternately as it is and
   with the scheduler's pick forced (as every submission sent it before a full queue
   skipped it).

Usage::

    python bench/service_bench.py [--redis-url redis://host:port/db] [--starts 256]
        [--only speedup,mixed,reads,latency,latency-idle,submit] [--clients 50] [--posts 2000] [--chain spatial_cc]
        [--wait events|poll|poll,events] [--rounds 5] [--latency-rounds 5] [--workers 2]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import multiprocessing
import os
import shutil
import statistics
import sys
import tempfile
import time
from collections.abc import Iterator
from datetime import datetime
from pathlib import Path
from typing import Any

import httpx
from redis import Redis

from service.embedded import start_redis_server
from service.processes import LocalService
from solver.synthesis import starts as solver_starts
from solver.synthesis.multistart import prepare, run_start, summarize
from solver.synthesis.schema import parse_synthesis
from worker.storage import SynthesisStore
from worker.warmup import warm_solver

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
FINAL = ("finished", "failed", "canceled")


def await_final(client: httpx.Client, synthesis_id: str, wait: str) -> None:
    """Return once the synthesis is final: by polling its view every 50 ms (``poll``), or
    by its event stream (``events``), as a web page would."""
    if wait == "poll":
        while client.get(f"/v1/syntheses/{synthesis_id}").raise_for_status().json()["status"] not in FINAL:
            time.sleep(0.05)
        return
    url = f"/v1/syntheses/{synthesis_id}/events"
    with client.stream("GET", url, timeout=None) as stream:
        for line in stream.iter_lines():
            if line.startswith("event:") and line.partition(":")[2].strip() in FINAL:
                return
    raise RuntimeError(f"the event stream of {synthesis_id} closed before a final event")


def farm_wall_time(
    redis_url: str, workers: int, body: dict[str, Any], log_dir: Path, wait: str = "events"
) -> dict[str, Any]:
    """Seconds from POST to ``finished`` for one job, with ``workers`` workers.

    The client's own load counts: polling every 50 ms costs the API about a tenth of a
    core on a slow machine, which the workers then lack (see ``--wait``). ``cpu`` gives the
    CPU seconds that the API, Redis, the workers' main processes and their horses spent
    during the job: on two cores, what the others spend the two horses lack.
    """
    flush(redis_url)
    service = LocalService(redis_url, workers=workers, log_dir=log_dir / f"w{workers}-{wait}")
    with service, httpx.Client(base_url=service.base_url, timeout=30) as client:
        pids = {name: process.pid for name, process in service.processes.items()}
        if _REDIS_PID:
            pids["redis"] = _REDIS_PID
        before = {name: process_cpu(pid) for name, pid in pids.items()}
        t0 = time.perf_counter()
        sid = client.post("/v1/syntheses", json=body).raise_for_status().json()["id"]
        await_final(client, sid, wait)
        wall = time.perf_counter() - t0
        view = client.get(f"/v1/syntheses/{sid}").raise_for_status().json()
        time.sleep(0.2)  # the fan-in's horse exits after writing the result: let it be reaped
        spent = {name: tuple(b - a for a, b in zip(before[name], process_cpu(pid)))
                 for name, pid in pids.items()}
    if view["status"] != "finished":
        raise RuntimeError(f"the job ended {view['status']}: {view['error']}")
    return {
        "wall_s": wall,
        "best": view["result"]["best"]["objective"],
        "compute_s": view["result"]["elapsed_s"],
        "chunks": view["chunks"]["total"],
        "workers": view["chunks"]["workers"],
        "busy": busy_seconds(redis_url, sid),
        "phases": phases(redis_url, sid),
        "cpu": {
            "API": spent["api"][0],
            "Redis": spent["redis"][0] if "redis" in spent else float("nan"),
            "worker main processes": sum(v[0] for k, v in spent.items() if k.startswith("worker")),
            "horses": sum(v[1] for k, v in spent.items() if k.startswith("worker")),
        },
    }


_REDIS_PID: int | None = None
"""The redis-server the benchmark started (its CPU is shown), if it started one."""


def process_cpu(pid: int) -> tuple[float, float]:
    """CPU seconds ``(own, reaped children's)`` of a process, from ``/proc`` (nan elsewhere):
    a worker's children are its horses."""
    try:
        with open(f"/proc/{pid}/stat") as stat:
            fields = stat.read().rpartition(")")[2].split()
    except OSError:
        return float("nan"), float("nan")
    tick = os.sysconf("SC_CLK_TCK")
    return (int(fields[11]) + int(fields[12])) / tick, (int(fields[13]) + int(fields[14])) / tick


def phases(redis_url: str, synthesis_id: str) -> dict[str, float]:
    """Seconds from creation to the first chunk's start, in the chunks (first start to the
    last chunk settled), and from there to the result (the fan-in), from the records."""
    with Redis.from_url(redis_url) as redis:
        store = SynthesisStore(redis)
        meta, chunks = store.meta(synthesis_id), store.chunks(synthesis_id)
    at = datetime.fromisoformat
    starts = [at(r.started_at) for r in chunks if r.started_at]
    if not (meta.created_at and meta.settled_at and meta.finished_at and starts):
        return {}
    created, settled, finished = at(meta.created_at), at(meta.settled_at), at(meta.finished_at)
    return {"to first chunk": (min(starts) - created).total_seconds(),
            "chunks": (settled - min(starts)).total_seconds(),
            "fan-in": (finished - settled).total_seconds()}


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


def percentile(values: list[float], q: float) -> float:
    """The q-quantile (0..1) with linear interpolation."""
    ordered = sorted(values)
    position = q * (len(ordered) - 1)
    lower = int(position)
    upper = min(lower + 1, len(ordered) - 1)
    return ordered[lower] + (ordered[upper] - ordered[lower]) * (position - lower)


def flush(redis_url: str) -> None:
    """Empty the benchmark's database."""
    with Redis.from_url(redis_url) as redis:
        redis.flushdb()


def mixed_load(redis_url: str, log_dir: Path) -> list[dict[str, Any]]:
    """The six shipped examples submitted at once to two workers."""
    flush(redis_url)
    bodies = {p.stem: json.loads(p.read_text()) for p in sorted(EXAMPLES.glob("*.json"))}
    rows = []
    with LocalService(redis_url, workers=2, log_dir=log_dir / "mixed") as service, httpx.Client(
        base_url=service.base_url, timeout=30
    ) as client:
        ids = {
            name: client.post("/v1/syntheses", json=body).raise_for_status().json()["id"]
            for name, body in bodies.items()
        }
        pending = dict(ids)
        while pending:
            for name, sid in list(pending.items()):
                if client.get(f"/v1/syntheses/{sid}").json()["status"] in FINAL:
                    del pending[name]
            time.sleep(0.2)
        with Redis.from_url(redis_url) as redis:
            store = SynthesisStore(redis)
            for name, sid in ids.items():
                view = client.get(f"/v1/syntheses/{sid}").json()
                meta = store.meta(sid)
                fanin = (
                    datetime.fromisoformat(meta.finished_at)
                    - datetime.fromisoformat(meta.settled_at)
                ).total_seconds() if meta.finished_at and meta.settled_at else float("nan")
                result = view["result"] or {}
                rows.append(
                    {
                        "name": name,
                        "status": view["status"],
                        "starts": view["progress"]["total"],
                        "wall_s": result.get("wall_s", float("nan")),
                        "elapsed_s": result.get("elapsed_s", float("nan")),
                        "fanin_s": fanin,
                    }
                )
    return rows


async def _post(
    reader: asyncio.StreamReader, writer: asyncio.StreamWriter, request: bytes
) -> float:
    # A bare HTTP/1.1 keep-alive client: the figure is the server's, not an HTTP library's.
    t0 = time.perf_counter()
    writer.write(request)
    head = await reader.readuntil(b"\r\n\r\n")
    status = head.split(b" ", 2)[1]
    length = next(
        int(line.split(b":", 1)[1])
        for line in head.split(b"\r\n")
        if line.lower().startswith(b"content-length:")
    )
    await reader.readexactly(length)
    took = time.perf_counter() - t0
    if status != b"202":
        raise RuntimeError(f"POST answered {status.decode()}")
    return took


async def _clients(
    port: int, body: dict[str, Any], clients: int, posts: int, interval: float | None
) -> tuple[list[float], float]:
    payload = json.dumps(body).encode()
    request = (
        b"POST /v1/syntheses HTTP/1.1\r\nhost: 127.0.0.1\r\ncontent-type: application/json\r\n"
        + f"content-length: {len(payload)}\r\n\r\n".encode()
        + payload
    )
    connections = [await asyncio.open_connection("127.0.0.1", port) for _ in range(clients)]
    for reader, writer in connections:  # warm up each connection (and the server)
        await _post(reader, writer, request)
    latencies: list[float] = []
    per_client = [posts // clients + (1 if k < posts % clients else 0) for k in range(clients)]

    async def client(k: int) -> None:
        reader, writer = connections[k]
        if interval:  # spread the clients' phases over one interval
            await asyncio.sleep(interval * k / clients)
        for _ in range(per_client[k]):
            t0 = time.perf_counter()
            latencies.append(await _post(reader, writer, request))
            if interval:
                await asyncio.sleep(max(0.0, interval - (time.perf_counter() - t0)))

    t0 = time.perf_counter()
    await asyncio.gather(*(client(k) for k in range(clients)))
    wall = time.perf_counter() - t0
    for _, writer in connections:
        writer.close()
    return latencies, wall


BUSY_JOB = ("planar_4r.json", 256)
"""The job that keeps every worker computing while the latency is measured (minutes of
work on two cores: it outlasts the POSTs)."""


def keep_busy(client: httpx.Client, redis_url: str, workers: int, timeout: float = 60.0) -> None:
    """Submit :data:`BUSY_JOB` and return once ``workers`` of its chunks run at once."""
    example, starts = BUSY_JOB
    body = dict(json.loads((EXAMPLES / example).read_text()), starts=starts)
    sid = client.post("/v1/syntheses", json=body).raise_for_status().json()["id"]
    deadline = time.monotonic() + timeout
    with Redis.from_url(redis_url) as redis:
        store = SynthesisStore(redis)
        while sum(r.state == "running" for r in store.chunks(sid)) < workers:
            if time.monotonic() > deadline:
                raise RuntimeError(f"{workers} chunks of the busy job did not start in {timeout:g} s")
            time.sleep(0.05)


def submission_latency(
    redis_url: str,
    body: dict[str, Any],
    log_dir: Path,
    api_workers: int,
    clients: int,
    posts: int,
    interval: float | None,
    workers: int = 0,
    name: str = "",
) -> tuple[list[float], float]:
    """Latencies (s) of ``posts`` POSTs from ``clients`` connections, and their wall time;
    with ``workers``, all of them computing (:func:`keep_busy`) meanwhile."""
    flush(redis_url)
    settings = {"api_workers": api_workers}
    folder = log_dir / (name or f"api{api_workers}")
    with LocalService(redis_url, workers=workers, log_dir=folder, settings=settings) as service:
        if workers:
            with httpx.Client(base_url=service.base_url, timeout=30) as client:
                keep_busy(client, redis_url, workers)
        result = asyncio.run(_clients(service.port, body, clients, posts, interval))
    flush(redis_url)
    return result


def print_latency(latencies: list[float], wall: float, heading: str) -> float:
    """Print one run's p50, p99, max and throughput under ``heading``; return its p99 (s)."""
    p50, p99 = (percentile(latencies, q) * 1e3 for q in (0.50, 0.99))
    print(heading)
    print(
        f"  p50 {p50:7.1f} ms   p99 {p99:7.1f} ms   max {max(latencies) * 1e3:7.1f} ms"
        f"   throughput {len(latencies) / wall:6.0f} POST/s"
        f"   (load average {os.getloadavg()[0]:.2f})"
    )
    return p99 / 1e3


@contextlib.contextmanager
def bench_redis(url: str | None) -> Iterator[str]:
    """The given database, or a redis-server of the benchmark's own."""
    if url:
        yield url
        return
    executable = shutil.which("redis-server")
    if executable is None:
        raise SystemExit("no redis-server on PATH; pass --redis-url of a database to flush")
    global _REDIS_PID
    store = start_redis_server(executable)
    _REDIS_PID = store.process.pid
    try:
        yield store.url
    finally:
        _REDIS_PID = None
        store.stop()


def status_reads(redis_url: str, body: dict[str, Any], reads: int = 500) -> dict[str, float]:
    """Milliseconds of this process' time per status read (the snapshot that ``GET
    /v1/syntheses/{id}`` and every progress event take: one transaction and its parse), with
    redis-py's pure-Python reply parser and with hiredis', on one synthesis of the job with
    8 starts recorded."""
    from redis._parsers import _HiredisParser, _RESP3Parser

    from worker import fanout
    from worker.storage import read_sync

    flush(redis_url)
    request = parse_synthesis(body)
    with Redis.from_url(redis_url) as redis:
        meta = fanout.submit(redis, request.model_dump(mode="json"), request, fanout.FarmOptions())
        task = prepare(request)
        for index in range(8):
            SynthesisStore(redis).record_start(meta.id, run_start(task, index), meta.ttl)
    commands = SynthesisStore.snapshot_commands(meta.id)
    times = {}
    for name, parser_class in (("pure Python", _RESP3Parser), ("hiredis", _HiredisParser)):
        with Redis.from_url(redis_url, parser_class=parser_class) as redis:
            SynthesisStore.parse_snapshot(meta.id, read_sync(redis, commands))
            t0 = time.process_time()
            for _ in range(reads):
                SynthesisStore.parse_snapshot(meta.id, read_sync(redis, commands))
            times[name] = (time.process_time() - t0) / reads * 1e3
    return times


def submission_cost(redis_url: str, body: dict[str, Any], sizes: tuple[int, ...] = (100, 500, 1000, 2000)
                    ) -> list[tuple[int, float, float]]:
    """``(queued, with the pick forced, as it is)``: median seconds of a submission with that
    many syntheses queued behind a full chunk queue (no worker takes them)."""
    from worker import fanout

    flush(redis_url)
    request = parse_synthesis(body)
    dumped, options = request.model_dump(mode="json"), fanout.FarmOptions()
    rows = []
    with Redis.from_url(redis_url) as redis:
        real_llen = redis.llen
        queued = 0
        for size in sizes:
            while queued < size:
                fanout.submit(redis, dumped, request, options)
                queued += 1
            times: dict[bool, list[float]] = {True: [], False: []}
            for k in range(100):
                forced = k % 2 == 0
                # An empty queue to the first read: the pick is sent, as it always was.
                redis.llen = (lambda key: 0) if forced else real_llen  # type: ignore[method-assign]
                t0 = time.perf_counter()
                fanout.submit(redis, dumped, request, options)
                times[forced].append(time.perf_counter() - t0)
                queued += 1
            redis.llen = real_llen  # type: ignore[method-assign]
            rows.append((size, statistics.median(times[True]), statistics.median(times[False])))
    flush(redis_url)
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--redis-url", default=None, help="a Redis database this benchmark may flush "
        "(default: a redis-server of its own)"
    )
    parser.add_argument("--starts", type=int, default=256)
    parser.add_argument("--chain", default="planar_rr",
                        help="the shipped example of the speed-up job (examples/<chain>.json)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--only", default="speedup,mixed,reads,latency")
    parser.add_argument("--wait", default="events", choices=["events", "poll", "poll,events", "events,poll"],
                        help="how the speed-up's client waits for the result")
    parser.add_argument("--rounds", type=int, default=1,
                        help="rounds of the speed-up's runs (the summary gives their medians)")
    parser.add_argument("--clients", type=int, default=50)
    parser.add_argument("--posts", type=int, default=2000)
    parser.add_argument("--latency-rounds", type=int, default=5,
                        help="runs of the submission latency while the workers compute")
    parser.add_argument("--workers", type=int, default=2,
                        help="workers computing during the submission latency")
    args = parser.parse_args(argv)
    parts = set(args.only.split(","))

    example = EXAMPLES / f"{args.chain}.json"
    if not example.is_file():
        parser.error(f"--chain: no example {example.name} in {EXAMPLES}")
    body = dict(json.loads(example.read_text()), starts=args.starts, seed=args.seed)
    log_dir = Path(tempfile.mkdtemp(prefix="motionsynth-bench-"))
    print(f"process logs in {log_dir}")
    # Other work on the machine skews every figure; say how busy it was.
    print(f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start")
    with bench_redis(args.redis_url) as redis_url:
        if "speedup" in parts:
            speedup(redis_url, body, log_dir, args)
        if "mixed" in parts:
            print("mixed load: the six examples submitted at once, 2 workers")
            for row in mixed_load(redis_url, log_dir):
                print(
                    f"  {row['name']:13s} {row['status']:8s} {row['starts']:4d} starts"
                    f"   wall {row['wall_s']:7.2f} s   own compute {row['elapsed_s']:7.2f} s"
                    f"   fan-in {row['fanin_s']:5.2f} s"
                )
            print(f"  load average {os.getloadavg()[0]:.2f} at the end")
        if "reads" in parts:
            times = status_reads(redis_url, body)
            print(f"status read of a {args.starts}-start {args.chain} synthesis, CPU per read:")
            for name, ms in times.items():
                print(f"  {name:12s} reply parser: {ms:6.3f} ms")
        latency_body = dict(body, starts=32)
        if "submit" in parts:
            print("a submission's cost behind a full chunk queue (fanout.submit, median of 50):")
            for size, forced, now_ in submission_cost(redis_url, latency_body):
                print(f"  {size:5d} queued: {forced * 1e3:6.2f} ms with the pick,"
                      f" {now_ * 1e3:6.2f} ms without ({forced / now_:.1f}x)")
        if "latency" in parts:
            p99s = []
            for round_ in range(1, args.latency_rounds + 1):
                latencies, wall = submission_latency(
                    redis_url, latency_body, log_dir, 1, args.clients, args.posts, 0.5,
                    workers=args.workers, name=f"busy{round_}",
                )  # fmt: skip
                p99s.append(print_latency(
                    latencies, wall,
                    f"submission latency, run {round_} of {args.latency_rounds}: "
                    f"{len(latencies)} POSTs, {args.clients} clients every 0.5 s each, "
                    f"{args.workers} workers computing, 1 API process:",
                ))  # fmt: skip
            print(f"  p99 of each run: {', '.join(f'{p * 1e3:.1f}' for p in p99s)} ms"
                  f"   (worst {max(p99s) * 1e3:.1f} ms)")
        if "latency-idle" in parts:
            for api_workers in (1, 2):
                for interval in (None, 0.5):
                    latencies, wall = submission_latency(
                        redis_url, latency_body, log_dir, api_workers, args.clients,
                        args.posts, interval,
                    )  # fmt: skip
                    mode = "back to back" if interval is None else f"every {interval:g} s each"
                    print_latency(
                        latencies, wall,
                        f"submission latency, {len(latencies)} POSTs, {args.clients} clients "
                        f"{mode}, {api_workers} API process(es), no workers:",
                    )
    return 0


def one_process(body: dict[str, Any]) -> tuple[float, float, dict[str, Any]]:
    """``(wall, cpu, result)`` of the job solved in this process, from cold caches of exact
    seeds and dyad pools, as each run of the service computes them (a planar_4r's cost
    60-90 ms, a per cent of the job, which a second solve here would skip).

    It is ``solve``, step by step: the result's ``compute_s`` is the sum of the starts' own
    ``elapsed_s``, as the service's result adds them up."""
    solver_starts._SEEDS.clear()
    solver_starts._POOLS.clear()
    t0, cpu0 = time.perf_counter(), time.process_time()
    task = prepare(parse_synthesis(body))
    results = [run_start(task, i) for i in range(task.total_starts)]
    merging = time.perf_counter()
    result = summarize(task, results, time.perf_counter() - t0)
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    return wall, cpu, result | {"compute_s": sum(r["elapsed_s"] for r in results),
                                "merge_s": time.perf_counter() - merging}


def _run_half(request: Any, half: int) -> None:
    task = prepare(request)
    for index in range(half, task.total_starts, 2):
        run_start(task, index)


def two_processes(body: dict[str, Any]) -> float:
    """Seconds for the job's starts in two forked processes, the even and the odd ones,
    without the service: what two cores of this machine give the job at best.

    On a virtual machine two busy cores are often slower than one: this ceiling, not 2,
    is what the service's speed-up is to be read against.
    """
    context = multiprocessing.get_context("fork")
    request = parse_synthesis(body)
    solver_starts._SEEDS.clear()  # each process computes them, as in one_process
    solver_starts._POOLS.clear()
    t0 = time.perf_counter()
    processes = [context.Process(target=_run_half, args=(request, half)) for half in (0, 1)]
    for process in processes:
        process.start()
    for process in processes:
        process.join()
    return time.perf_counter() - t0


def speedup(redis_url: str, body: dict[str, Any], log_dir: Path, args: argparse.Namespace) -> None:
    """Part 1: one job with 1 and 2 workers, in one process, and in two without the service.

    The machine's speed drifts by 10% and more within a minute on a shared virtual machine,
    so each of ``--rounds`` rounds measures everything once, back to back, and the summary
    gives the medians of the rounds' ratios (each a ratio of neighbouring runs). The one
    worker is also read against the mean of the one-process runs just before and just
    after it (``bracketed``), which cancels a drift that is steady over the three runs: the
    one before it alone ran 7.6 s in one round and 7.1 s in the next, either side of a
    1-worker run of 6.8 s. ``at equal compute`` reads the service's time outside its
    starts (its wall time less the sum of its starts' ``elapsed_s``) against the one
    process's (less the same sum there: its set-up and ``summarize``), both over the one
    process's compute: what the service adds, free of the compute's drift, which the other
    two ratios carry whole. The two-process ceiling runs the starts alone; the merge of
    their results (``summarize``, 0.1 s of a 256-start planar_4r) runs after both on one
    core whatever the service does, and the ceiling ``with the merge`` adds the one
    process's.
    """
    print(f"{args.chain}, examples/{args.chain}.json, {args.starts} starts, seed {args.seed}")
    waits = args.wait.split(",")
    # As a worker does before its first job: the first solve here would otherwise load the
    # kernels inside the one-process time that the workers are measured against.
    warm_solver(quiet=True)
    bests: set[float] = set()
    ceilings: list[float] = []
    merged: list[float] = []  # the ceiling with the merge, which no second core shortens
    ratios: dict[str, list[float]] = {wait: [] for wait in waits}
    overheads: dict[str, list[float]] = {wait: [] for wait in waits}
    bracketed: dict[str, list[float]] = {wait: [] for wait in waits}
    equal: dict[str, list[float]] = {wait: [] for wait in waits}
    for round_ in range(1, args.rounds + 1):
        print(f" round {round_} of {args.rounds}")
        in_process, in_process_cpu, local = one_process(body)
        bests.add(local["best"]["objective"])
        print(f"  in one process (solve):   {in_process:7.2f} s   best {local['best']['objective']:.6e}")
        in_two = two_processes(body)
        ceilings.append(in_process / in_two)
        merged.append(in_process / (in_two + local["merge_s"]))
        print(f"  in two processes, no service: {in_two:5.2f} s   (this machine's ceiling: {ceilings[-1]:.2f} x;"
              f" {merged[-1]:.2f} x with the one process's merge, {local['merge_s']:.3f} s, after them)")
        for wait in waits:
            print(f"  the client waits by {'its event stream' if wait == 'events' else 'polling every 50 ms'}:")
            runs = {}
            for workers in (1, 2):
                runs[workers] = r = farm_wall_time(redis_url, workers, body, log_dir, wait)
                bests.add(r["best"])
                print(
                    f"  service, {workers} worker(s):      {r['wall_s']:7.2f} s   best {r['best']:.6e}"
                    f"   {r['chunks']} chunks {r['workers']}"
                )
                if r["phases"]:
                    print("    " + ", ".join(f"{k} {v:.2f} s" for k, v in r["phases"].items()))
                for name, (wall, cpu) in sorted(r["busy"].items()):
                    share = cpu / wall if wall else 0.0
                    print(f"    {name}: {wall:6.2f} s in chunks, {cpu:6.2f} s CPU ({share:.0%} of a core)")
                print("    CPU: " + ", ".join(f"{k} {v:.2f} s" for k, v in r["cpu"].items()))
                if workers == 1:
                    after = one_process(body)[0]
                    bracketed[wait].append(r["wall_s"] / ((in_process + after) / 2))
                    print(f"  in one process again:      {after:7.2f} s   (1 worker / the mean of"
                          f" the one-process runs: {bracketed[wait][-1]:.2f} x)")
                    # What each spends outside its starts is little and steady where the
                    # starts' compute drifts with the machine: at the one process's compute,
                    # the service's time is its compute plus its own outside part.
                    mine = in_process - local["compute_s"]
                    theirs = r["wall_s"] - r["compute_s"]
                    compute = local["compute_s"]
                    equal[wait].append((compute + theirs) / (compute + mine))
                    print(f"  outside the starts:        one process {mine:.3f} s, 1 worker {theirs:.3f} s"
                          f" (its starts {r['compute_s']:.2f} s against {compute:.2f} s):"
                          f" {equal[wait][-1]:.3f} x at equal compute")
            ratios[wait].append(runs[1]["wall_s"] / runs[2]["wall_s"])
            overheads[wait].append(runs[1]["wall_s"] / in_process)
            # CPU seconds do not depend on what else the machine runs, as wall times do.
            spent = sum(v for k, v in runs[1]["cpu"].items() if k != "Redis")
            print(f"  1 worker / one process:   {overheads[wait][-1]:7.2f} x wall,"
                  f" {spent / in_process_cpu:.2f} x CPU (API, worker and horses:"
                  f" {spent:.2f} s against {in_process_cpu:.2f} s)")
            print(f"  speed-up 1 -> 2 workers:  {ratios[wait][-1]:7.2f} x   "
                  f"({ratios[wait][-1] / ceilings[-1]:.0%} of the ceiling,"
                  f" {ratios[wait][-1] / merged[-1]:.0%} of it with the merge)")
    print(f" over {args.rounds} round(s), medians:")
    print(f"  the machine's ceiling (two processes, no service): {statistics.median(ceilings):.2f} x"
          f"   (rounds: {', '.join(f'{x:.2f}' for x in ceilings)})")
    for wait, values in ratios.items():
        shares = [r / ceiling for r, ceiling in zip(values, ceilings)]
        with_merge = [r / ceiling for r, ceiling in zip(values, merged)]
        print(f"  speed-up 1 -> 2 workers, {wait:6s}: {statistics.median(values):.2f} x"
              f"   (rounds: {', '.join(f'{x:.2f}' for x in values)};"
              f" {statistics.median(shares):.0%} of the ceiling,"
              f" {statistics.median(with_merge):.0%} of it with the merge)")
        print(f"  1 worker / one process, {wait:6s}: {statistics.median(overheads[wait]):.2f} x"
              f"   (rounds: {', '.join(f'{x:.2f}' for x in overheads[wait])})")
        print(f"  1 worker / one process, {wait:6s}, bracketed: {statistics.median(bracketed[wait]):.2f} x"
              f"   (rounds: {', '.join(f'{x:.2f}' for x in bracketed[wait])})")
        print(f"  1 worker / one process, {wait:6s}, at equal compute: {statistics.median(equal[wait]):.3f} x"
              f"   (rounds: {', '.join(f'{x:.3f}' for x in equal[wait])})")
    print(f"  same best objective in all runs: {len(bests) == 1}")


if __name__ == "__main__":
    sys.exit(main())
