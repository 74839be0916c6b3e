"""A job written into Redis by someone else runs nothing on a worker: no function, callback
or webhook it names (issue 21, item 4), on a real Redis with a real ``motionsynth worker``.

The oracles are outside the worker: a canary module on the worker's import path that leaves
a file when anything calls it, and a listening socket that counts connections.
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from redis import Redis
from rq.job import Callback
from rq.webhook import Webhook
from worker_support import worker_process

from service.processes import wait_until
from worker import constants as c
from worker import fanout
from worker.trust import TrustedJob, refusal

pytestmark = pytest.mark.process

CANARY = '''
import os, pathlib

def hit(*args, **kwargs):
    pathlib.Path(os.environ["CANARY_FILE"]).write_text(repr(args))
'''


@pytest.fixture
def canary(tmp_path: Path) -> dict[str, str]:
    """Environment for a worker whose import path holds ``canary.hit``, which writes
    ``CANARY_FILE`` when called, with any arguments."""
    (tmp_path / "canary.py").write_text(CANARY)
    path = os.pathsep.join(p for p in (str(tmp_path), os.environ.get("PYTHONPATH")) if p)
    return {"PYTHONPATH": path, "CANARY_FILE": str(tmp_path / "canary-was-called")}


@pytest.fixture
def listener() -> Iterator[socket.socket]:
    """A listening socket nobody should connect to: the webhooks' address."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen(8)
        sock.setblocking(False)
        yield sock


def _connections(sock: socket.socket) -> int:
    count = 0
    while True:
        try:
            conn, _ = sock.accept()
        except BlockingIOError:
            return count
        conn.close()
        count += 1


def _hostile_callbacks(sock: socket.socket) -> dict[str, object]:
    url = f"http://127.0.0.1:{sock.getsockname()[1]}/hook"
    return {
        "on_success": Callback("canary.hit"),
        "on_failure": Callback("os.system"),
        "on_stopped": Callback("builtins.print"),
        "webhooks": [Webhook(url, "failed", method="POST"), Webhook(url, "finished")],
    }


@pytest.mark.parametrize("func", ["worker.jobs.finalize", "canary.hit"], ids=["ours", "foreign"])
def test_a_job_with_foreign_callbacks_or_webhooks_runs_nothing(
    redis_conn: Redis,
    tmp_path: Path,
    canary: dict[str, str],
    listener: socket.socket,
    func: str,
) -> None:
    # A function of ours, with an id no synthesis has: were it run, it would fail, and rq
    # call the failure callback (os.system) and POST the failed webhook.
    queue = fanout.make_queue(redis_conn, c.DEFAULT_QUEUE_NAME)
    job = queue.enqueue(func, "0" * 32, **_hostile_callbacks(listener))  # type: ignore[arg-type]
    log = tmp_path / "worker.log"
    with worker_process("guard", log=log, **canary):
        wait_until(
            lambda: job.get_status(refresh=True) == "failed", 60, "the job to be refused"
        )
        time.sleep(1.0)  # a webhook or callback would have been sent by now
    text = log.read_text()
    assert not Path(canary["CANARY_FILE"]).exists()
    assert _connections(listener) == 0
    refused = next(line for line in text.splitlines() if f"job {job.id} refused" in line)
    for name in ("canary.hit", "os.system", "builtins.print"):
        assert name in refused
    assert "2 webhook(s)" in refused
    assert str(listener.getsockname()[1]) not in text  # the attacker's address is not echoed
    assert "Traceback" not in text
    assert job.get_status(refresh=True) == "failed"


def test_an_abandoned_jobs_failure_callback_is_not_called(
    redis_conn: Redis, tmp_path: Path, canary: dict[str, str], listener: socket.socket
) -> None:
    """rq's maintenance fails an abandoned job (one in the started registry past its expiry)
    and calls its failure callback there, outside any job execution: written straight into
    Redis, such an entry needs no job to have run at all."""
    queue = fanout.make_queue(redis_conn, c.DEFAULT_QUEUE_NAME)
    job = queue.create_job("canary.hit", args=("x",), on_failure=Callback("canary.hit"))
    job.webhooks = _hostile_callbacks(listener)["webhooks"]  # type: ignore[assignment]
    job.save()
    registry = queue.started_job_registry
    redis_conn.zadd(registry.key, {f"{job.id}:forged-execution": 1})  # expired long ago
    log = tmp_path / "worker.log"
    with worker_process("janitor", log=log, **canary):
        wait_until(
            lambda: job.get_status(refresh=True) == "failed", 60, "maintenance to fail the job"
        )
        time.sleep(1.0)
    assert not Path(canary["CANARY_FILE"]).exists()
    assert _connections(listener) == 0
    assert "failure callback 'canary.hit' refused" in log.read_text()


def test_the_refusal_names_every_reason_and_ours_pass(redis_conn: Redis) -> None:
    queue = fanout.make_queue(redis_conn, c.DEFAULT_QUEUE_NAME)
    ours = queue.create_job("worker.jobs.run_chunk", args=("0" * 32, 0))
    assert isinstance(ours, TrustedJob) and refusal(ours) is None
    hostile = queue.create_job("worker.jobs.run_chunk", on_stopped=Callback("os.system"))
    reason = refusal(hostile)
    assert reason is not None and "stopped callback 'os.system'" in reason
