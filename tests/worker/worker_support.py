"""Constants of the worker tests (importable, unlike conftest.py)."""

from __future__ import annotations

import os
import signal
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from service.processes import motionsynth_argv, spawn, stop

REDIS_URL = os.environ["MOTIONSYNTH_TEST_REDIS_URL"] + "/13"
"""Database 13 of the test run's own redis-server (tests/conftest.py): flushed before and
after each test."""

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "planar_rr.json"

FAST_RECOVERY = {"MOTIONSYNTH_JOB_MONITORING_INTERVAL": "1", "MOTIONSYNTH_MAINTENANCE_INTERVAL": "1"}
"""Heartbeats and maintenance every second: a dead worker's job is retried within ~12 s."""


@contextmanager
def worker_process(
    name: str, log: Path | None = None, **env: str
) -> Iterator[subprocess.Popen[bytes]]:
    """A real ``motionsynth worker`` on the worker tests' database, stopped on exit."""
    out = open(log, "ab") if log is not None else subprocess.DEVNULL
    process = spawn(
        motionsynth_argv("worker", "--name", name),
        env=dict(os.environ, REDIS_URL=REDIS_URL, **FAST_RECOVERY, **env),
        stdout=out,
        stderr=subprocess.STDOUT,
    )
    try:
        yield process
    finally:
        stop(process, name, (signal.SIGTERM, signal.SIGTERM))
        if log is not None:
            out.close()  # type: ignore[union-attr]
