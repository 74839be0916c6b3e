"""``motionsynth serve``: the API alone (with ``REDIS_URL``), or the embedded default.

Without ``REDIS_URL`` one command runs everything on this machine, nothing to install:

1. a Redis-compatible store on a free local port: a ``redis-server`` found on ``PATH``
   (in a temporary directory, no persistence), else fakeredis' ``TcpFakeServer`` in a
   child process (an in-process FakeRedis cannot serve rq's forking workers);
2. N ``motionsynth worker`` processes against it, one per core by default;
3. the API, in this process, with uvicorn.

The log says which store is used. On exit, Ctrl-C or SIGTERM the children are stopped; on
Linux they also get SIGTERM if this process dies without cleaning up (``PR_SET_PDEATHSIG``).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from types import FrameType

from service.processes import free_port, motionsynth_argv, spawn, stop, wait_until
from worker.settings import Settings
from worker.warmup import warm_solver

log = logging.getLogger("motionsynth.serve")

STORE_START_TIMEOUT = 15.0
"""Seconds to wait for the embedded store to answer PING."""


def _wait_for_ping(url: str, process: subprocess.Popen[bytes], timeout: float) -> bool:
    from redis import Redis
    from redis.backoff import NoBackoff
    from redis.retry import Retry

    # No client-side retries: wait_until() is the retry loop, and it watches the process.
    quick = {"socket_connect_timeout": 0.5, "socket_timeout": 0.5, "retry": Retry(NoBackoff(), 0)}
    with Redis.from_url(url, **quick) as client:
        try:
            return bool(wait_until(client.ping, timeout, f"store at {url}", alive=process))
        except (TimeoutError, RuntimeError):
            return False


@dataclass
class Store:
    """A running embedded store."""

    kind: str
    url: str
    process: subprocess.Popen[bytes]
    description: str
    cleanup: Callable[[], None] = field(default=lambda: None)

    def stop(self) -> None:
        """Stop the store and remove its files."""
        stop(self.process, self.kind)
        self.cleanup()


def start_redis_server(executable: str, host: str = "127.0.0.1") -> Store:
    """Start ``redis-server`` on a free port in a temporary directory, without persistence."""
    workdir = tempfile.mkdtemp(prefix="motionsynth-redis-")
    banner = subprocess.run(
        [executable, "--version"], capture_output=True, text=True, check=False
    ).stdout.split()
    # "Redis server v=7.0.15 sha=... malloc=..." -> "v=7.0.15"
    version = next((word for word in banner if word.startswith("v=")), "")
    for _ in range(3):  # the free port can be taken between free_port() and the bind
        port = free_port(host)
        argv = [
            executable,
            "--bind", host,
            "--port", str(port),
            "--dir", workdir,
            "--save", "",
            "--appendonly", "no",
            "--daemonize", "no",
            "--logfile", os.path.join(workdir, "redis.log"),
        ]  # fmt: skip
        process = spawn(argv, stdout=subprocess.DEVNULL)
        url = f"redis://{host}:{port}/0"
        if _wait_for_ping(url, process, STORE_START_TIMEOUT):
            return Store(
                kind="redis-server",
                url=url,
                process=process,
                description=f"redis-server ({executable}, {version or 'unknown version'})",
                cleanup=lambda: shutil.rmtree(workdir, ignore_errors=True),
            )
        stop(process, "redis-server")
    # The directory is kept: its redis.log says why.
    raise RuntimeError(f"redis-server ({executable}) did not start; see {workdir}/redis.log")


def start_fake_store(reason: str, host: str = "127.0.0.1") -> Store:
    """Start fakeredis' ``TcpFakeServer`` in a child process on a free port."""
    for _ in range(3):
        port = free_port(host)
        argv = [sys.executable, "-m", "service.embedded", "fake-store", host, str(port)]
        process = spawn(argv)
        url = f"redis://{host}:{port}/0"
        if _wait_for_ping(url, process, STORE_START_TIMEOUT):
            return Store(
                kind="fakeredis",
                url=url,
                process=process,
                description=f"fakeredis TcpFakeServer (in memory; {reason})",
            )
        stop(process, "fakeredis")
    raise RuntimeError("fakeredis TcpFakeServer did not start")


def start_store(choice: str) -> Store:
    """Start the store that settings ask for (``auto``: redis-server if on PATH)."""
    executable = shutil.which("redis-server")
    if choice == "redis-server" and executable is None:
        raise RuntimeError("MOTIONSYNTH_EMBEDDED_STORE=redis-server but none is on PATH")
    if choice in ("auto", "redis-server") and executable is not None:
        return start_redis_server(executable)
    reason = "no redis-server on PATH" if executable is None else "chosen by settings"
    return start_fake_store(reason)


