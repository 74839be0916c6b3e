"""A redis-server of a test's own, which the test may fill, pause or kill: never the suite's."""

from __future__ import annotations

import signal
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from service.processes import DurableRedis


@contextmanager
def private_redis(data_dir: Path) -> Iterator[DurableRedis]:
    """Start a redis-server with its append-only file in ``data_dir``; stop it after.

    Skips the test where ``redis-server`` is not installed.
    """
    try:
        server = DurableRedis(data_dir)
    except FileNotFoundError as exc:
        pytest.skip(str(exc))
    data_dir.mkdir(parents=True, exist_ok=True)
    server.start()
    try:
        yield server
    finally:
        if server.process is not None:
            server.process.send_signal(signal.SIGCONT)  # a stopped server ignores SIGTERM
        server.stop()
