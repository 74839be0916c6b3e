"""The test run's own ``redis-server``: started once, on a free port, in a temporary directory.

The suite never connects to a Redis it did not start (a user's data may be in the one on
6379).  The server starts when this file is imported, which pytest does before it imports the
conftest files below it (pytest_configure would be too late for those), and its URL is
published as ``MOTIONSYNTH_TEST_REDIS_URL`` (no database part) for the support modules of the
worker and service tests, which take a database each.
"""

from __future__ import annotations

import os
import shutil

import pytest

from service.embedded import Store, start_redis_server

URL_VARIABLE = "MOTIONSYNTH_TEST_REDIS_URL"


def _start() -> Store:
    executable = shutil.which("redis-server")
    if executable is None:
        raise pytest.UsageError(
            "the tests need redis-server on PATH (Debian: apt-get install redis-server); "
            "they start their own and never use one already running"
        )
    store = start_redis_server(executable)
    os.environ[URL_VARIABLE] = store.url.rsplit("/", 1)[0]
    return store


_store: Store | None = _start()


def pytest_unconfigure(config: pytest.Config) -> None:
    global _store
    if _store is not None:
        _store.stop()
        _store = None
    os.environ.pop(URL_VARIABLE, None)


def pytest_sessionstart(session: pytest.Session) -> None:
    # Compile the solver's kernels (or load numba's cache) once, before any test starts a
    # worker or a CLI process: on a fresh clone those would otherwise each compile them,
    # minutes of a core, under their tests' timeouts.
    from solver import warm_kernels

    warm_kernels()
