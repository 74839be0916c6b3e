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


def _run(page: Any, stack: LocalService, example: str, starts: int | None = None) -> None:
    """Load a shipped example on a fresh page, synthesise it and wait for the chosen solution."""
    page.goto(stack.base_url + "/")
    page.wait_for_function("document.querySelectorAll('#locations tbody tr').length > 0")
    page.select_option("#example", example)
    page.click("#load-example")
    if starts is not None:
        page.fill("#starts", str(starts))
    page.click("#run")
    page.wait_for_function("document.getElementById('status').textContent === 'finished'",
                           timeout=180_000)
    page.wait_for_function("document.querySelector('#solutions tbody tr.chosen') !== null")
    # The picture loads last and moves what is under it: wait for the page to settle.
    page.wait_for_function("document.getElementById('mechanism').complete && "
                           "document.getElementById('mechanism').naturalWidth > 0")


def _result(page: Any) -> dict[str, Any]:
    """The result the page offers for download (its own copy of the API's)."""
    page.wait_for_function("document.getElementById('download-json').hasAttribute('href')")
    result: dict[str, Any] = page.evaluate(
        "fetch(document.getElementById('download-json').href).then(r => r.json())")
    return result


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

    # Why the best is not buildable, in the result's own terms, locations numbered from 1.
    result = _result(page)
    best = result["solutions"][0]
    assert not best["defects"]["buildable"] and not best["defects"]["order"]
    if "why_not_buildable" in best:  # the backend's words (issue 20), locations from 1
        why = best["why_not_buildable"]
    else:  # read off the defects, whose order_reached counts from 0
        why = ["order: locations reached " + " ".join(str(i + 1) for i in best["defects"]["order_reached"])]
    row = page.text_content("#solutions tbody tr[data-rank='1']")
    assert why and "not buildable" in row and all(w in row for w in why), (row, why)

    # The design is a table of its fields, to the digits shown.
    u = best["design"]["u"]
    chosen = page.get_attribute("#solutions tbody tr.chosen", "data-rank")
    if chosen == "1":
        cell = page.text_content("#design-table tr[data-name='u'] td.num")
        assert cell == f"({float(f'{u[0]:.4g}'):g}, {float(f'{u[1]:.4g}'):g})", cell

    # Degenerate solutions are folded away behind their count.
    degenerate = [s["rank"] for s in result["solutions"] if s["degenerate"]]
    visible = page.locator("#solutions tbody tr:visible")
    assert visible.count() == len(result["solutions"]) - len(degenerate)
    if degenerate:
        assert page.is_visible("#show-degenerate")
        assert str(len(degenerate)) in page.text_content("#show-degenerate")
        page.click("#show-degenerate")
        assert visible.count() == len(result["solutions"])
        page.click("#show-degenerate")

    first = _svg_text(page, "#mechanism")
    other = next(s["rank"] for s in result["solutions"]
                 if not s["degenerate"] and str(s["rank"]) != chosen)
    page.click(f"#solutions tbody tr[data-rank='{other}']")
    page.wait_for_function(f"document.getElementById('mechanism').dataset.solution === '{other}'")
    assert _svg_text(page, "#mechanism") != first
    assert page.locator("#design-table tr[data-name='u']").count() == 1
    page.screenshot(path=str(tmp_path / "page-second-solution.png"), full_page=True)

    # A rejected submission keeps the last result on the page.
    rows = page.locator("#solutions tbody tr").count()
    page.fill("#locations tbody tr[data-row='2'] td[data-field='x'] input", "two")
    page.click("#run")
    page.wait_for_selector("#locations tbody tr[data-row='2'] .cell-error")
    assert page.text_content("#status") == "rejected"
    assert page.locator("#solutions tbody tr").count() == rows
    assert page.get_attribute("#mechanism", "src")
    assert page.get_attribute("#download-json", "href")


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


