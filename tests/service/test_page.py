"""The designer's page in a real browser against the live service and its real workers.

Debian's ``chromium`` (``.ci/run`` installs it), driven by the python ``playwright`` package
through ``executable_path``: no browser build is ever downloaded. Without chromium the tests
are skipped, with the reason, unless ``MOTIONSYNTH_REQUIRE_BROWSER`` is set, as ``.ci/run``
sets it: there they fail.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from service.processes import LocalService

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
PAPER_OBJECTIVE = 3.62e-3


@pytest.fixture(scope="module")
def page(stack: LocalService) -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    if not Path(CHROMIUM).exists():
        reason = "the browser test needs Debian's chromium (apt-get install chromium)"
        if os.environ.get("MOTIONSYNTH_REQUIRE_BROWSER"):  # .ci/run: it installed chromium
            pytest.fail(reason)
        pytest.skip(reason)
    with sync_playwright() as p:
        # --no-sandbox: CI runs as root, where chromium's sandbox refuses to start.
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.set_default_timeout(30_000)
            yield page
        finally:
            browser.close()


def _svg_text(page: Any, selector: str) -> str:
    text: str = page.eval_on_selector(selector, "img => fetch(img.src).then(r => r.text())")
    return text


def test_the_page_synthesises_the_papers_task_and_shows_the_mechanism(
    page: Any, stack: LocalService, tmp_path: Path
) -> None:
    page.goto(stack.base_url + "/")
    page.select_option("#example", "planar_rr")
    page.click("#load-example")
    assert page.locator("#locations tbody tr").count() == 10
    assert page.input_value("#chain") == "planar_rr"
    page.click("#run")
    page.wait_for_function("document.getElementById('status').textContent === 'finished'",
                           timeout=180_000)
    page.wait_for_function("document.querySelector('#solutions tbody tr.chosen') !== null")
    # Both pictures load after the final event; a quick synthesis ends before either has.
    for picture in ("mechanism", "trace"):
        page.wait_for_function(f"document.getElementById('{picture}').complete && "
                               f"document.getElementById('{picture}').naturalWidth > 0")
    assert float(page.text_content("#best")) <= PAPER_OBJECTIVE
    assert 'id="desired-9"' in _svg_text(page, "#mechanism")
    assert page.locator("#solutions tbody tr").count() >= 2
    assert page.get_attribute("#download-json", "href")
    page.wait_for_selector("#animation-box:not([hidden])")
    page.screenshot(path=str(tmp_path / "page-finished.png"), full_page=True)

    first = _svg_text(page, "#mechanism")
    page.click("#solutions tbody tr[data-rank='2']")
    page.wait_for_function("document.getElementById('mechanism').dataset.solution === '2'")
    assert _svg_text(page, "#mechanism") != first
    assert '"u"' in page.text_content("#design")
    page.screenshot(path=str(tmp_path / "page-second-solution.png"), full_page=True)


def test_an_api_error_shows_next_to_the_cell_it_names(
    page: Any, stack: LocalService, tmp_path: Path
) -> None:
    page.goto(stack.base_url + "/")
    page.wait_for_function("document.querySelectorAll('#locations tbody tr').length === 10")
    cell = "#locations tbody tr[data-row='3'] td[data-field='theta_deg']"
    page.fill(cell + " input", "forty")
    page.click("#run")
    error = page.wait_for_selector(cell + " .cell-error")
    assert "number" in error.text_content()
    assert page.locator(".cell-error").count() == 1
    assert page.text_content("#status") == "rejected"
    page.screenshot(path=str(tmp_path / "page-error.png"), full_page=True)

    # A new run clears the last run's errors.
    page.fill(cell + " input", "-30")
    page.fill("#starts", "2")
    page.click("#run")
    page.wait_for_function("document.getElementById('status').textContent === 'finished'",
                           timeout=180_000)
    assert page.locator(".cell-error").count() == 0


def test_docs_render_every_operation_offline(page: Any, stack: LocalService, tmp_path: Path) -> None:
    requests: list[str] = []
    page.on("request", lambda r: requests.append(r.url))
    page.goto(stack.base_url + "/docs")
    page.wait_for_selector(".opblock-summary-path", timeout=30_000)
    paths = page.locator(".opblock-summary-path").all_text_contents()
    assert "/v1/syntheses" in [p.strip() for p in paths] and "/v1/motion" in [p.strip() for p in paths]
    # blob: and data: URLs are the page's own memory (the previous test's pictures may still
    # be settling in this shared page); anything else must come from the service itself.
    local = (stack.base_url, "blob:", "data:")
    assert all(url.startswith(local) for url in requests), requests
    page.screenshot(path=str(tmp_path / "docs.png"))
