"""Child processes of the service: spawn, wait for, stop.

Shared by the embedded mode (store and workers), the tests and the benchmark, which all run
the real ``motionsynth`` commands as separate processes.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import IO, TypeVar

log = logging.getLogger(__name__)

T = TypeVar("T")

STOP_TIMEOUT = 5.0
"""Seconds a child gets after each polite signal before the next, harder one."""

API_COMMAND = ("serve",)
"""``motionsynth`` subcommand of the API (docker-compose.yml runs the same)."""

WORKER_COMMAND = ("worker",)
"""``motionsynth`` subcommand of a worker (docker-compose.yml runs the same)."""

# `motionsynth` with this interpreter when the console script is not next to it.
_BOOT = "import sys; from service.cli import main; sys.exit(main())"


def motionsynth_argv(*args: str) -> list[str]:
    """argv running ``motionsynth ARGS`` with the current interpreter's installation."""
    script = Path(sys.executable).with_name("motionsynth")
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script), *args]
    return [sys.executable, "-c", _BOOT, *args]


def free_port(host: str = "127.0.0.1") -> int:
    """Return a TCP port that was free a moment ago (the child binds it right after)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        port: int = sock.getsockname()[1]
        return port


def _die_with_parent() -> None:
    # preexec_fn of every child: Linux sends it SIGTERM when its parent dies, so a SIGKILLed
    # parent does not leave a store or workers behind.
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # 1 = PR_SET_PDEATHSIG


def spawn(
    argv: Sequence[str],
    *,
    env: Mapping[str, str] | None = None,
    stdout: int | IO[bytes] | None = None,
    stderr: int | IO[bytes] | None = None,
) -> subprocess.Popen[bytes]:
    """Start a child in its own session (a terminal's Ctrl-C reaches only the parent, which
    stops its children in order) that dies with its parent.

    Parameters
    ----------
    env : mapping, optional
        The child's whole environment (default: this process').
    """
    return subprocess.Popen(
        list(argv),
        env=dict(env) if env is not None else None,
        stdout=stdout,
        stderr=stderr,
        preexec_fn=_die_with_parent,
        start_new_session=True,
    )


def child_pids(pid: int) -> list[int]:
    """Direct children of a process (Linux ``/proc``; empty elsewhere).

    An rq worker's horse runs in a process group of its own, so killing the worker's group
    misses it; this finds it.
    """
    children = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            # "pid (comm) state ppid ...": comm may hold spaces, so split after its ")".
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == pid:
            children.append(int(stat.parent.name))
    return children


def kill_tree(pid: int) -> None:
    """SIGKILL a process, its group, and its children's groups (an rq horse among them)."""
    for target in [*child_pids(pid), pid]:
        for kill in (os.killpg, os.kill):
            with contextlib.suppress(ProcessLookupError, PermissionError):
                kill(target, signal.SIGKILL)


def stop(
    process: subprocess.Popen[bytes],
    name: str,
    signals: Sequence[int] = (signal.SIGTERM,),
    timeout: float = STOP_TIMEOUT,
) -> int:
    """Send each signal in turn until the process exits, then SIGKILL its process group.

    An rq worker's horse (the forked child running a job) must not outlive it, hence
    :func:`kill_tree` at the end. Returns the exit status.
    """
    for sig in signals:
        if process.poll() is not None:
            break
        with contextlib.suppress(ProcessLookupError):
            process.send_signal(sig)
        with contextlib.suppress(subprocess.TimeoutExpired):
            process.wait(timeout)
    if process.poll() is None:
        log.warning("%s (pid %d) did not stop, killing it", name, process.pid)
        kill_tree(process.pid)
    else:
        # Exited; whatever is left in its group (nothing, normally) goes too.
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(process.pid, signal.SIGKILL)
    return process.wait()


