"""A running chunk's records (not a test): what writing its starts costs the chunk's thread.

In one process, on a redis-server of its own, it computes ``--starts`` starts of an example
(``--chain``, the paper's planar_4r by default), as a chunk does, and after each start
times, on the records the start just made (caches as cold as a chunk's):

1. their encoding: ``json.dumps`` against :func:`worker.storage.dumps` (orjson), each
   start alternately first;
2. :class:`worker.recorder.Recorder` sending each record as it comes (``batch_seconds=0``)
   against the chunk's default (:data:`worker.constants.RECORD_BATCH_SECONDS`): the starts
   go in blocks of 8, each block recorded by one of the two in turn, and the time spent in
   ``record`` and ``close`` is summed per variant;
3. the fan-in's reads of every record (``json.loads`` against :func:`worker.storage.loads`)
   and its encoding of the result.

Usage::

    python bench/records_bench.py [--chain planar_rr] [--starts 256]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import common  # noqa: F401  (one BLAS thread, before numpy loads)
from redis import Redis

from service.embedded import start_redis_server
from solver.synthesis.multistart import prepare, run_start, summarize
from solver.synthesis.schema import parse_synthesis
from worker import constants as c
from worker import storage
from worker.recorder import Recorder
from worker.storage import SynthesisStore
from worker.warmup import warm_solver

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
BLOCK = 8


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--chain", default="planar_4r")
    parser.add_argument("--starts", type=int, default=256)
    args = parser.parse_args(argv)
    warm_solver(quiet=True)
    body = dict(json.loads((EXAMPLES / f"{args.chain}.json").read_text()), starts=args.starts, seed=0)
    task = prepare(parse_synthesis(body))
    executable = shutil.which("redis-server")
    if executable is None:
        raise SystemExit("no redis-server on PATH")
    server = start_redis_server(executable)
    try:
        redis = Redis.from_url(server.url)
        store = SynthesisStore(redis)
        names = ("one send a record", "batched")
        for name in names:
            store.create(name, {"chain": args.chain}, [list(range(args.starts))], ttl=600,
                         chunk_size=args.starts)
        store.record_start(names[0], run_start(task, 0), 600)  # loads the script
        recorders = {name: Recorder(store, name, 600, lambda status: None, lambda idle, at: None,
                                    batch_seconds=0.0 if name == names[0] else c.RECORD_BATCH_SECONDS)
                     for name in names}
        spent = dict.fromkeys(names, 0.0)
        encode = {"json.dumps": 0.0, "storage.dumps": 0.0}
        compute = 0.0
        results = []
        for i in range(args.starts):
            t0 = time.perf_counter()
            start = run_start(task, i)
            compute += time.perf_counter() - t0
            results.append(start)
            order = list(encode) if i % 2 else list(encode)[::-1]
            for how in order:
                t0 = time.perf_counter()
                json.dumps(start) if how == "json.dumps" else storage.dumps(start)
                encode[how] += time.perf_counter() - t0
            name = names[(i // BLOCK) % 2]
            t0 = time.perf_counter()
            recorders[name].record(start)
            spent[name] += time.perf_counter() - t0
        for name in names:
            t0 = time.perf_counter()
            recorders[name].close()
            spent[name] += time.perf_counter() - t0
        per = args.starts / 2
        print(f"{args.chain}, {args.starts} starts, {compute / args.starts * 1000:.2f} ms a start")
        for how, seconds in encode.items():
            print(f"  encoding a record, {how:13s}: {seconds / args.starts * 1000:.3f} ms")
        for name in names:
            print(f"  recording, {name:17s}: {spent[name] / per * 1000:.3f} ms a start"
                  f" ({spent[name] / per / (compute / args.starts):.1%} of its compute)")
        raw = redis.hvals(store.key(names[0], "starts")) + redis.hvals(store.key(names[1], "starts"))
        for how, loads in (("json.loads", json.loads), ("storage.loads", storage.loads)):
            t0 = time.perf_counter()
            for value in raw:
                loads(value)
            print(f"  the fan-in's reads, {how:13s}: {(time.perf_counter() - t0) * 1000:.1f} ms"
                  f" for {len(raw)} records")
        result = summarize(task, results, compute)
        for how, dumps in (("json.dumps", json.dumps), ("storage.dumps", storage.dumps)):
            t0 = time.perf_counter()
            size = len(dumps(result))
            print(f"  the result, {how:13s}: {(time.perf_counter() - t0) * 1000:.1f} ms"
                  f" for {size / 1000:.0f} kB")
    finally:
        server.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