# -- issue 20: the page as a designer's tool ---------------------------------------------------
_OVERLAP = """() => {
  const input = document.getElementById('input').getBoundingClientRect();
  const output = document.getElementById('output').getBoundingClientRect();
  const box = document.getElementById('locations-box');
  const table = box.getBoundingClientRect();
  // What is painted at the middle of each result heading and picture is the result's own.
  const covered = [...document.querySelectorAll('#output h2, #output h3, #output .picture')]
    .filter((e) => e.offsetParent !== null)
    .map((e) => { const r = e.getBoundingClientRect();
                  const x = r.left + Math.min(r.width / 2, 40), y = r.top + r.height / 2;
                  e.scrollIntoView({block: 'center'});
                  const s = e.getBoundingClientRect();
                  const hit = document.elementFromPoint(s.left + Math.min(s.width / 2, 40), s.top + s.height / 2);
                  return hit && document.getElementById('output').contains(hit) ? null : e.textContent.slice(0, 40); })
    .filter((t) => t !== null);
  return {input: [input.left, input.right], output: [output.left, output.right],
          table: [table.left, table.right], scrolls: box.scrollWidth > box.clientWidth,
          page: [document.documentElement.scrollWidth, window.innerWidth], covered};
}"""


def test_the_task_and_result_columns_never_overlap(page: Any, stack: LocalService, tmp_path: Path) -> None:
    # spatial_4c has the widest table (12 matrix columns); a finished result fills the other.
    page.set_viewport_size({"width": 1400, "height": 1000})
    _run(page, stack, "spatial_4c", starts=2)
    try:
        for width in (1024, 1400, 1920):
            page.set_viewport_size({"width": width, "height": 1000})
            box = page.evaluate(_OVERLAP)
            page.screenshot(path=str(tmp_path / f"columns-{width}.png"), full_page=True)
            assert box["input"][1] <= box["output"][0], (width, box)
            assert box["input"][0] <= box["table"][0] and box["table"][1] <= box["input"][1], (width, box)
            assert box["output"][1] <= width, (width, box)
            assert box["page"][0] <= box["page"][1], (width, box)  # no sideways scroll of the page
            assert box["covered"] == [], (width, box)
        page.set_viewport_size({"width": 1024, "height": 1000})
        assert page.evaluate(_OVERLAP)["scrolls"]  # at 1024 the table scrolls in its column
    finally:
        page.set_viewport_size({"width": 1400, "height": 1000})


def _table(page: Any) -> list[list[str]]:
    rows: list[list[str]] = page.eval_on_selector_all(
        "#locations tbody tr", "rows => rows.map(r => [...r.querySelectorAll('input')].map(i => i.value))")
    return rows


def _rotation(q: list[float]) -> Any:
    import numpy as np

    x, y, z, w = np.asarray(q) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def test_switching_formats_and_chains_keeps_the_values(page: Any, stack: LocalService) -> None:
    import json

    import numpy as np

    example = json.loads((Path(__file__).parents[2] / "examples" / "spatial_4c.json").read_text())
    matrices = [np.array(loc["matrix"], dtype=float) for loc in example["locations"]]
    page.goto(stack.base_url + "/")
    page.wait_for_function("document.querySelectorAll('#locations tbody tr').length > 0")
    page.select_option("#example", "spatial_4c")
    page.click("#load-example")
    assert page.input_value("#format") == "homogeneous"
    # The 0 0 0 1 row is implied, not typed: three rows of four.
    homogeneous = _table(page)
    assert [len(r) for r in homogeneous] == [12] * len(matrices)
    np.testing.assert_allclose(np.array(homogeneous, dtype=float),
                               [m[:3].ravel() for m in matrices], atol=0)

    page.select_option("#format", "quaternion")
    quaternions = np.array(_table(page), dtype=float)  # x y z w, then the translation
    for m, row in zip(matrices, quaternions, strict=True):
        # The example's matrices have 4 digits: orthonormal to about 1e-4.
        np.testing.assert_allclose(_rotation(list(row[:4])), m[:3, :3], atol=2e-4)
        np.testing.assert_allclose(row[4:], m[:3, 3], atol=1e-12)

    for fmt in ("axis_angle", "matrix", "homogeneous"):
        page.select_option("#format", fmt)
    back = np.array(_table(page), dtype=float).reshape(-1, 3, 4)
    for m, b in zip(matrices, back, strict=True):
        np.testing.assert_allclose(b[:, 3], m[:3, 3], atol=1e-12)
        np.testing.assert_allclose(b[:, :3], m[:3, :3], atol=2e-4)  # now exactly orthonormal

    # The request the page sends fills in the fourth row.
    with page.expect_request(lambda r: r.url.endswith("/v1/syntheses") and r.method == "POST") as sent:
        page.fill("#starts", "1")
        page.click("#run")
    body = json.loads(sent.value.post_data)
    assert all(loc["matrix"][3] == [0, 0, 0, 1] and len(loc["matrix"]) == 4 for loc in body["locations"])
    page.wait_for_function("document.getElementById('status').textContent === 'finished'",
                           timeout=180_000)

    # A spherical chain keeps the rotations (its format has no translation)...
    page.select_option("#format", "quaternion")
    page.select_option("#chain", "spherical_4r")
    assert page.input_value("#format") == "quaternion"
    np.testing.assert_allclose(np.array(_table(page), dtype=float), quaternions[:, :4], atol=1e-12)
    # ... and back on a spatial one the translation is left to be typed again.
    page.select_option("#chain", "spatial_cc")
    rows = _table(page)
    np.testing.assert_allclose(np.array([r[:4] for r in rows], dtype=float), quaternions[:, :4], atol=1e-12)
    assert all(r[4:] == ["", "", ""] for r in rows)

    # Planar chains share their poses.
    page.select_option("#example", "planar_rr")
    page.click("#load-example")
    poses = _table(page)
    page.select_option("#chain", "planar_4r")
    assert _table(page) == poses


