"""``motionsynth worker`` run as rq's ``SimpleWorker`` (no fork per job), for the round-trip
benchmark only (``python bench/roundtrip_bench.py --simple``); not a supported mode.

Every job runs in the worker's own process, which is niced as a horse would be, so that
the comparison is like for like: with it, the bench shows what the worker's own thread path
for small chunks (:meth:`worker.main.SynthesisWorker.execute_inline`) costs beside rq's plain
one. Not shipped: rq's ``SimpleWorker`` beats no heartbeat while a job runs (a chunk longer
than :data:`worker.constants.HEARTBEAT_GRACE` past a 5 s beat is taken for abandoned and
run again elsewhere), and it runs big searches outside the horses' ``RLIMIT_AS``.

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
    os.environ["MOTIONSYNTH_INLINE_CELLS"] = "0"  # every job takes rq's path, not the thread
    os.nice(Settings().worker_nice)
    worker_main.worker_command(argparse.Namespace(name=args.name, burst=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