def start_workers(count: int, redis_url: str) -> list[subprocess.Popen[bytes]]:
    """Start ``count`` ``motionsynth worker`` processes against ``redis_url``."""
    env = dict(os.environ, REDIS_URL=redis_url)
    return [
        spawn(motionsynth_argv("worker", "--name", f"embedded-{i + 1}"), env=env)
        for i in range(count)
    ]


@contextlib.contextmanager
def embedded_backend(settings: Settings, workers: int) -> Iterator[Settings]:
    """Run a store and workers for the duration of the block; yield settings pointing at it."""
    # Into numba's cache here, once, before any worker starts: on a fresh install every
    # worker and the API would otherwise compile the kernels at the same time (minutes of a
    # core each: 148 s on one core of a slow 2-core machine); now they load the cache in a
    # second or two.
    warm_solver()
    store = start_store(settings.embedded_store)
    log.info("embedded store: %s at %s", store.description, store.url)
    children: list[subprocess.Popen[bytes]] = []
    try:
        children = start_workers(workers, store.url)
        log.info("embedded workers: %d (pids %s)", workers, ", ".join(str(p.pid) for p in children))
        yield settings.model_copy(update={"redis_url": store.url})
    finally:
        for child in children:
            # rq: the first SIGTERM is a warm shutdown (finish the job), the second a cold
            # one (kill the horse). The store is throwaway, so nothing is worth waiting for.
            with contextlib.suppress(ProcessLookupError):
                child.send_signal(signal.SIGTERM)
        for child in children:
            stop(child, "worker", (signal.SIGTERM, signal.SIGTERM))
        store.stop()
        log.info("embedded store and workers stopped")


def _raise_system_exit(signum: int, frame: FrameType | None) -> None:
    # uvicorn restores this handler after its graceful shutdown and re-raises the signal, so
    # a SIGTERM ends in SystemExit and the `finally` blocks stop the children.
    raise SystemExit(128 + signum)


def run_api(settings: Settings, host: str, port: int) -> None:
    """Serve the API with uvicorn until it is told to stop.

    With ``settings.api_workers`` above 1, uvicorn runs that many API processes on the one
    port; each builds its app from the environment, which therefore gets the Redis URL.
    """
    import uvicorn

    from service.app import create_app

    if settings.api_workers > 1:
        os.environ["REDIS_URL"] = settings.redis_url or ""
        uvicorn.run(
            "service.app:create_app",
            factory=True,
            host=host,
            port=port,
            workers=settings.api_workers,
            log_level="info",
        )
        return
    uvicorn.Server(
        uvicorn.Config(create_app(settings), host=host, port=port, log_level="info")
    ).run()


def serve_command(args: argparse.Namespace) -> None:
    """Entry point of ``motionsynth serve``.

    Parameters
    ----------
    args : argparse.Namespace
        ``host`` and ``port`` of the API, ``workers`` (embedded mode only; None or 0 means one
        per core), ``api_workers`` (API processes; default ``MOTIONSYNTH_API_WORKERS``).

    Raises
    ------
    SystemExit
        Status 2 when the access mode contradicts itself (:func:`service.auth.check_access_mode`);
        1 when the embedded store cannot start; ``128 + signal`` after SIGTERM.
    """
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    signal.signal(signal.SIGTERM, _raise_system_exit)
    from service.auth import AccessModeError, check_access_mode

    settings = Settings()
    try:
        check_access_mode(settings)
    except AccessModeError as exc:  # before any store or worker is started for nothing
        log.error("%s", exc)
        raise SystemExit(2) from None
    api_workers = getattr(args, "api_workers", None)  # `--api-workers N`, where the CLI has it
    if api_workers:
        settings = settings.model_copy(update={"api_workers": int(api_workers)})
    host = getattr(args, "host", None) or "127.0.0.1"
    port = int(getattr(args, "port", None) or 8000)
    if settings.external_redis:
        log.info("API only, on the Redis of REDIS_URL; start workers with `motionsynth worker`")
        run_api(settings, host, port)
        return
    workers = int(getattr(args, "workers", None) or os.cpu_count() or 1)
    try:
        with embedded_backend(settings, workers) as embedded:
            run_api(embedded, host, port)
    except RuntimeError as exc:
        log.error("%s", exc)
        raise SystemExit(1) from None


def _fake_store_main(argv: list[str]) -> None:
    from fakeredis import TcpFakeServer

    host, port = argv[0], int(argv[1])
    server = TcpFakeServer((host, port), server_type="redis")
    # Connection threads must not keep the process alive (or block server_close) at exit.
    server.daemon_threads = True
    server.block_on_close = False
    signal.signal(signal.SIGTERM, _raise_system_exit)
    try:
        server.serve_forever()
    finally:
        server.server_close()


if __name__ == "__main__":
    if sys.argv[1:2] == ["fake-store"]:
        _fake_store_main(sys.argv[2:])
    else:
        sys.exit("usage: python -m service.embedded fake-store HOST PORT")