_CANVAS = """() => {
  const c = document.getElementById('view3d'), g = c.getContext('2d');
  const d = g.getImageData(0, 0, c.width, c.height).data;
  let ink = 0, hash = 0;
  for (let i = 0; i < d.length; i += 4) {
    if (d[i] < 240 || d[i + 1] < 240 || d[i + 2] < 240) ink++;
    hash = (hash * 31 + d[i] + 7 * d[i + 1] + 13 * d[i + 2]) | 0;
  }
  return {ink, hash};
}"""


@pytest.mark.parametrize("example", ["spherical_4r", "spatial_4c"])
def test_the_3d_view_draws_and_turns(page: Any, stack: LocalService, tmp_path: Path, example: str) -> None:
    _run(page, stack, example, starts=2)
    page.wait_for_selector("#view3d-box:not([hidden])")
    assert page.is_hidden("#animation-box")
    page.click("#play3d")  # paused: what changes next is the drag's doing
    page.wait_for_timeout(100)
    still = page.evaluate(_CANVAS)
    assert still["ink"] > 2000, still  # links, axes, the body and the desired frames
    page.wait_for_timeout(200)
    assert page.evaluate(_CANVAS) == still  # paused means still
    page.locator("#view3d").screenshot(path=str(tmp_path / f"{example}-3d.png"))
    page.locator("#view3d").scroll_into_view_if_needed()
    box = page.locator("#view3d").bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x + 120, y + 40, steps=6)
    page.mouse.up()
    turned = page.evaluate(_CANVAS)
    page.locator("#view3d").screenshot(path=str(tmp_path / f"{example}-3d-turned.png"))
    assert turned["hash"] != still["hash"] and turned["ink"] > 2000, (still, turned)
    # Playing again animates the motion.
    page.click("#play3d")
    page.wait_for_timeout(300)
    assert page.evaluate(_CANVAS)["hash"] != turned["hash"]


def _download(page: Any, selector: str) -> tuple[str, bytes]:
    with page.expect_download() as info:
        page.click(selector)
    download = info.value
    return download.suggested_filename, Path(download.path()).read_bytes()


