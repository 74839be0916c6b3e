"""``motionsynth demo``'s client: one request through a throwaway embedded service.

:func:`run` starts ``motionsynth serve`` (the embedded default: a store, one worker per
core, the API), submits the request over HTTP, follows its server-sent events, and stops
the service; the command line (:mod:`service.cli`) shows the progress and prints the result
as ``solve`` does. ``python -m service.demo`` is the same command (:mod:`service.demo`).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from collections.abc import Callable
from typing import Any

import httpx

from service.processes import free_port, motionsynth_argv, service_env, spawn, stop, wait_until
from worker.warmup import warm_solver

Progress = Callable[[int, int, "float | None"], None]
"""Called with (starts done, total, best objective so far or None) on each progress event."""


def follow(client: httpx.Client, events_path: str, progress: Progress) -> None:
    """Pass each ``progress`` event on to ``progress`` until the stream ends."""
    name = ""
    with client.stream("GET", events_path, timeout=None) as response:
        for line in response.iter_lines():
            if line.startswith("event:"):
                name = line.split(":", 1)[1].strip()
            elif line.startswith("data:") and name == "progress":
                data = json.loads(line.split(":", 1)[1])
                best = data["best"]["objective"] if data.get("best") else None
                progress(data["done"], data["total"], best)


def run(body: dict[str, Any], workers: int | None, progress: Progress) -> dict[str, Any]:
    """Serve, submit ``body`` (a validated request), follow, fetch; return the synthesis as
    ``GET`` answers it."""
    warm_solver()  # here, where the user sees it, not hidden in the service's log
    port = free_port()
    argv = motionsynth_argv("serve", "--port", str(port))
    if workers:
        argv += ["--workers", str(workers)]
    server = spawn(
        argv, env=service_env(None), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30) as client:
            wait_until(
                lambda: client.get("/readyz").status_code == 200,
                120,
                "the service",
                alive=server,
                interval=0.1,
            )
            created = client.post("/v1/syntheses", json=body)
            if created.status_code != 202:
                raise SystemExit(f"rejected ({created.status_code}): {created.text}")
            links = created.json()["links"]
            print(f"submitted {created.json()['id']}", file=sys.stderr)
            follow(client, links["events"], progress)
            view: dict[str, Any] = client.get(links["self"]).raise_for_status().json()
            return view
    finally:
        stop(server, "motionsynth serve", (signal.SIGTERM,), timeout=30)
