"""``motionsynth serve`` without REDIS_URL: store, workers and API from one command."""

from __future__ import annotations

import signal
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import pytest
from stack_support import wait_final

from service.processes import (
    child_pids,
    free_port,
    motionsynth_argv,
    service_env,
    spawn,
    stop,
    wait_until,
)
from solver.synthesis.multistart import solve
from solver.synthesis.schema import parse_synthesis


@contextmanager
def embedded_serve(
    log: Path, **settings: str
) -> Iterator[tuple[httpx.Client, subprocess.Popen[bytes]]]:
    port = free_port()
    with open(log, "wb") as out:
        process = spawn(
            motionsynth_argv("serve", "--port", str(port), "--workers", "2"),
            env=service_env(None, {"chunk_size": "4", **settings}),
            stdout=out,
            stderr=subprocess.STDOUT,
        )
        try:
            with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30) as client:
                wait_until(
                    lambda: client.get("/readyz").status_code == 200,
                    60,
                    "the embedded service",
                    alive=process,
                    interval=0.1,
                )
                yield client, process
        finally:
            stop(process, "motionsynth serve", timeout=20)


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"  # a zombie is as good as gone


@pytest.mark.parametrize(
    ("store", "starts", "announced"),
    [("auto", 16, "embedded store: redis-server"), ("fakeredis", 8, "embedded store: fakeredis")],
)
def test_serve_without_redis_url_runs_everything(
    tmp_path: Path, paper_body: dict[str, Any], store: str, starts: int, announced: str
) -> None:
    log = tmp_path / "serve.log"
    body = dict(paper_body, starts=starts)
    with embedded_serve(log, embedded_store=store) as (client, process):
        sid = client.post("/v1/syntheses", json=body).raise_for_status().json()["id"]
        view = wait_final(client, sid)
        assert view["status"] == "finished", view["error"]
        expected = solve(parse_synthesis(body))["best"]["objective"]
        assert view["result"]["best"]["objective"] == pytest.approx(expected, rel=1e-12)
        assert view["progress"] == {"done": starts, "total": starts}
        children = child_pids(process.pid)
        assert len(children) == 3  # the store and two workers

        process.send_signal(signal.SIGTERM)  # what a service manager sends
        process.wait(30)
    assert not [pid for pid in children if _alive(pid)], log.read_text()
    text = log.read_text()
    assert announced in text
    assert "embedded store and workers stopped" in text


def test_the_children_die_with_a_sigkilled_parent(tmp_path: Path) -> None:
    """SIGKILL leaves no handler to stop the store and workers: each child asked the kernel
    for a SIGTERM when its parent dies (PR_SET_PDEATHSIG, service.processes.spawn)."""
    with embedded_serve(tmp_path / "serve.log") as (_client, process):
        children = child_pids(process.pid)
        assert len(children) == 3  # the store and two workers
        process.send_signal(signal.SIGKILL)
        process.wait(30)
        wait_until(lambda: not [pid for pid in children if _alive(pid)], 60,
                   "the store and workers to die with their parent")