def test_the_downloads(page: Any, stack: LocalService) -> None:
    import csv
    import io
    import json

    import httpx

    _run(page, stack, "planar_4r", starts=4)
    result = _result(page)
    rank = int(page.get_attribute("#solutions tbody tr.chosen", "data-rank"))
    solution = result["solutions"][rank - 1]
    page.wait_for_function("document.getElementById('download-motion').hasAttribute('href') && "
                           "document.getElementById('download-png').hasAttribute('href')")

    name, data = _download(page, "#download-request")
    request = json.loads(data)
    example = json.loads((Path(__file__).parents[2] / "examples" / "planar_4r.json").read_text())
    assert name == "request.json"
    assert request["chain"] == "planar_4r" and request["starts"] == 4
    assert request["locations"] == example["locations"]

    name, data = _download(page, "#download-json")
    assert name == "result.json" and json.loads(data)["solutions"] == result["solutions"]

    name, data = _download(page, "#download-design")
    assert name == f"design-{rank}.csv"
    design = dict(csv.reader(io.StringIO(data.decode())))
    assert design.pop("name") == "value"
    assert float(design["O_x"]) == solution["design"]["O"][0]
    assert float(design["B_y"]) == solution["design"]["B"][1]
    assert float(design["links.coupler"]) == solution["design"]["links"]["coupler"]

    name, data = _download(page, "#download-motion")
    assert name == f"motion-{rank}.csv"
    table = list(csv.reader(io.StringIO(data.decode())))
    header, rows = table[0], table[1:]
    assert header[:3] == ["sample", "theta_deg", "phi_deg"]
    assert {"pose.x", "pose.y", "pose.theta_deg", "O_x", "A_y", "C_x"} <= set(header)
    assert len(rows) >= 180 and all(len(r) == len(header) for r in rows)
    # The motion passes through each location's nearest pose: the CSV holds them.
    motion = httpx.get(f"{stack.base_url}/v1/syntheses/{result_id(page)}/motion",
                       params={"solution": rank, "samples": 180}).json()
    for loc in motion["locations"]:
        row = dict(zip(header, rows[loc["sample"]], strict=True))
        assert float(row["pose.x"]) == loc["achieved"]["x"]

    name, data = _download(page, "#download-svg")
    assert name == "mechanism.svg" and b"<svg" in data[:500]
    name, data = _download(page, "#download-png")
    assert name == "mechanism.png" and data[:8] == b"\x89PNG\r\n\x1a\n"

    # The DXF (planar chains) where the service has the route; without it the link stays dead.
    assert page.is_visible("#download-dxf")
    dxf = httpx.get(f"{stack.base_url}/v1/syntheses/{result_id(page)}/design.dxf", params={"solution": rank})
    if dxf.status_code == 200:
        name, data = _download(page, "#download-dxf")
        # The same drawing as the route's (a DXF may stamp its time: compare the entities).
        assert name == f"design-{rank}.dxf" and data.startswith(b"  0\nSECTION") and data.endswith(b"EOF\n")
        entities = [d.split(b"ENTITIES", 1)[1].split(b"ENDSEC", 1)[0] for d in (data, dxf.content)]
        assert entities[0] == entities[1] and b"LINE" in entities[0]
    else:
        assert page.get_attribute("#download-dxf", "href") is None

    icon = httpx.get(stack.base_url + "/favicon.ico")
    assert icon.status_code == 200 and icon.headers["content-type"].startswith("image/svg+xml")
    assert b"<svg" in icon.content


def result_id(page: Any) -> str:
    """The synthesis the page shows (the id the page keeps on its result column)."""
    ident: str = page.get_attribute("#output", "data-synthesis")
    return ident


