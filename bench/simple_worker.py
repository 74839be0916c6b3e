"""``motionsynth worker`` run as rq's ``SimpleWorker`` (no fork per job), for the round-trip
benchmark only (``python bench/roundtrip_bench.py --simple``); not a supported mode.

The job runs in the worker's own process, which is niced as a horse would be, so that the
comparison with forked horses is like for like. What it loses (why it is not shipped): no
heartbeat while a job runs (with this worker's grace of
:data:`worker.constants.HEARTBEAT_GRACE` past a 5 s beat, a chunk that runs longer than 15 s
is taken for abandoned and run again elsewhere; with rq's own ``SimpleWorker`` TTL, a killed
worker's chunk would wait 31 minutes for its retry instead of seconds), no
per-job ``RLIMIT_AS`` (the limit would hold the worker itself, and a job's crash or OOM kill
is the worker's), and a stop-job command has no horse to kill (a cancel waits for the
chunk's next poll of its flag).

Usage::

    python bench/simple_worker.py --name NAME
"""

from __future__ import annotations

import argparse
import os

from rq.worker import SimpleWorker, Worker

from worker import main as worker_main
from worker.settings import Settings


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--name", default=None)
    args = parser.parse_args(argv)
    # SynthesisWorker.execute_job calls Worker.execute_job (fork, monitor); run the job here.
    Worker.execute_job = SimpleWorker.execute_job  # type: ignore[method-assign]
    os.nice(Settings().worker_nice)
    worker_main.worker_command(argparse.Namespace(name=args.name, burst=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
