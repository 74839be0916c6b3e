"""``motionsynth solve`` and ``evaluate`` as a user runs them: a real subprocess."""

from __future__ import annotations

import json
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


def test_evaluate_prints_objective_and_distances() -> None:
    body = {"chain": "planar_rr", "locations": PAPER["locations"],
            "design": PAPER["planar_rr"]["ravani_roth_design"]}
    proc = run(["evaluate", "-"], json.dumps(body))
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["objective"] == pytest.approx(1.0316e-2, rel=0.01)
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