def test_the_option_controls_make_the_request_and_show_its_errors(page: Any, stack: LocalService) -> None:
    import json

    requests: list[str] = []
    page.on("request", requests.append)
    page.goto(stack.base_url + "/")
    page.wait_for_function("document.querySelectorAll('#locations tbody tr').length === 10")
    page.remove_listener("request", requests.append)
    # The page, its modules and its icon come from the service itself.
    urls = [r.url for r in requests]
    assert all(u.startswith(stack.base_url) for u in urls), urls
    assert any(u.endswith("/static/view3d.js") for u in urls), urls
    # A dyad has no circuit, branch, crank or Grashof class to require.
    assert page.is_disabled("#require input[value='circuit']")
    page.check("#require input[value='order']")
    page.select_option("#frame", "centred")
    page.select_option("#fixed_pivot-shape", "box")
    for part, value in zip(("xmin", "ymin", "xmax", "ymax"), ("0", "-8", "14", "8"), strict=True):
        page.fill(f"#fixed_pivot-values input[data-part='{part}']", value)
    page.select_option("#moving_pivot-shape", "circle")
    for part, value in zip(("cx", "cy", "r"), ("0", "0", "15"), strict=True):
        page.fill(f"#moving_pivot-values input[data-part='{part}']", value)
    page.fill("#link-min", "1")
    page.fill("#link-max", "40")
    page.fill("#starts", "2")
    with page.expect_request(lambda r: r.url.endswith("/v1/syntheses") and r.method == "POST") as sent:
        page.click("#run")
    options = json.loads(sent.value.post_data)["options"]
    assert options["require"] == ["order"] and options["frame"] == "centred"
    assert options["bounds"] == {"fixed_pivot": {"box": [[0, -8], [14, 8]]},
                                 "moving_pivot": {"circle": {"centre": [0, 0], "radius": 15}},
                                 "link_length": [1, 40]}
    page.wait_for_function("document.getElementById('status').textContent === 'finished'",
                           timeout=180_000)
    result = _result(page)
    assert result["options"]["frame"] == "centred" and result["require"] == ["order"]

    # An empty box is the API's 422, shown by the control it names.
    page.fill("#fixed_pivot-values input[data-part='xmax']", "-1")
    page.click("#run")
    error = page.wait_for_selector(".field-error[data-loc='options.bounds.fixed_pivot']:not(:empty)")
    assert "empty region" in error.text_content()
    assert page.text_content("#status") == "rejected"

    # A closed chain takes every requirement; the controls follow a loaded request's options.
    page.select_option("#chain", "planar_4r")
    assert page.is_enabled("#require input[value='circuit']")
    locations = json.loads(sent.value.post_data)["locations"]
    page.click("summary:has-text('Paste JSON or CSV')")
    page.fill("#paste", json.dumps({"chain": "planar_4r", "locations": locations,
                                    "options": {"require": ["branch", "crank"], "frame": "as_given",
                                                "bounds": {"moving_pivot": {"box": [[-5, -5], [5, 5]]}}}}))
    page.click("#load-paste")
    checked = page.eval_on_selector_all("#require input:checked", "xs => xs.map(x => x.value)")
    assert checked == ["branch", "crank"]
    assert page.input_value("#frame") == "as_given"
    assert page.input_value("#fixed_pivot-shape") == ""
    assert page.input_value("#moving_pivot-shape") == "box"
    assert page.input_value("#moving_pivot-values input[data-part='xmax']") == "5"


