"""Real ``motionsynth worker`` processes: a killed worker's chunk is taken over quickly."""

from __future__ import annotations

import os
import signal
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from redis import Redis
from worker_support import REDIS_URL

from service.processes import kill_tree, motionsynth_argv, spawn, stop, wait_until
from solver.schema import parse_synthesis
from worker import constants as c
from worker import fanout
from worker.storage import SynthesisStore

# Short lease and maintenance interval, so that recovery takes seconds, not minutes.
FAST_RECOVERY = {"MOTIONSYNTH_LEASE_TTL": "2", "MOTIONSYNTH_MAINTENANCE_INTERVAL": "1"}


@contextmanager
def worker_process(name: str, **env: str) -> Iterator[subprocess.Popen[bytes]]:
    process = spawn(
        motionsynth_argv("worker", "--name", name),
        env=dict(os.environ, REDIS_URL=REDIS_URL, **env),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        yield process
    finally:
        stop(process, name, (signal.SIGTERM, signal.SIGTERM))


def test_worker_without_redis_url_exits_2() -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("REDIS_URL", "MOTIONSYNTH_REDIS_URL")}
    done = subprocess.run(
        motionsynth_argv("worker", "--burst"), env=env, capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 2
    assert "REDIS_URL" in done.stderr


def test_a_killed_workers_chunk_is_requeued_and_finished_elsewhere(
    redis_conn: Redis, paper_body: dict[str, Any]
) -> None:
    # Two big chunks: the victim takes chunk 0 and is SIGKILLed (with its horse) mid-chunk.
    body = dict(paper_body, starts=40, options={"max_iterations": 60})
    request = parse_synthesis(body)
    store = SynthesisStore(redis_conn)
    with worker_process("victim", **FAST_RECOVERY) as victim:
        sid = fanout.submit(
            redis_conn,
            request.model_dump(mode="json"),
            request,
            fanout.FarmOptions(chunk_size=20, lease_ttl=2, chunk_retries=2),
        ).id
        wait_until(
            lambda: store.chunks(sid)[0].state == c.CHUNK_RUNNING,
            timeout=60,
            what="the victim to start chunk 0",
            alive=victim,
            interval=0.01,
        )
        kill_tree(victim.pid)  # the machine dies: worker and horse (in a group of its own)
        victim.wait()
    taken = store.chunks(sid)[0]
    assert taken.state == c.CHUNK_RUNNING and taken.workers == ["victim"]
    with worker_process("survivor", **FAST_RECOVERY):
        wait_until(
            lambda: store.status(sid) in c.TERMINAL_STATUSES,
            timeout=90,
            what="the survivor to finish the synthesis",
        )
    snap = store.snapshot(sid)
    assert snap.meta.status == c.STATUS_FINISHED, snap.meta.error
    assert snap.done == 40
    assert snap.chunks[0].workers == ["victim", "survivor"]
    assert snap.chunks[0].state == c.CHUNK_FINISHED
