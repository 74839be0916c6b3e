""".ci/run: the README's test command verbatim, ruff and mypy, and a failure of any fails CI.

The script runs here against stand-ins for pip, ruff, mypy, python, redis-server and
chromium that log their arguments and fail on request, so nothing is installed.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TOOLS = ("pip", "ruff", "mypy", "python", "redis-server", "chromium")


def readme_test_command() -> str:
    block = re.search(r"```bash\n(.*?)```", (ROOT / "README.md").read_text(encoding="utf-8"), re.S)
    assert block is not None
    return block[1].splitlines()[1]


def test_the_readme_test_command_is_the_one_ci_runs() -> None:
    command = readme_test_command()
    assert command == "pip install -e '.[test]' && python -m pytest -q"
    assert any(line.startswith(command) for line in (ROOT / ".ci" / "run").read_text().splitlines())


def test_the_test_extra_brings_the_tools() -> None:
    tomllib = pytest.importorskip("tomllib")  # Python 3.11 on
    extra = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]["test"]
    assert {re.split(r"[<>=\[ ]", d)[0] for d in extra} >= {"pytest", "ruff", "mypy"}


def _run_ci(tmp_path: Path, failing: str = "") -> tuple[int, list[str], str]:
    repo, bin_dir, log = tmp_path / "repo", tmp_path / "bin", tmp_path / "calls.log"
    (repo / ".ci").mkdir(parents=True)
    shutil.copy(ROOT / ".ci" / "run", repo / ".ci" / "run")
    bin_dir.mkdir()
    for tool in TOOLS:
        stand_in = bin_dir / tool
        stand_in.write_text(
            f'#!/bin/sh\necho "{tool} $*" >> "{log}"\n'
            f'case " $FAILING " in *" {tool} "*) exit 3;; esac\n'
        )
        stand_in.chmod(0o755)
    env = {"PATH": f"{bin_dir}:/usr/bin:/bin", "FAILING": failing, "HOME": str(tmp_path)}
    done = subprocess.run(
        ["bash", str(repo / ".ci" / "run")], env=env, capture_output=True, text=True, timeout=60
    )
    calls = log.read_text().splitlines() if log.exists() else []
    return done.returncode, calls, done.stderr


@pytest.mark.skipif(shutil.which("bash") is None, reason=".ci/run is a bash script")
def test_ci_runs_ruff_mypy_and_the_tests_and_passes_when_all_pass(tmp_path: Path) -> None:
    status, calls, _ = _run_ci(tmp_path)
    assert status == 0
    assert calls == [
        "pip install -e .[test]",
        "ruff check .",
        "mypy ",
        "pip install -e .[test]",
        "python -m pytest -q",
    ]


@pytest.mark.skipif(shutil.which("bash") is None, reason=".ci/run is a bash script")
@pytest.mark.parametrize("failing", ["ruff", "mypy", "python", "ruff mypy python"])
def test_any_failing_step_fails_ci_after_every_step_ran(tmp_path: Path, failing: str) -> None:
    status, calls, stderr = _run_ci(tmp_path, failing)
    assert status != 0
    assert len(calls) == 5, calls  # the steps after a failure still ran
    step = {"ruff": "ruff check .", "mypy": "mypy", "python": "the README's test command"}
    assert stderr.splitlines() == [f"failed: {step[tool]}" for tool in failing.split()]


def test_ci_keeps_its_installs_and_requires_the_browser() -> None:
    script = (ROOT / ".ci" / "run").read_text()
    assert "apt-get install -y -qq redis-server" in script
    assert "apt-get install -y -qq chromium" in script
    assert "export MOTIONSYNTH_REQUIRE_BROWSER=1" in script
    assert os.access(ROOT / ".ci" / "run", os.X_OK)