def test_the_page_reads_the_designer_fields_of_a_result(page: Any, stack: LocalService) -> None:
    # The fields INTERFACE_20 adds (why_not_buildable, errors, per-location errors, driving),
    # rendered by the page's own module from a result shaped as the backend gives it.
    page.goto(stack.base_url + "/")
    page.wait_for_function("document.querySelectorAll('#locations tbody tr').length === 10")
    shown = page.evaluate("""async () => {
      const r = await import('/static/results.js');
      const defects = {buildable: false, circuit: true, branch: false, order: true,
                       dead_points_passed_deg: [123.4], transmission_angle_deg: {min: 21.24, max: 140}};
      const sol = {rank: 1, objective: 0.0297, starts: [0, 3], degenerate: false, driving: "C",
        drivings: [{driving: "O", buildable: false}, {driving: "C", buildable: false}],
        design: {O: [0, 0], A: [1, 2], C: [5, 0], B: [3, 1], a: 2.2, b: 3.1, branch: 1,
                 links: {ground: 5, crank: 2.2, coupler: 2.3, follower: 3.1}, grashof: "crank-rocker"},
        defects, why_not_buildable: ["branch: dead point passed at 123.4 deg"],
        errors: {position_max: 0.0812, position_rms: 0.05, angle_max_deg: 1.25, angle_rms_deg: 0.5},
        locations: [{distance: 0.02, position_error: 0.0173, angle_error_deg: 0.75},
                    {distance: 0.03, position_error: 0.0812, angle_error_deg: 1.25}]};
      const spare = Object.assign({}, sol, {rank: 2, degenerate: true, why_not_buildable: undefined,
        driving: undefined, defects: Object.assign({}, defects, {branch: true, order: false,
        order_reached: [0, 2, 1]})});
      r.listSolutions({chain: "planar_4r", solutions: [sol, spare]}, () => {});
      r.showDesign("planar_4r", sol);
      return {rows: [...document.querySelectorAll('#solutions tbody tr')].map(t => t.textContent),
              visible: [...document.querySelectorAll('#solutions tbody tr')].map(t => t.offsetParent !== null),
              head: document.querySelector('#solutions thead').textContent,
              toggle: document.getElementById('show-degenerate').textContent,
              errors: document.getElementById('location-errors').textContent,
              why: r.whyNotBuildable(spare)};
    }""")
    first, second = shown["rows"]
    assert "branch: dead point passed at 123.4 deg" in first and "21.2°" in first
    assert "0.0812 / 1.25°" in first and "C (O: not buildable)" in first and "driving" in shown["head"]
    assert shown["visible"] == [True, False] and "1 degenerate" in shown["toggle"]
    assert "order: locations reached 1 3 2" in second and "O" in second  # today's driving
    assert shown["why"] == ["order: locations reached 1 3 2"]
    assert "position error" in shown["errors"] and "0.0173" in shown["errors"]
    assert "position error max 0.0812, RMS 0.05 (length units); angle error max 1.25°, RMS 0.5°" in shown["errors"]


def test_a_groups_solutions_show_their_own_chain_and_design(page: Any, stack: LocalService) -> None:
    # planar_four_bar ranks solutions of several chains: each row names its chain, and the
    # design table reads the fields of the solution's own chain.
    page.goto(stack.base_url + "/")
    page.wait_for_function("document.querySelectorAll('#locations tbody tr').length === 10")
    shown = page.evaluate("""async () => {
      const r = await import('/static/results.js');
      const base = {starts: [0], degenerate: false, defects: {buildable: true}, locations: []};
      const fourbar = Object.assign({}, base, {rank: 1, objective: 1e-4, chain: "planar_4r",
        design: {O: [0, 0], A: [1, 2], C: [5, 0], B: [3, 1], a: 2.2, b: 3.1, branch: 1}});
      const slider = Object.assign({}, base, {rank: 2, objective: 2e-4, chain: "planar_rrrp",
        design: {O: [0, 0], A: [1, 2], a: 2.2, branch: 1, line_point: [0, 1],
                 line_direction: [1, 0], B: [0.5, 0.5]}});
      r.listSolutions({chain: "planar_four_bar", solutions: [fourbar, slider]}, () => {});
      r.showDesign(slider.chain, slider);
      return {rows: [...document.querySelectorAll('#solutions tbody tr')].map(t => t.textContent),
              design: document.getElementById('design').textContent};
    }""")
    first, second = shown["rows"]
    assert "planar_4r:" in first and "planar_rrrp:" in second
    assert "line_direction" in shown["design"] and "slider's line direction" in shown["design"]


# -- issue 23: live editing on the planar picture ----------------------------------------------
def _handles(page: Any) -> list[list[list[float]]]:
    """Per desired location, [origin, x-axis tip] of its handles, in the canvas's pixels."""
    import json

    handles: list[list[list[float]]] = json.loads(page.get_attribute("#animation", "data-handles"))
    return handles


def _on_page(page: Any, p: list[float]) -> tuple[float, float]:
    """A point in the animation canvas's pixels, in the viewport's (as the mouse moves), the
    canvas scrolled into view (the mouse reaches only what is in it)."""
    page.locator("#animation").scroll_into_view_if_needed()
    x, y = page.evaluate("""([u, v]) => { const c = document.getElementById('animation');
      const r = c.getBoundingClientRect();
      return [r.left + c.clientLeft + u * c.clientWidth / c.width,
              r.top + c.clientTop + v * c.clientHeight / c.height]; }""", p)
    return x, y