def wait_until(
    probe: Callable[[], T | None],
    timeout: float,
    what: str,
    interval: float = 0.05,
    alive: subprocess.Popen[bytes] | None = None,
) -> T:
    """Poll ``probe`` until it returns something truthy; raise TimeoutError after ``timeout``.

    Exceptions from the probe count as "not yet" (a server that is still starting refuses
    connections). With ``alive``, give up as soon as that process exited.
    """
    deadline = time.monotonic() + timeout
    last_error: BaseException | None = None
    while time.monotonic() < deadline:
        if alive is not None and alive.poll() is not None:
            raise RuntimeError(f"{what}: process exited with status {alive.returncode}")
        try:
            value = probe()
        except Exception as exc:
            last_error = exc
        else:
            if value:
                return value
        time.sleep(interval)
    raise TimeoutError(
        f"timed out after {timeout:g} s waiting for {what} (last error: {last_error})"
    )


def service_env(redis_url: str | None, settings: Mapping[str, str] | None = None) -> dict[str, str]:
    """This process' environment with ``REDIS_URL`` set (or removed, for the embedded mode)
    and ``MOTIONSYNTH_<NAME>`` settings overridden."""
    env = {k: v for k, v in os.environ.items() if k not in ("REDIS_URL", "MOTIONSYNTH_REDIS_URL")}
    if redis_url is not None:
        env["REDIS_URL"] = redis_url
    for name, value in (settings or {}).items():
        env[f"MOTIONSYNTH_{name.upper()}"] = str(value)
    return env


class DurableRedis:
    """A redis-server of its own with docker-compose.yml's durability settings (AOF synced
    every second, ``noeviction`` under a ``maxmemory``), on a fixed port and directory, so
    that it can be SIGKILLed and started again from its AOF (fault tests, the load bench).

    Raises
    ------
    FileNotFoundError
        When no ``redis-server`` is on ``PATH``.
    """

    def __init__(self, workdir: Path | str, maxmemory: str = "256mb") -> None:
        executable = shutil.which("redis-server")
        if executable is None:
            raise FileNotFoundError("needs redis-server on PATH")
        self.port = free_port()
        self.argv = [
            executable, "--port", str(self.port), "--bind", "127.0.0.1", "--dir", str(workdir),
            "--appendonly", "yes", "--appendfsync", "everysec", "--save", "",
            "--maxmemory", maxmemory, "--maxmemory-policy", "noeviction",
        ]
        self.url = f"redis://127.0.0.1:{self.port}/0"
        self.process: subprocess.Popen[bytes] | None = None

    def start(self) -> None:
        """Start it (again, from its AOF) and wait until it answers."""
        from redis import Redis  # the process helpers themselves need no Redis client

        self.process = spawn(self.argv, stdout=subprocess.DEVNULL)
        with Redis.from_url(self.url) as redis:
            wait_until(redis.ping, 30, "redis-server", alive=self.process)

    def kill(self) -> None:
        """SIGKILL it, as a crash would."""
        assert self.process is not None
        self.process.send_signal(signal.SIGKILL)
        self.process.wait()

    def stop(self) -> None:
        """Stop it gracefully, if it runs."""
        if self.process is not None and self.process.poll() is None:
            stop(self.process, "redis-server")


