"""Run one request through the embedded service, as a client would, and print the result.

``python -m service.demo examples/planar_rr.json`` starts ``motionsynth serve`` (the embedded
default: a store, one worker per core, the API), submits the request over HTTP, follows its
server-sent events on stderr, prints the finished result JSON on stdout (the same JSON as
``motionsynth solve``), and stops the service.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import httpx

from service.processes import free_port, motionsynth_argv, service_env, spawn, stop, wait_until


def follow(client: httpx.Client, events_path: str) -> None:
    """Print each ``progress`` event as one line on stderr until the stream ends."""
    name = ""
    with client.stream("GET", events_path, timeout=None) as response:
        for line in response.iter_lines():
            if line.startswith("event:"):
                name = line.split(":", 1)[1].strip()
            elif line.startswith("data:") and name == "progress":
                data = json.loads(line.split(":", 1)[1])
                best = data["best"]["objective"] if data.get("best") else None
                shown = f"{best:.6e}" if best is not None else "-"
                print(
                    f"{data['status']:>8}  {data['done']}/{data['total']} starts  best {shown}",
                    file=sys.stderr,
                )


def run(request_file: Path, workers: int | None) -> dict[str, Any]:
    """Serve, submit, follow, fetch; return the synthesis as ``GET`` answers it."""
    body = json.loads(request_file.read_text())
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
            follow(client, links["events"])
            view: dict[str, Any] = client.get(links["self"]).raise_for_status().json()
            return view
    finally:
        stop(server, "motionsynth serve", (signal.SIGTERM,), timeout=30)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m service.demo", description=__doc__)
    parser.add_argument("file", type=Path, help="request JSON, e.g. examples/planar_rr.json")
    parser.add_argument("--workers", type=int, default=None, help="default: one per core")
    args = parser.parse_args(argv)
    view = run(args.file, args.workers)
    if view["status"] != "finished":
        raise SystemExit(f"synthesis {view['status']}: {view.get('error')}")
    json.dump(view["result"], sys.stdout, indent=2)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