def _drag(page: Any, start: tuple[float, float], end: tuple[float, float]) -> None:
    page.mouse.move(*start)
    page.mouse.down()
    page.mouse.move(*end, steps=8)
    page.mouse.up()


def _posted(request: Any) -> bool:
    return bool(request.method == "POST" and request.url.endswith("/v1/syntheses"))


def _row(page: Any, i: int) -> list[float]:
    return [float(v) for v in _table(page)[i]]


def _submitted(page: Any, posts: list[Any], i: int) -> tuple[list[dict[str, float]], str]:
    """The submission that carries location i as the table holds it now, and its id.

    The last of a drag's submissions: a pause in the drag longer than the debounce sends one
    from where the mouse paused first."""
    import json

    row = _row(page, i)
    for _ in range(600):
        for r in reversed(posts):
            locations: list[dict[str, float]] = json.loads(r.post_data)["locations"]
            if list(locations[i].values()) == row:
                ident: str = r.response().json()["id"]
                return locations, ident
        page.wait_for_timeout(50)
    raise AssertionError(f"no submission with location {i + 1} at {row}")


def test_dragging_a_location_resubmits_and_draws_the_new_linkage(
    page: Any, stack: LocalService, tmp_path: Path
) -> None:
    import json

    import httpx

    _run(page, stack, "planar_4r", starts=4)
    first = result_id(page)
    page.wait_for_function(f"document.getElementById('animation').dataset.synthesis === '{first}'")
    drawn = page.get_attribute("#animation", "data-pivots")
    page.click("#play")  # paused: what the picture shows changes by the edits and results only
    example = json.loads((Path(__file__).parents[2] / "examples" / "planar_4r.json").read_text())["locations"]
    deletes: list[str] = []
    posts: list[Any] = []
    page.on("request", lambda r: deletes.append(r.url) if r.method == "DELETE" else None)
    page.on("request", lambda r: posts.append(r) if _posted(r) else None)

    # A long synthesis, for the next drag to cancel while it runs.
    page.fill("#starts", "2000")
    origin = _on_page(page, _handles(page)[2][0])
    _drag(page, origin, (origin[0] + 40, origin[1] - 30))
    moved, running = _submitted(page, posts, 2)
    assert moved[:2] + moved[3:] == example[:2] + example[3:]
    assert moved[2]["x"] > example[2]["x"] and moved[2]["y"] > example[2]["y"]  # right and up
    assert moved[2]["theta_deg"] == example[2]["theta_deg"]
    page.wait_for_function(f"document.getElementById('output').dataset.synthesis === '{running}'")
    # The last result stays drawn while the next one runs.
    assert page.get_attribute("#animation", "data-synthesis") == first and page.is_visible("#animation")

    # The next drag cancels it and sends the task with the location where it is now.
    page.fill("#starts", "4")
    origin = _on_page(page, _handles(page)[2][0])
    _drag(page, origin, (origin[0] + 30, origin[1] + 20))
    again, last = _submitted(page, posts, 2)
    assert again[2]["x"] > moved[2]["x"] and again[2]["y"] < moved[2]["y"]
    page.wait_for_function(f"document.getElementById('animation').dataset.synthesis === '{last}'", timeout=180_000)
    assert page.text_content("#status") == "finished"
    assert f"{stack.base_url}/v1/syntheses/{running}" in deletes
    assert httpx.get(f"{stack.base_url}/v1/syntheses/{running}").json()["status"] == "canceled"
    assert httpx.get(f"{stack.base_url}/v1/syntheses/{first}").json()["status"] == "finished"  # superseded
    assert result_id(page) == last and _row(page, 2) == list(again[2].values())
    assert page.get_attribute("#animation", "data-pivots") != drawn  # a new linkage is drawn
    page.locator("#animation").screenshot(path=str(tmp_path / "dragged.png"))
    # ... and the rest of the result column is the new result's.
    shown = httpx.get(f"{stack.base_url}/v1/syntheses/{last}").json()["result"]
    assert float(page.text_content("#best")) == pytest.approx(shown["best"]["objective"], rel=1e-4)
    rank = page.get_attribute("#solutions tbody tr.chosen", "data-rank")
    page.wait_for_function(f"document.getElementById('mechanism').dataset.solution === '{rank}'")
    assert _result(page)["solutions"] == shown["solutions"]


