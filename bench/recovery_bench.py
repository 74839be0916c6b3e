"""Recovery after a worker's SIGKILL, with the default settings (not a test).

A redis-server of its own on loopback, two ``motionsynth worker`` processes with the default
heartbeat and maintenance intervals; one synthesis of two long chunks. Once the victim is in
the middle of its chunk, it is SIGKILLed with its horse; the bench prints the seconds until
the survivor runs that chunk again, and until the synthesis finished. ``--runs`` repeats it.

Usage::

    python bench/recovery_bench.py [--runs 3]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import tempfile
import time
from pathlib import Path

from redis import Redis

from service.processes import free_port, kill_tree, motionsynth_argv, spawn, stop, wait_until
from solver.synthesis.schema import parse_synthesis
from worker import constants as c
from worker import fanout
from worker.storage import SynthesisStore

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "planar_rr.json"


def once(url: str) -> tuple[float, float]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("MOTIONSYNTH_")}
    env["REDIS_URL"] = url
    body = dict(json.loads(EXAMPLE.read_text()), starts=40, options={"max_iterations": 60})
    request = parse_synthesis(body)
    with Redis.from_url(url) as redis:
        redis.flushdb()
        store = SynthesisStore(redis)
        victim = spawn(motionsynth_argv("worker", "--name", "victim"), env=env,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        sid = fanout.submit(redis, request.model_dump(mode="json"), request,
                            fanout.FarmOptions(chunk_size=20)).id
        wait_until(lambda: store.chunks(sid)[0].state == c.CHUNK_RUNNING
                   and store.done_indices(sid) & set(store.chunks(sid)[0].starts),
                   120, "the victim in its chunk", interval=0.01)
        survivor = spawn(motionsynth_argv("worker", "--name", "survivor"), env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            # The survivor takes chunk 1 first; the victim dies in chunk 0.
            kill_tree(victim.pid)
            killed = time.monotonic()
            victim.wait()
            wait_until(lambda: (store.chunks(sid)[0].workers[-1:] == ["survivor"]
                       and store.chunks(sid)[0].state == c.CHUNK_RUNNING)
                       or store.chunks(sid)[0].state == c.CHUNK_FINISHED,
                       300, "the chunk to run again", interval=0.05)
            again = time.monotonic() - killed
            wait_until(lambda: store.status(sid) in c.TERMINAL_STATUSES, 300, "the end")
            done = time.monotonic() - killed
            assert store.status(sid) == c.STATUS_FINISHED
        finally:
            stop(survivor, "survivor", (signal.SIGTERM, signal.SIGTERM))
    return again, done


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args()
    executable = shutil.which("redis-server")
    if executable is None:
        raise SystemExit("recovery_bench: needs redis-server on PATH")
    workdir = tempfile.mkdtemp(prefix="recovery-bench-")
    port = free_port()
    redis = spawn([executable, "--port", str(port), "--bind", "127.0.0.1", "--dir", workdir,
                   "--save", ""], stdout=subprocess.DEVNULL)
    url = f"redis://127.0.0.1:{port}/0"
    try:
        with Redis.from_url(url) as conn:
            wait_until(conn.ping, 30, "redis-server")
        print(f"defaults: job_monitoring_interval {c.DEFAULT_JOB_MONITORING_INTERVAL} s, "
              f"heartbeat grace {c.HEARTBEAT_GRACE} s, maintenance_interval "
              f"{c.DEFAULT_MAINTENANCE_INTERVAL} s")
        for run in range(args.runs):
            again, done = once(url)
            print(f"run {run + 1}: chunk running again {again:.1f} s after the SIGKILL, "
                  f"synthesis finished {done:.1f} s after it", flush=True)
    finally:
        stop(redis, "redis-server")
        shutil.rmtree(workdir, ignore_errors=True)


if __name__ == "__main__":
    main()
