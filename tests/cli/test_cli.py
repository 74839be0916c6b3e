"""``motionsynth solve`` and ``evaluate`` as a user runs them: a real subprocess."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PAPER = json.loads((ROOT / "tests" / "data" / "larochelle2003_planar.json").read_text())


def run(args: list[str], stdin: str | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "service.cli", *args], input=stdin,
                          capture_output=True, text=True, cwd=ROOT, timeout=300)


def test_solve_example_prints_result_json_and_progress() -> None:
    body = json.loads((ROOT / "examples" / "planar_rr.json").read_text()) | {"starts": 3}
    proc = run(["solve", "-"], json.dumps(body))
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert {"chain", "best", "solutions", "starts", "elapsed_s"} <= set(result)
    assert {"objective", "design", "locations"} <= set(result["best"])
    assert result["starts"]["total"] == 3
    assert "3/3 starts" in proc.stderr
    # the default seeds the first starts from the exact five-location dyads
    assert result["seeds"]["from"] == ["exact", "random"]
    assert result["seeds"]["seeded_starts"] == {"exact": [0, 1, 2]}
    assert "seeded starts: 3 exact" in proc.stderr


def test_evaluate_prints_objective_and_distances() -> None:
    body = {"chain": "planar_rr", "locations": PAPER["locations"],
            "design": PAPER["planar_rr"]["ravani_roth_design"]}
    proc = run(["evaluate", "-"], json.dumps(body))
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    # Ravani and Roth's dyad: the paper's 1.03e-2, within its three figures.
    stated = PAPER["planar_rr"]["ravani_roth_objective"]
    assert abs(out["objective"] - stated) <= 0.005e-2
    assert len(out["locations"]) == 10


GOOD = {"chain": "planar_rr", "locations": PAPER["locations"]}


@pytest.mark.parametrize(
    ("command", "text", "field"),
    [
        ("solve", json.dumps(GOOD).replace('"x": 0.0', '"x": NaN', 1), "locations.0.x"),
        ("solve", json.dumps(GOOD).replace('"y": 0.0', '"y": Infinity', 1), "locations.0.y"),
        ("solve", json.dumps(GOOD).replace('"y": 0.0', '"y": 1e400', 1), "locations.0.y"),
        ("solve", json.dumps(GOOD | {"chain": "planar_9r"}), "chain"),
        ("solve", json.dumps(GOOD | {"locations": PAPER["locations"][:3]}), "locations"),
        ("solve", json.dumps(GOOD | {"locations": [[0, 0, 40]] * 6}), "locations.0"),
        ("solve", json.dumps(GOOD | {"initial_guesses": [{"u": [1, 2, 3], "v": [0, 0], "a": 1}]}),
         "initial_guesses.0.u"),
        ("solve", json.dumps(GOOD | {"starts": 0}), "starts"),
        ("solve", json.dumps(GOOD | {"options": {"inner": "fast"}}), "options.inner"),
        ("solve", json.dumps(GOOD | {"options": {"starts_from": ["burmester"]}}), "options.starts_from.0"),
        ("solve", json.dumps(GOOD | {"options": {"starts_from": ["exact", "exact"]}}), "options.starts_from"),
        ("solve", "{not json", "not valid JSON"),
        ("evaluate", json.dumps(GOOD | {"design": {"u": [1, 2], "a": 3}}), "design.v"),
        ("evaluate", json.dumps({"chain": "planar_4r", "locations": PAPER["locations"],
                                 "design": {"O": [0, 0], "A": [0, 0], "C": [100, 0], "B": [1, 0],
                                            "a": 1, "b": 1}}), "cannot be assembled"),
    ],
)
def test_bad_input_exits_2_with_the_field_and_no_traceback(command: str, text: str, field: str) -> None:
    proc = run([command, "-"], text)
    assert proc.returncode == 2
    assert field in proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stdout == ""


def test_missing_file_exits_2() -> None:
    proc = run(["solve", "/nonexistent/request.json"])
    assert proc.returncode == 2 and "cannot read" in proc.stderr


def test_solve_summarises_on_stderr_and_keeps_traces_out_of_stdout(tmp_path: Path) -> None:
    body = json.loads((ROOT / "examples" / "planar_rr.json").read_text()) | {"starts": 3}
    proc = run(["solve", "-"], json.dumps(body))
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert "traces" not in result and len(result["locations"]) == 10
    assert f"best objective {result['best']['objective']:.4e}" in proc.stderr
    assert "fixed pivot" in proc.stderr and "crank length" in proc.stderr
    assert f"reached by {result['starts']['reached_best']} of 3 starts" in proc.stderr
    assert "3/3 starts  best " in proc.stderr  # the progress bar shows the best so far

    out, picture = tmp_path / "result.json", tmp_path / "best.svg"
    proc = run(["solve", "-", "-o", str(out), "--traces", "--plot", str(picture)], json.dumps(body))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == ""
    saved = json.loads(out.read_text())
    assert len(saved["traces"]) == 3 and "best objective" in proc.stderr
    assert picture.read_bytes().startswith(b"<?xml")

    # The saved result is drawable on its own, its convergence too.
    last = ["--solution", str(len(saved["solutions"]))]
    for extra, name in (([], "again.png"), (["--trace"], "trace.svg"), (last, "last.svg")):
        proc = run(["plot", str(out), "-o", str(tmp_path / name), *extra])
        assert proc.returncode == 0, proc.stderr
        assert (tmp_path / name).stat().st_size > 1000
    proc = run(["plot", str(out), "-o", str(tmp_path / "x.svg"), "--solution", "99"])
    assert proc.returncode == 2 and "--solution" in proc.stderr


def test_a_reported_design_evaluated_with_the_results_options_gives_its_objective(tmp_path: Path) -> None:
    body = json.loads((ROOT / "examples" / "spatial_cc.json").read_text()) | {"starts": 1}
    proc = run(["solve", "-", "-q"], json.dumps(body))
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    again = {"chain": "spatial_cc", "locations": body["locations"],
             "design": result["best"]["design"], "options": result["options"]}
    proc = run(["evaluate", "-"], json.dumps(again))
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["objective"] == pytest.approx(result["best"]["objective"], rel=1e-6)


def test_closed_stdout_is_no_traceback() -> None:
    body = json.loads((ROOT / "examples" / "planar_rr.json").read_text()) | {"starts": 2}
    request = json.dumps(body)
    # A result bigger than a pipe's buffer, read by a reader that stops after one line.
    proc = subprocess.run(
        f"{sys.executable} -m service.cli solve - --traces -q | head -1",
        shell=True, input=request, capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.stdout == "{\n"
    assert "Traceback" not in proc.stderr and "Error" not in proc.stderr, proc.stderr


def test_version() -> None:
    proc = run(["--version"])
    assert proc.returncode == 0 and proc.stdout.startswith("motionsynth ")


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (json.dumps({"locations": PAPER["locations"]}), "chain is required; one of: planar_rr,"),
        (json.dumps({"chain": "spherical_rr", "locations": PAPER["locations"]}),
         "locations.0, 1, 2, 3, 4, 5, 6, 7, 8, 9: Value error, not a spherical location: a "
         "spherical_rr location is {axis, angle_deg}, {quaternion} or {matrix}"),
    ],
)
def test_friendly_messages_for_chain_and_location_format(text: str, expected: str) -> None:
    proc = run(["solve", "-"], text)
    assert proc.returncode == 2
    assert expected in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 2, proc.stderr  # the heading and one line


@pytest.mark.parametrize(
    ("content", "message"),
    [(None, "cannot read"), ("{not json", "not valid JSON"),
     (json.dumps({"chain": "planar_rr", "locations": []}), "locations")],
)
def test_demo_checks_the_file_before_it_starts_any_service(
    tmp_path: Path, content: str | None, message: str
) -> None:
    path = tmp_path / "request.json"
    if content is not None:
        path.write_text(content)
    proc = run(["demo", str(path)])
    assert proc.returncode == 2 and message in proc.stderr
    assert "Traceback" not in proc.stderr and "submitted" not in proc.stderr


def test_the_first_solve_after_an_install_says_it_compiles_and_the_next_does_not(
    tmp_path: Path,
) -> None:
    # An empty numba cache is what a fresh install has; the second run loads what the first
    # compiled into it.
    body = json.loads((ROOT / "examples" / "planar_rr.json").read_text()) | {"starts": 1}
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    runs = [
        subprocess.run([sys.executable, "-m", "service.cli", "solve", "-"], input=json.dumps(body),
                       capture_output=True, text=True, cwd=ROOT, timeout=600, env=env)
        for _ in range(2)
    ]
    assert all(proc.returncode == 0 for proc in runs), runs[0].stderr
    assert "compiling the solver's kernels" in runs[0].stderr
    assert "compiling" not in runs[1].stderr
    assert json.loads(runs[0].stdout)["best"] == json.loads(runs[1].stdout)["best"]
