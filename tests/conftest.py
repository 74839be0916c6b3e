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


STACK_FIXTURES = {"stack", "client", "keyed"}
"""Fixtures that start a live API and workers (tests/service/conftest.py, test_auth.py)."""

MODULE_MARKS = {
    "service/test_demo.py": ("stack", "process"),
    "service/test_embedded.py": ("stack", "process"),
    "service/test_faults.py": ("stack", "process"),
    "service/test_page.py": ("browser",),
    "service/test_redis_down.py": ("stack",),
    "service/test_scale_out.py": ("stack", "process"),
    "service/test_schemathesis.py": ("stack",),
    "cli/test_cli.py": ("process",),
    "worker/test_worker_process.py": ("process",),
}
"""Modules whose tests start services, processes or a browser of their own (the rest mark
themselves, or are marked by the fixtures they use)."""


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    # Markers (pyproject.toml) for the fast local run, `-m "not stack and not process and
    # not compile and not browser"`; the README's command and CI run everything.
    root = config.rootpath / "tests"
    for item in items:
        if STACK_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.stack)
        module = item.path.relative_to(root).as_posix() if item.path.is_relative_to(root) else ""
        for mark in MODULE_MARKS.get(module, ()):
            item.add_marker(getattr(pytest.mark, mark))