class LocalService:
    """``motionsynth serve`` plus N ``motionsynth worker`` processes on one Redis.

    The same commands a deployment runs (see docker-compose.yml), started as real processes
    for the tests and the benchmark. Use as a context manager; logs go to ``log_dir``.

    Parameters
    ----------
    redis_url : str
        Redis for API and workers.
    workers : int
        Worker processes, named ``worker-1`` ... ``worker-N``.
    log_dir : Path
        Where ``api.log`` and ``worker-K.log`` are written.
    settings : mapping, optional
        ``MOTIONSYNTH_*`` overrides, by lower-case field name (``{"chunk_size": 4}``).
    startup_timeout : float
        Seconds to wait for the API to be ready and the workers to register.
    role_env : mapping, optional
        Environment variables of the ``"api"`` or the ``"worker"`` processes only, over the
        shared ones: e.g. each its own Redis user (``REDIS_URL``, ``REDIS_PASSWORD_FILE``), as
        docker-compose.yml gives them.
    probe_url : str, optional
        Redis URL this object uses itself, to wait for the workers (default ``redis_url``).
    """

    def __init__(
        self,
        redis_url: str,
        workers: int,
        log_dir: Path,
        settings: Mapping[str, object] | None = None,
        startup_timeout: float = 60.0,
        role_env: Mapping[str, Mapping[str, str]] | None = None,
        probe_url: str | None = None,
    ) -> None:
        self.redis_url = redis_url
        self.probe_url = probe_url or redis_url
        self.role_env = {role: dict(env) for role, env in (role_env or {}).items()}
        self.worker_names = [f"worker-{k + 1}" for k in range(workers)]
        self.log_dir = Path(log_dir)
        self.env = service_env(redis_url, {k: str(v) for k, v in (settings or {}).items()})
        self.queue_name = self.env.get("MOTIONSYNTH_QUEUE_NAME", "motionsynth")
        self.port = free_port()
        self.base_url = f"http://127.0.0.1:{self.port}"
        self.startup_timeout = startup_timeout
        self.processes: dict[str, subprocess.Popen[bytes]] = {}
        self._argv: dict[str, tuple[str, ...]] = {}
        self._logs: list[IO[bytes]] = []

    def _start(self, name: str, *args: str) -> subprocess.Popen[bytes]:
        self._argv[name] = args
        log_file = open(self.log_dir / f"{name}.log", "ab")  # closed in stop()
        self._logs.append(log_file)
        role = "api" if name == "api" else "worker"
        env = {**self.env, **self.role_env.get(role, {})}
        process = spawn(motionsynth_argv(*args), env=env, stdout=log_file, stderr=subprocess.STDOUT)
        self.processes[name] = process
        return process

    def start(self, wait: bool = True) -> LocalService:
        """Start workers and API; with ``wait``, until the API is ready and every worker listens."""
        import httpx
        from redis import Redis
        from rq import Worker

        self.log_dir.mkdir(parents=True, exist_ok=True)
        for name in self.worker_names:
            self._start(name, *WORKER_COMMAND, "--name", name)
        api = self._start("api", *API_COMMAND, "--host", "127.0.0.1", "--port", str(self.port))
        if not wait:
            return self
        with httpx.Client(base_url=self.base_url, timeout=5) as client:
            wait_until(
                lambda: client.get("/readyz").status_code == 200,
                self.startup_timeout,
                f"the API on {self.base_url}",
                alive=api,
                interval=0.1,
            )
        with Redis.from_url(self.probe_url) as redis:
            wait_until(
                lambda: {w.name for w in Worker.all(connection=redis)} >= set(self.worker_names),
                self.startup_timeout,
                f"workers {self.worker_names} to register",
                interval=0.1,
            )
        return self

    def kill(self, name: str) -> None:
        """SIGKILL one process (``api`` or a worker name) and, for a worker, its horse."""
        process = self.processes[name]
        kill_tree(process.pid)
        process.wait()

    def restart(self, name: str) -> subprocess.Popen[bytes]:
        """Start a killed process again, with the same command (its log is appended to)."""
        return self._start(name, *self._argv[name])

    def stop(self) -> None:
        """Stop API and workers (a worker's second SIGTERM kills its running job)."""
        for process in self.processes.values():  # all at once: they stop in parallel
            with contextlib.suppress(ProcessLookupError):
                process.send_signal(signal.SIGTERM)
        for name, process in self.processes.items():
            # A second SIGTERM is rq's cold shutdown; rq's warm one now and then hangs while
            # closing its pubsub thread, and nothing here is worth waiting for.
            stop(process, name, (signal.SIGTERM,), timeout=2.0)
        for log_file in self._logs:
            log_file.close()
        self.processes.clear()
        self._logs.clear()

    def log(self, name: str) -> str:
        """The log of one process, for failure messages."""
        path = self.log_dir / f"{name}.log"
        return path.read_text(errors="replace") if path.exists() else ""

    def __enter__(self) -> LocalService:
        try:
            return self.start()
        except BaseException:
            self.stop()
            raise

    def __exit__(self, *exc_info: object) -> None:
        self.stop()
