"""Make the README's pictures with the project's own commands.

``python docs/make_pictures.py [OUT_DIR]`` writes, into ``OUT_DIR`` (default: a new
temporary folder, so that no run overwrites the tracked pictures by accident; name
``docs`` to update them)

- ``planar_rr.png``: ``motionsynth solve examples/planar_rr.json --plot ...``, the
  paper's planar RR task (the best dyad of 32 seeded starts);
- ``page.png``: the web page of ``motionsynth serve`` (the embedded service) after it
  synthesised the same task, in Debian's chromium driven by playwright.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import httpx

from service.processes import free_port, motionsynth_argv, service_env, spawn, stop, wait_until

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"


def mechanism_picture(out: Path) -> None:
    subprocess.run(
        motionsynth_argv("solve", str(ROOT / "examples" / "planar_rr.json"), "--plot",
                         str(out / "planar_rr.png"), "-o", "/dev/null"),
        check=True,
    )


def page_screenshot(out: Path) -> None:
    from playwright.sync_api import sync_playwright

    port = free_port()
    server = spawn(motionsynth_argv("serve", "--port", str(port), "--workers", "2"),
                   env=service_env(None), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    base = f"http://127.0.0.1:{port}"
    try:
        with httpx.Client(base_url=base, timeout=10) as client:
            wait_until(lambda: client.get("/readyz").status_code == 200, 120, "the service",
                       alive=server, interval=0.2)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
            page = browser.new_page(viewport={"width": 1400, "height": 1150})
            page.goto(base + "/")
            page.select_option("#example", "planar_rr")
            page.click("#load-example")
            page.click("#run")
            page.wait_for_function(
                "document.getElementById('status').textContent === 'finished'", timeout=300_000)
            page.wait_for_function(  # the server draws the mechanism after the result
                "(m => m.complete && m.naturalWidth > 0)(document.getElementById('mechanism'))",
                timeout=120_000)
            page.wait_for_selector("#animation-box:not([hidden])")
            page.wait_for_timeout(1500)  # the animation a little way along
            page.screenshot(path=str(out / "page.png"))
            browser.close()
    finally:
        stop(server, "motionsynth serve", (signal.SIGTERM,), timeout=30)


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="motionsynth-pictures-"))
    out.mkdir(parents=True, exist_ok=True)
    mechanism_picture(out)
    page_screenshot(out)
    print(f"wrote {out / 'planar_rr.png'} and {out / 'page.png'}", file=sys.stderr)