def test_turning_a_location_changes_its_angle_and_the_table_redraws_the_picture(
    page: Any, stack: LocalService
) -> None:
    _run(page, stack, "planar_4r", starts=2)
    page.click("#play")
    page.uncheck("#live")  # the edits stay on the page: no synthesis goes out
    posts: list[Any] = []
    page.on("request", lambda r: posts.append(r) if _posted(r) else None)
    before = _row(page, 0)

    # The x-axis tip dragged a quarter turn anticlockwise about the origin.
    origin, tip = (_on_page(page, p) for p in _handles(page)[0])
    dx, dy = tip[0] - origin[0], tip[1] - origin[1]
    _drag(page, tip, (origin[0] + dy, origin[1] - dx))
    turned = _row(page, 0)
    assert turned[:2] == before[:2]
    assert abs((turned[2] - before[2] - 90 + 180) % 360 - 180) < 2.0, (before, turned)

    # The origin dragged sideways with shift held turns it a degree a pixel (to the right: anticlockwise).
    page.keyboard.down("Shift")
    _drag(page, origin, (origin[0] - 20, origin[1]))
    page.keyboard.up("Shift")
    spun = _row(page, 0)
    assert spun[:2] == before[:2] and abs(spun[2] - (turned[2] - 20)) < 1.0, (turned, spun)

    # A cell typed in the table moves its location on the picture, and only that one.
    handles = _handles(page)
    page.fill("#locations tbody tr[data-row='1'] td[data-field='x'] input", str(_row(page, 1)[0] + 1))
    page.wait_for_function(f"document.getElementById('animation').dataset.handles !== '{json_text(handles)}'")
    now = _handles(page)
    assert now[1][0][0] > handles[1][0][0] and now[1][0][1] == handles[1][0][1]
    assert now[:1] + now[2:] == handles[:1] + handles[2:]
    page.wait_for_timeout(600)  # past the debounce
    assert posts == []
    page.check("#live")


def json_text(value: Any) -> str:
    """A value as the page's JSON.stringify writes it (no spaces)."""
    import json

    return json.dumps(value, separators=(",", ":"))


def test_an_older_answer_never_overwrites_a_newer_one(page: Any, stack: LocalService) -> None:
    import json

    import httpx

    _run(page, stack, "planar_rr", starts=2)
    held: list[Any] = []

    def hold_the_first(route: Any) -> None:
        if route.request.method == "POST" and not held:
            held.append(route)  # its answer comes back after the next submission's
        else:
            route.continue_()

    page.route("**/v1/syntheses", hold_the_first)
    try:
        cell = "#locations tbody tr[data-row='0'] td[data-field='x'] input"
        page.fill("#starts", "2000")
        page.fill(cell, "0.5")  # a table edit resubmits, as a drag does
        while not held:
            page.wait_for_timeout(50)
        older = json.loads(held[0].request.post_data)
        assert older["locations"][0]["x"] == 0.5 and older["starts"] == 2000
        page.fill("#starts", "2")
        with page.expect_response(lambda r: _posted(r.request)) as answer:
            page.fill(cell, "1")
        newer = answer.value.json()["id"]
        assert json.loads(answer.value.request.post_data)["locations"][0]["x"] == 1
        page.wait_for_function(f"document.getElementById('animation').dataset.synthesis === '{newer}'",
                               timeout=180_000)
        # The held submission is accepted now, after the newer one: the page cancels it.
        with page.expect_request(lambda r: r.method == "DELETE") as deleted:
            held[0].continue_()
        stale = deleted.value.url.rsplit("/", 1)[1]
        assert stale != newer
        page.wait_for_timeout(500)  # time for the stale answer to do harm, if it could
        assert result_id(page) == newer and page.get_attribute("#animation", "data-synthesis") == newer
        assert page.text_content("#status") == "finished"
        assert httpx.get(f"{stack.base_url}/v1/syntheses/{stale}").json()["status"] == "canceled"
    finally:
        page.unroute("**/v1/syntheses")
